"""``mtrmap ros2 sim``: the MuJoCo robot as a ROS 2 robot.

It steps :class:`~mtrmap.sim.drive.Vehicle` (the plant of ``mtrmap navigate``) in real time
at ``control_hz`` and, as a robot's drivers would, publishes

- ``nav_msgs/Odometry`` (``odom`` topic): the base's pose in the map frame (``map_frame``,
  child ``base_frame``), its velocity in the base frame: with ``pose`` "odometry" (default)
  the pose the robot estimates (:mod:`mtrmap.sim.odometry`: its wheels and gyro, slip
  included, ``drift`` beyond it), with "true" the simulator's;
- ``nav_msgs/Odometry`` (``ground_truth`` topic, ``/mtrmap/sim/ground_truth``): the true pose,
  for judging a run (as a simulator's ground-truth plugin publishes it);
- ``sensor_msgs/PointCloud2`` (``points`` topic): each turn of the lidar, in the lidar's frame
  (``lidar_frame``), returns only (x, y, z float32);
- ``/tf`` (map -> base_link as ``odom`` has it, every tick), ``/tf_static`` (base_link ->
  lidar, the mount, kept for late joiners), and ``/clock`` (the simulated time, for nodes run
  with use_sim_time).

It takes ``geometry_msgs/Twist`` on ``cmd_vel``: linear.x the centre's speed (m/s), angular.z
the yaw rate (rad/s); an Ackermann robot steers atan(L * angular.z / linear.x). A command
older than ``command_timeout_s`` (0.5 s) brakes the robot, as robot drivers do when their
controller dies. A robot that tips over, leaves the map or whose physics diverges stops; the
node logs why and goes on publishing where it lies.

All stamps are simulated time (the ``/clock``); the plant runs in lockstep with the wall clock
when it can, and slower (``real_time_factor`` in its log) when the machine cannot keep up.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

import numpy as np

from mtrmap.errors import MtrmapError
from mtrmap.grid import ElevationMap
from mtrmap.robots import RobotFile
from mtrmap.ros2 import messages
from mtrmap.ros2.node import die_unless_shutting_down
from mtrmap.sensing.lidar import SpinningLidar
from mtrmap.sensing.raycast import TerrainRaycaster
from mtrmap.sensing.scan import believed_frame, scan_points
from mtrmap.sim.drive import DriveConfig, Vehicle
from mtrmap.sim.odometry import OdometryConfig

NODE_NAME = "mtrmap_sim"


@dataclass
class SimOptions:
    cmd_vel: str = "/cmd_vel"
    odom: str = "/odom"
    points: str = "/points"
    map_frame: str = "map"
    base_frame: str = "base_link"
    lidar_frame: str = "lidar"
    control_hz: float = 50.0
    lidar_hz: float = 10.0
    command_timeout_s: float = 0.5
    seed: int = 0
    pose: str = "odometry"
    drift: float = 0.0
    ground_truth: str = "/mtrmap/sim/ground_truth"


class SimNode:
    def __init__(self, node, terrain: ElevationMap, robot: RobotFile, lidar: SpinningLidar,
                 start: tuple[float, float, float], opts: SimOptions, qos):  # fmt: skip
        from geometry_msgs.msg import Twist
        from nav_msgs.msg import Odometry
        from rclpy.qos import DurabilityPolicy, QoSProfile
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import PointCloud2
        from tf2_msgs.msg import TFMessage

        self.node, self.opts, self.lidar = node, opts, lidar
        self.log = node.get_logger()
        odometry = None
        if opts.pose == "odometry":
            odometry = OdometryConfig.for_drift(opts.drift, seed=opts.seed)
        drive = DriveConfig.for_robot(robot)
        self.vehicle = Vehicle(terrain, drive, robot.robot, robot.steering, None, odometry)
        failure = self.vehicle.start(start)
        if failure:
            raise MtrmapError(f"the robot cannot start at {start}: {failure}")
        x, y, _ = self.vehicle.pose()
        position, _ = self.vehicle.body_frame()
        ground = float(terrain.sample_bilinear(np.array([x]), np.array([y]))[0])
        mount_height = float(position[2] - ground)  # the lidar's mount_z is above the ground
        self.mount = np.array([lidar.mount_x_m, lidar.mount_y_m, lidar.mount_z_m - mount_height])
        self.caster = TerrainRaycaster(terrain)
        self.rng = np.random.default_rng(opts.seed)
        self.wheelbase = robot.robot.wheelbase_m
        self.drive = robot.robot.drivetrain
        self.failure = ""
        self._cmd = (0.0, 0.0, -math.inf)  # speed, yaw rate, wall time received
        self._lock = threading.Lock()
        self.odom_pub = node.create_publisher(Odometry, opts.odom, qos)
        self.truth_pub = node.create_publisher(Odometry, opts.ground_truth, qos)
        self.cloud_pub = node.create_publisher(PointCloud2, opts.points, qos)
        self.tf_pub = node.create_publisher(TFMessage, "/tf", qos)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.tf_static_pub = node.create_publisher(TFMessage, "/tf_static", latched)
        self.clock_pub = node.create_publisher(Clock, "/clock", qos)
        from std_msgs.msg import String

        self.status_pub = node.create_publisher(String, "/mtrmap/sim/status", qos)
        node.create_subscription(Twist, opts.cmd_vel, self._command, qos)
        self.tf_static_pub.publish(TFMessage(transforms=[self._mount_transform()]))
        self._stop = threading.Event()
        self._last = (self._believed()[0], self.vehicle.estimated_pose()[2])
        self._thread = threading.Thread(target=self._run, name="mtrmap-sim", daemon=True)
        self._thread.start()
        self.log.info(
            f"{robot.robot.drive} robot at ({start[0]:.2f}, {start[1]:.2f}, "
            f"{math.degrees(start[2]):.0f} deg) on {terrain.describe()}; lidar "
            f"{lidar.mount_z_m:g} m above the ground at {opts.lidar_hz:g} Hz"
        )

    # -- ROS side --

    def _command(self, msg) -> None:
        with self._lock:
            self._cmd = (float(msg.linear.x), float(msg.angular.z), time.monotonic())

    def _drive_command(self) -> tuple[float, float]:
        """(speed, steering or yaw rate) of the latest /cmd_vel, zero once it is stale."""
        with self._lock:
            speed, rate, when = self._cmd
        if time.monotonic() - when > self.opts.command_timeout_s:
            return 0.0, 0.0
        return speed, self.drive.second_command(speed, rate, self.wheelbase)

    # -- the plant --

    def _run(self) -> None:
        try:
            self._loop()
        except Exception:
            die_unless_shutting_down(self.node, "the sim's plant thread")

    def _loop(self) -> None:
        dt = 1.0 / self.opts.control_hz
        lidar_every = max(1, int(round(self.opts.control_hz / self.opts.lidar_hz)))
        tick, wall0 = 0, time.monotonic()
        while not self._stop.is_set():
            if not self.failure:
                failure = self.vehicle.apply(*self._drive_command(), dt)
                if failure:
                    from std_msgs.msg import String

                    self.failure = failure
                    self.log.error(f"the robot stopped: {failure}")
                    self.status_pub.publish(String(data=failure))
            stamp = int(round(self._sim_time(tick, dt) * 1e9))
            self._publish_state(stamp, dt)
            if tick % lidar_every == 0:
                self._publish_scan(stamp)
            tick += 1
            ahead = tick * dt - (time.monotonic() - wall0)
            if ahead > 0:
                self._stop.wait(ahead)
            if tick % (10 * int(self.opts.control_hz)) == 0:
                factor = tick * dt / max(time.monotonic() - wall0, 1e-9)
                self.log.debug(f"real_time_factor {factor:.2f}")

    def _sim_time(self, tick: int, dt: float) -> float:
        return (tick + 1) * dt

    def _publish_state(self, stamp: int, dt: float) -> None:
        from geometry_msgs.msg import Point, Pose, TransformStamped, Twist, Vector3
        from nav_msgs.msg import Odometry
        from rosgraph_msgs.msg import Clock
        from tf2_msgs.msg import TFMessage

        position, body = self._believed()
        yaw = self.vehicle.estimated_pose()[2]
        q = messages.quaternion_of(body)
        last_position, last_yaw = self._last
        velocity = body.T @ (position - last_position) / dt
        yaw_rate = math.remainder(yaw - last_yaw, 2 * math.pi) / dt
        self._last = (position.copy(), yaw)
        hdr = messages.header(self.opts.map_frame, stamp)
        odom = Odometry(header=hdr, child_frame_id=self.opts.base_frame)
        odom.pose.pose = Pose(position=Point(x=float(position[0]), y=float(position[1]),
                                             z=float(position[2])), orientation=q)  # fmt: skip
        odom.twist.twist = Twist(linear=Vector3(x=float(velocity[0]), y=float(velocity[1]),
                                                z=float(velocity[2])),
                                 angular=Vector3(z=float(yaw_rate)))  # fmt: skip
        self.odom_pub.publish(odom)
        true_position, true_body = self.vehicle.body_frame()
        truth = Odometry(header=hdr, child_frame_id=self.opts.base_frame)
        truth.pose.pose = Pose(position=Point(x=float(true_position[0]), y=float(true_position[1]),
                                              z=float(true_position[2])),
                               orientation=messages.quaternion_of(true_body))  # fmt: skip
        self.truth_pub.publish(truth)
        tf = TransformStamped(header=hdr, child_frame_id=self.opts.base_frame)
        tf.transform.translation = Vector3(x=float(position[0]), y=float(position[1]),
                                           z=float(position[2]))  # fmt: skip
        tf.transform.rotation = q
        self.tf_pub.publish(TFMessage(transforms=[tf]))
        self.clock_pub.publish(Clock(clock=messages.time_msg(stamp)))

    def _believed(self) -> tuple[np.ndarray, np.ndarray]:
        """(3,) position and (3, 3) body-to-map rotation of the base as the robot estimates
        them: its odometry's position and yaw, the IMU's (true) roll and pitch."""
        position, body = self.vehicle.body_frame()
        true, believed = self.vehicle.pose(), self.vehicle.estimated_pose()
        dz = self.vehicle.estimated_height() - float(position[2])
        c, s = math.cos(believed[2] - true[2]), math.sin(believed[2] - true[2])
        turn = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return believed_frame(position, true, believed, dz)[0], turn @ body

    def _publish_scan(self, stamp: int) -> None:
        position, body = self.vehicle.body_frame()
        origin = position + body @ self.mount
        rotation = body @ self.lidar.mount_rotation()
        ranges = scan_points(self.caster, self.lidar, origin, rotation, self.rng)
        ok = np.isfinite(ranges)
        local = ranges[ok][:, None] * self.lidar.directions()[ok]  # the lidar's frame
        local = local[self.caster.on_known(local @ rotation.T + origin)]
        hdr = messages.header(self.opts.lidar_frame, stamp)
        self.cloud_pub.publish(messages.cloud_msg(local, hdr))

    def _mount_transform(self):
        from geometry_msgs.msg import TransformStamped, Vector3

        tf = TransformStamped(header=messages.header(self.opts.base_frame, 0),
                              child_frame_id=self.opts.lidar_frame)  # fmt: skip
        x, y, z = (float(v) for v in self.mount)
        tf.transform.translation = Vector3(x=x, y=y, z=z)
        tf.transform.rotation = messages.quaternion_of(self.lidar.mount_rotation())
        return tf

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
