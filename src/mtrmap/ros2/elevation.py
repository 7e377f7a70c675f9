"""``mtrmap ros2 elevation``: PointCloud2 and the robot's pose in, a fused elevation GridMap
out: the front end for robots without elevation_mapping.

Each cloud is brought into the odometry's frame (``map`` or ``odom``) by the frame its header
names: that frame itself; the odometry's ``child_frame_id`` (base_link), placed with the
latest pose; or a sensor frame whose chain to base_link ``/tf_static`` or ``/tf`` gives (the
robot's lidar mount). Its returns are fused by :class:`~mtrmap.sensing.fusion.ElevationFusion`
(the fusion of ``mtrmap navigate``: heights with variance, outliers rejected) on a fixed
``size_m`` square grid centred where the robot first was, and the ``window_m`` square around
the robot is published at each cloud (latest wins), with layers ``elevation`` and
``variance`` (NaN where never measured) and the cloud's stamp.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

import numpy as np

from mtrmap.errors import MtrmapError
from mtrmap.grid import ElevationMap
from mtrmap.ros2 import messages
from mtrmap.ros2.node import Complaints, Latest, StampOrder, Timings
from mtrmap.sensing.fusion import ElevationFusion, FusionConfig

NODE_NAME = "mtrmap_elevation"


@dataclass
class ElevationOptions:
    points: str = "/points"
    odom: str = "/odom"
    output: str = "/elevation_map"
    resolution: float = 0.04
    size_m: float = 60.0
    window_m: float = 20.0
    range_noise_std_m: float = 0.03
    pose_tolerance_s: float = 0.2


class Transforms:
    """The latest transform of each child frame from ``/tf`` and ``/tf_static``: enough to
    chain a sensor's frame up to base_link (no interpolation: mounts are static)."""

    def __init__(self):
        self.parent: dict[str, tuple[str, np.ndarray, np.ndarray]] = {}

    def add(self, msg) -> None:
        for tf in msg.transforms:
            t = tf.transform.translation
            rotation = messages.rotation_of(tf.transform.rotation)
            self.parent[tf.child_frame_id] = (
                tf.header.frame_id, rotation, np.array([t.x, t.y, t.z])
            )

    def chain(self, frame: str, targets: tuple[str, ...]) -> tuple[str, np.ndarray, np.ndarray]:
        """(target reached, rotation, translation) taking points in ``frame`` to the first of
        ``targets`` its parents reach; MtrmapError where none is."""
        rotation, translation, seen = np.eye(3), np.zeros(3), [frame]
        while frame not in targets:
            if frame not in self.parent or len(seen) > 32:
                raise MtrmapError(
                    f"no transform from {seen[0]!r} to {' or '.join(map(repr, targets))} "
                    f"(frames known: {sorted(self.parent)}); publish the sensor's mount on "
                    "/tf_static or send the cloud in base_link"
                )
            frame, r, t = self.parent[frame]
            rotation, translation = r @ rotation, r @ translation + t
            seen.append(frame)
        return frame, rotation, translation


class ElevationNode:
    def __init__(self, node, opts: ElevationOptions, qos):
        from grid_map_msgs.msg import GridMap
        from nav_msgs.msg import Odometry
        from rclpy.qos import DurabilityPolicy, QoSProfile
        from sensor_msgs.msg import PointCloud2
        from tf2_msgs.msg import TFMessage

        self.node, self.opts = node, opts
        self.complaints = Complaints(node.get_logger())
        self.tf = Transforms()
        self._lock = threading.Lock()
        from collections import deque

        self.history: deque = deque(maxlen=200)  # (stamp ns, Odometry), 2 s at 100 Hz
        self.fusion: ElevationFusion | None = None
        self.order = StampOrder(self.complaints, "cloud")
        self.publisher = node.create_publisher(GridMap, opts.output, qos)
        self.timings = Timings(node, "fuse", self.complaints)
        self.latest = Latest(self._fuse, "mtrmap-elevation", node)
        node.create_subscription(Odometry, opts.odom, self._odom, qos)
        node.create_subscription(PointCloud2, opts.points, self._cloud, qos)
        node.create_subscription(TFMessage, "/tf", self.tf.add, qos)
        latched = QoSProfile(depth=10, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        node.create_subscription(TFMessage, "/tf_static", self.tf.add, latched)
        node.get_logger().info(
            f"fusing {opts.points} with {opts.odom} -> {opts.output} ({opts.window_m:g} m "
            f"window of a {opts.size_m:g} m map at {opts.resolution:g} m)"
        )

    def _cloud(self, msg) -> None:
        self.timings.arrived()
        self.latest.put(msg)

    def _odom(self, msg) -> None:
        with self._lock:
            self.history.append((messages.stamp_ns(msg.header.stamp), msg))

    def _pose_at(self, stamp: int):
        """The odometry message stamped nearest ``stamp`` among the last 2 s: a cloud is placed
        with the pose it was taken from, not the newest (a pitching robot's lidar sweeps metres
        of ground per degree at range)."""
        with self._lock:
            history = list(self.history)
        if not history:
            return None
        return min(history, key=lambda item: abs(item[0] - stamp))[1]

    def _grid(self, x: float, y: float, frame: str) -> ElevationFusion:
        n = int(round(self.opts.size_m / self.opts.resolution))
        res = self.opts.resolution
        origin = tuple((math.floor(v / res) - n // 2) * res for v in (x, y))
        grid = ElevationMap.from_array(np.zeros((n, n), np.float32), res, origin, frame)
        return ElevationFusion(grid, FusionConfig(range_noise_std_m=self.opts.range_noise_std_m))

    def _fuse(self, cloud) -> None:
        start = time.perf_counter()
        stamp = messages.stamp_ns(cloud.header.stamp)
        odom = self._pose_at(stamp)
        if odom is None:
            self.complaints.warn("odom", f"no odometry on {self.opts.odom} yet: clouds wait")
            return
        gap = abs(messages.stamp_ns(odom.header.stamp) - stamp) / 1e9
        if gap > self.opts.pose_tolerance_s:
            self.complaints.warn(
                "odom", f"no odometry on {self.opts.odom} within {self.opts.pose_tolerance_s:g} s "
                "of the clouds' stamps (has it stopped, or do the clocks differ?): clouds "
                "dropped", f"; the nearest is {gap:.2f} s off",
            )  # fmt: skip
            return
        self.complaints.clear("odom")
        if not self.order.accept(stamp):
            return
        try:
            points = messages.points_of(cloud)
            rotation, translation = self._to_map(cloud.header.frame_id, odom)
        except MtrmapError as err:
            self.complaints.warn("cloud", f"cloud on {self.opts.points} not fused: {err}")
            return
        self.complaints.clear("cloud")
        world = points @ rotation.T + translation
        x, y, _ = messages.planar_pose(odom.pose.pose)
        if self.fusion is None:
            self.fusion = self._grid(x, y, odom.header.frame_id)
        self.fusion.add(world, translation)
        window = self.fusion.window(x, y, self.opts.window_m)
        variance = self.fusion.window_variance(x, y, self.opts.window_m)
        msg = messages.gridmap_msg(
            {"elevation": window.heights, "variance": variance},
            window, messages.header(odom.header.frame_id, stamp),
        )  # fmt: skip
        self.publisher.publish(msg)
        self.order.done(stamp)
        self.timings.add(time.perf_counter() - start)

    def _to_map(self, frame: str, odom) -> tuple[np.ndarray, np.ndarray]:
        """Rotation and translation from the cloud's frame to the odometry's."""
        base = odom.child_frame_id or "base_link"
        reached, r, t = self.tf.chain(frame, (odom.header.frame_id, base))
        if reached == base:
            pose = odom.pose.pose
            r_base = messages.rotation_of(pose.orientation)
            p = pose.position
            r, t = r_base @ r, r_base @ t + np.array([p.x, p.y, p.z])
        return r, t

    def close(self) -> None:
        self.latest.stop()
