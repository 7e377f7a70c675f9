"""``mtrmap ros2 follower``: ``nav_msgs/Path`` and the pose in, ``geometry_msgs/Twist`` out.

The follower of ``mtrmap navigate`` (:class:`~mtrmap.follower.Follower`) at
``rate_hz``: pure pursuit for an Ackermann robot within its turning radius (the Twist's yaw
rate is speed * tan(steering) / wheelbase), pursuit and turns on the spot for a skid robot.

A path's directions are read from its poses, as Nav2 writes reversing paths: a pose reached
moving against its heading is driven backward, one at the same place with another heading is a
turn on the spot. The node sends a zero Twist when the path or the pose is older than
``stale_s`` (0.5 s: the planner and the odometry died or lag), when the path is empty, and
once the robot is abreast of the path's end.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

import numpy as np

from mtrmap.errors import MtrmapError
from mtrmap.follower import Follower, left_path
from mtrmap.paths import TURN
from mtrmap.robots import RobotFile
from mtrmap.ros2 import messages
from mtrmap.ros2.node import Complaints
from mtrmap.sim.drive import DriveConfig

NODE_NAME = "mtrmap_follower"


@dataclass
class FollowerOptions:
    path: str = "/plan"
    odom: str = "/odom"
    cmd_vel: str = "/cmd_vel"
    rate_hz: float = 20.0
    stale_s: float = 0.5
    speed_mps: float | None = None  # None: the robot file's motion.speed_mps


def directions_of(poses: np.ndarray) -> np.ndarray:
    """(N,) +1 forward, -1 backward, 0 turn on the spot into each of (N, 3) poses: the sign of
    the step's projection on the pose's heading; pose 0 takes pose 1's."""
    poses = np.asarray(poses, float).reshape(-1, 3)
    out = np.ones(len(poses), np.int8)
    if len(poses) < 2:
        return out
    step = np.diff(poses[:, :2], axis=0)
    along = step[:, 0] * np.cos(poses[1:, 2]) + step[:, 1] * np.sin(poses[1:, 2])
    turned = np.abs(np.remainder(np.diff(poses[:, 2]) + math.pi, 2 * math.pi) - math.pi) > 1e-6
    still = np.hypot(*step.T) < 1e-6
    out[1:] = np.where(still, np.where(turned, TURN, 1), np.where(along < 0, -1, 1))
    out[0] = out[1]
    return out


class FollowerNode:
    def __init__(self, node, robot: RobotFile, opts: FollowerOptions, qos):
        from geometry_msgs.msg import Twist
        from nav_msgs.msg import Odometry, Path

        self.node, self.opts = node, opts
        self.robot = robot.robot
        self.follower = Follower(
            DriveConfig.for_robot(robot, speed_mps=opts.speed_mps), robot.robot
        )
        self.complaints = Complaints(node.get_logger())
        self._lock = threading.Lock()
        self.pose: tuple[float, float, float] | None = None
        self.pose_at = self.path_at = -math.inf
        self.has_path = False
        self.publisher = node.create_publisher(Twist, opts.cmd_vel, qos)
        node.create_subscription(Path, opts.path, self._path, qos)
        node.create_subscription(Odometry, opts.odom, self._odom, qos)
        node.create_timer(1.0 / opts.rate_hz, self._tick)
        node.get_logger().info(
            f"following {opts.path} with {opts.odom} -> {opts.cmd_vel} at {opts.rate_hz:g} Hz "
            f"({self.robot.drive} drive)"
        )

    def _path(self, msg) -> None:
        poses = messages.poses_of(msg)
        with self._lock:
            self.path_at = time.monotonic()
            if len(poses) < 2:
                self.has_path = False
                return
            try:
                self.follower.follow(poses, directions_of(poses))
            except MtrmapError as err:
                self.complaints.warn("path", f"path on {self.opts.path} not followed",
                                     f": {err}")  # the pose it names changes per path  # fmt: skip
                self.has_path = False
                return
            self.complaints.clear("path")
            self.has_path = True

    def _odom(self, msg) -> None:
        with self._lock:
            self.pose = messages.planar_pose(msg.pose.pose)
            self.pose_at = time.monotonic()

    def _tick(self) -> None:
        self.publisher.publish(messages.twist_msg(*self.command()))

    def command(self) -> tuple[float, float]:
        """(speed m/s, yaw rate rad/s) to send now."""
        now = time.monotonic()
        with self._lock:
            if self.pose is None or now - self.pose_at > self.opts.stale_s:
                self.complaints.warn(
                    "odom", f"no pose on {self.opts.odom} for {self.opts.stale_s:g} s: stopped"
                )  # noqa: E501
                return 0.0, 0.0
            self.complaints.clear("odom")
            if not self.has_path or now - self.path_at > self.opts.stale_s:
                return 0.0, 0.0
            x, y, yaw = self.pose
            cmd = self.follower.command(np.array([x, y]), yaw)
        if cmd is None:
            return 0.0, 0.0
        off = left_path(self.follower.cfg, (x, y), cmd.offset_m)
        if off:  # it stands until a path from where it is comes (the planner's next)
            self.complaints.warn("off", "stopped", f": {off}")
            return 0.0, 0.0
        self.complaints.clear("off")
        return cmd.speed_mps, cmd.yaw_rate_rad_s
