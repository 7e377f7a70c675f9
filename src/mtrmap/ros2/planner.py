"""``mtrmap ros2 planner``: the direction-aware Hybrid A* on the latest MTrMap, replanned each
cycle with ``mtrmap navigate``'s hysteresis (:class:`~mtrmap.navigation.replanner.Replanner`).

Every ``1 / cycle_hz`` s the node takes the newest MTrMap GridMap (``mtrmap ros2 mapper``'s),
pastes it into the robot's MTrMap of everything seen so far (:class:`Canvas`, a grid that grows
to hold each window, the robot and the goal), and plans from the pose on ``odom`` to the
newest ``geometry_msgs/PoseStamped`` on ``goal`` (its yaw is required when ``goal_yaw`` is
set). Unknown cells are allowed at a cost, as in ``navigate``; poses the unseen penalty alone
forbids count as unknown (with the GridMap's ``observed`` layer, the least share over the
headings, for each heading). With an ``elevation`` topic, backing up steep slopes is forbidden
as in ``navigate``.

It publishes the plan as ``nav_msgs/Path`` in the map's frame every cycle (an empty Path when it
has none, so a follower stops) and a ``std_msgs/String`` status: ``following``, ``replanned``,
``reached``, ``no path: WHY`` (the search proved the goal out of reach on what is known, or
the goal's own cells are forbidden seen from near), ``searching`` (this cycle's budget ran
out: the search goes on next cycle, :class:`~mtrmap.navigation.replanner.Replanner`),
``budget spent`` (a search spent mtrmap plan's whole budget without a plan: no proof), or
``waiting: WHAT``. A status change is also logged. A path
through forbidden cells is never published: a plan is only ever the search's, on this cycle's
costmap, or the kept rest of the last one, checked on it.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

import numpy as np

from mtrmap.errors import MtrmapError
from mtrmap.grid import MTrMap
from mtrmap.navigation.loop import (
    STUCK_M,
    NavigateConfig,
    loop_replanner,
    uncertain_as_unknown,
)
from mtrmap.navigation.replanner import BUDGET, SEARCHING
from mtrmap.plan.costmap import DirectionalCostmap
from mtrmap.robots import RobotFile
from mtrmap.ros2 import messages
from mtrmap.ros2.node import Complaints, Periodic, Timings

NODE_NAME = "mtrmap_planner"


@dataclass
class PlannerOptions:
    map: str = "/mtrmap"
    odom: str = "/odom"
    goal: str = "/goal_pose"
    path: str = "/plan"
    status: str = "/mtrmap/status"
    elevation: str | None = None
    stale_s: float = 0.5
    goal_yaw: bool = False


class Canvas:
    """(C, H, W) layers on a grid that grows to hold every window pasted and point included;
    windows must share its resolution and lie whole cells apart (they do when they come from
    one fused map)."""

    def __init__(self, channels: int):
        self.channels = channels
        self.layers: np.ndarray | None = None
        self.resolution = 0.0
        self.origin = (0.0, 0.0)

    def paste(self, values: np.ndarray, resolution: float, origin: tuple[float, float],
              channels: slice = slice(None)) -> None:  # fmt: skip
        """Paste (c, h, w) ``values`` into ``channels`` (all by default)."""
        values = np.asarray(values, np.float32)
        if self.layers is None:
            h, w = values.shape[-2:]
            self.layers = np.full((self.channels, h, w), np.nan, np.float32)
            self.resolution, self.origin = resolution, origin
        if not math.isclose(resolution, self.resolution, rel_tol=1e-6):
            raise MtrmapError(
                f"a map at {resolution:g} m after maps at {self.resolution:g} m: start afresh"
            )
        r0, c0 = self._cell(origin)
        h, w = values.shape[-2:]
        r0, c0 = self._grow(r0, c0, r0 + h, c0 + w)
        self.layers[channels, r0 : r0 + h, c0 : c0 + w] = values

    def include(self, x: float, y: float, margin_m: float) -> None:
        """Grow to hold the square of half side ``margin_m`` around (x, y)."""
        if self.layers is None:
            return
        m = int(math.ceil(margin_m / self.resolution))
        r, c = self._cell((x, y))
        self._grow(r - m, c - m, r + m + 1, c + m + 1)

    def _cell(self, xy) -> tuple[int, int]:
        return (int(round((xy[1] - self.origin[1]) / self.resolution)),
                int(round((xy[0] - self.origin[0]) / self.resolution)))  # fmt: skip

    def _grow(self, r0: int, c0: int, r1: int, c1: int) -> tuple[int, int]:
        """Grow to rows r0..r1, cols c0..c1 (in today's cells); r0, c0 in the grown grid."""
        _, h, w = self.layers.shape
        top, left = max(0, -r0), max(0, -c0)
        bottom, right = max(0, r1 - h), max(0, c1 - w)
        if top or left or bottom or right:
            grown = np.full((self.channels, h + top + bottom, w + left + right), np.nan, np.float32)
            grown[:, top : top + h, left : left + w] = self.layers
            self.layers = grown
            res = self.resolution
            self.origin = (self.origin[0] - left * res, self.origin[1] - top * res)
        return r0 + top, c0 + left


class PlannerNode:
    def __init__(self, node, robot: RobotFile, cfg: NavigateConfig, penalty: float,
                 opts: PlannerOptions, qos):  # fmt: skip
        from geometry_msgs.msg import PoseStamped
        from grid_map_msgs.msg import GridMap
        from nav_msgs.msg import Odometry, Path
        from std_msgs.msg import String

        self.node, self.cfg, self.opts, self.penalty = node, cfg, opts, penalty
        self.robot = robot.robot
        self.log = node.get_logger()
        self.complaints = Complaints(self.log)
        self.timings = Timings(node, "plan", self.complaints, "; lower --cycle-hz",
                               period_s=1.0 / cfg.cycle_hz)  # fmt: skip
        # the stand area's margin at the students' cell size, the MTrMaps' (4 cm)
        self.cost, self.replanner = loop_replanner(robot, cfg, 0.04)
        self.canvas = Canvas(9)  # the 8 directions' P(traversable) and the fused elevation
        self._lock = threading.Lock()
        self._map = self._elevation = self._odom = self._goal = None
        self._odom_at = -math.inf
        self.frame = "map"
        self.status = ""
        self.last_pose: tuple[float, float, float] | None = None
        self.path_pub = node.create_publisher(Path, opts.path, qos)
        self.status_pub = node.create_publisher(String, opts.status, qos)
        # the executor stores the newest inputs; the cycles run in a thread of their own
        node.create_subscription(GridMap, opts.map, self._store("_map"), qos)
        node.create_subscription(Odometry, opts.odom, self._store("_odom"), qos)
        node.create_subscription(PoseStamped, opts.goal, self._store("_goal"), qos)
        if opts.elevation:
            node.create_subscription(GridMap, opts.elevation, self._store("_elevation"), qos)
        self.cycles = Periodic(self._cycle, cfg.cycle_hz, "mtrmap-planner", node)
        self.log.info(
            f"planning on {opts.map} from {opts.odom} to {opts.goal} -> {opts.path} at "
            f"{cfg.cycle_hz:g} Hz ({robot.robot.drive} drive)"
        )

    def _store(self, name: str):
        def store(msg) -> None:
            with self._lock:
                setattr(self, name, msg)
                if name == "_odom":
                    self._odom_at = time.monotonic()

        return store

    # -- one cycle --

    def _cycle(self) -> None:
        with self._lock:
            msg, elevation, odom, goal = self._map, self._elevation, self._odom, self._goal
            self._map = self._elevation = None
            odom_age = time.monotonic() - self._odom_at
        self._take_maps(msg, elevation)
        if odom is None or odom_age > self.opts.stale_s:
            return self._publish(None, f"waiting: no pose on {self.opts.odom}")
        if goal is None:
            return self._publish(None, f"waiting: no goal on {self.opts.goal}")
        if self.canvas.layers is None or np.isnan(self.canvas.layers[0]).all():
            return self._publish(None, f"waiting: no MTrMap on {self.opts.map}")
        pose = messages.planar_pose(odom.pose.pose)
        target = messages.planar_pose(goal.pose)
        target = (target[0], target[1], target[2] if self.opts.goal_yaw else None)
        if math.hypot(target[0] - pose[0], target[1] - pose[1]) <= self.cfg.goal_tolerance_m:
            return self._publish(None, "reached")
        start = time.perf_counter()
        self._plan(pose, target, odom)
        self.timings.add(time.perf_counter() - start)

    def _take_maps(self, msg, elevation) -> None:
        try:
            if msg is not None:
                mtr = messages.mtrmap_of(msg)
                trav = mtr.trav
                if self.cfg.uncertain_as_unknown and self.penalty and "observed" in msg.layers:
                    observed = messages.elevation_of(msg, "observed").heights
                    trav = uncertain_as_unknown(
                        trav, np.broadcast_to(observed, trav.shape), self.penalty,
                        self.cfg.min_probability,
                    )  # fmt: skip
                self.canvas.paste(trav, mtr.resolution, mtr.origin, slice(0, 8))
                self.frame = msg.header.frame_id or self.frame
            if elevation is not None:
                emap = messages.elevation_of(elevation)
                self.canvas.paste(emap.heights[None], emap.resolution, emap.origin, slice(8, 9))
        except MtrmapError as err:
            self.complaints.warn("map", f"map not used: {err}")
            return
        self.complaints.clear("map")

    def _plan(self, pose, goal, odom) -> None:
        margin = self.cfg.goal_tolerance_m + max(self.robot.length_m, self.robot.width_m) + 1.0
        canvas = self.canvas
        for x, y in ((pose[0], pose[1]), (goal[0], goal[1])):
            canvas.include(x, y, margin)
        whole = MTrMap(resolution=canvas.resolution, origin=canvas.origin,
                       trav=canvas.layers[:8])  # fmt: skip
        costmap = DirectionalCostmap.from_mtrmap(whole, self.robot.length_m / 2, self.cost)
        if self.cfg.reverse and np.isfinite(canvas.layers[8]).any():
            from mtrmap.grid import ElevationMap

            emap = ElevationMap.from_array(canvas.layers[8], canvas.resolution, canvas.origin)
            costmap.limit_reverse_slopes(
                emap, self.cfg.max_reverse_climb_deg, self.cfg.max_reverse_descent_deg
            )
        stuck = self._stuck(pose)
        rotation = messages.rotation_of(odom.pose.pose.orientation)
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, rotation[2, 2]))))
        committed = tilt > self.cfg.commit_tilt_deg
        decision = self.replanner.update(costmap, pose, goal, stuck, committed)
        self.last_pose = pose if decision.path is not None else None
        if decision.path is None:
            words = {SEARCHING: "searching", BUDGET: "budget spent"}
            return self._publish(None, words.get(decision.reason, f"no path: {decision.reason}"))
        self._publish(decision.path, "replanned" if decision.replanned else "following")

    def _stuck(self, pose) -> bool:
        """The robot followed last cycle's plan and did not move (1 cm; a skid robot's turn
        on the spot counts, a radian a metre)."""
        if self.last_pose is None:
            return False
        return self.robot.drivetrain.motion(self.last_pose, pose) < STUCK_M

    def _publish(self, path, status: str) -> None:
        from std_msgs.msg import String

        stamp = self.node.get_clock().now().nanoseconds
        hdr = messages.header(self.frame, stamp)
        self.path_pub.publish(messages.path_msg(np.zeros((0, 3)) if path is None else path, hdr))
        self.status_pub.publish(String(data=status))
        if status.split(":")[0] != self.status.split(":")[0]:
            self.log.info(f"status: {status}")
        self.status = status

    def close(self) -> None:
        self.cycles.stop()
