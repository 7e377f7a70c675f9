"""``mtrmap ros2 navigate``: the closed loop with each part in its own process, over ROS 2.

It starts the five nodes (``sim``, ``elevation``, ``mapper``, ``planner``, ``follower``) as
child processes on a private domain (``ROS_DOMAIN_ID``, discovery on localhost only, unless the
caller's environment already sets them), waits until each shows in the graph, sends the goal
(``geometry_msgs/PoseStamped`` on ``/goal_pose``, repeated every second for late joiners) and
judges the run from the outside, on the simulated robot's odometry and the planner's status,
by ``mtrmap navigate``'s rules (:data:`mtrmap.navigation.loop.REASONS`): reached within the
goal tolerance; the give-up rule of :mod:`mtrmap.navigation.verdict` (no path, stall) fed
with each planner status and the pose then; a tilt past 45 degrees; the sim's own verdict
(left the map, physics); or the time limit. Time is the simulation's (the odometry's stamps).

With ``record``, every topic of the loop is written into a ROS 2 bag (MCAP) as it arrives, in
a hidden sibling renamed onto the path when the run ends. The children get SIGTERM if this
process dies (PR_SET_PDEATHSIG), and on Ctrl-C or SIGTERM each is stopped in turn: no orphans.
"""

from __future__ import annotations

import ctypes
import math
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mtrmap.errors import MtrmapError
from mtrmap.mapping.rolling import TOLERANCE_M
from mtrmap.navigation.loop import NavigateConfig, error_stats
from mtrmap.navigation.replanner import BUDGET, PROVED, SEARCHING
from mtrmap.navigation.verdict import Judge, believed_arrival
from mtrmap.ros2 import messages
from mtrmap.ros2.loop import LoopOptions, sim_start
from mtrmap.ros2.loop import node_commands as node_commands_of
from mtrmap.sensing.fusion import height_error
from mtrmap.sim.drive import DriveConfig

NODES = ("mtrmap_sim", "mtrmap_elevation", "mtrmap_mapper", "mtrmap_planner", "mtrmap_follower")
# topic -> message type, every topic of the loop (what --record writes)
TOPICS = {
    "/odom": "nav_msgs/msg/Odometry",
    "/points": "sensor_msgs/msg/PointCloud2",
    "/elevation_map": "grid_map_msgs/msg/GridMap",
    "/mtrmap": "grid_map_msgs/msg/GridMap",
    "/plan": "nav_msgs/msg/Path",
    "/cmd_vel": "geometry_msgs/msg/Twist",
    "/goal_pose": "geometry_msgs/msg/PoseStamped",
    "/mtrmap/status": "std_msgs/msg/String",
    "/mtrmap/sim/status": "std_msgs/msg/String",
    "/mtrmap/sim/ground_truth": "nav_msgs/msg/Odometry",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/tf_static": "tf2_msgs/msg/TFMessage",
    "/clock": "rosgraph_msgs/msg/Clock",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
}
# the nodes' parts as their /diagnostics name them -> RESULT.json's compute_ms key
PARTS = {"mtrmap_elevation: fuse": "fuse", "mtrmap_mapper: map": "map",
         "mtrmap_planner: plan": "plan"}  # fmt: skip


@dataclass
class Task:
    terrain: Path
    start: tuple[float, float, float]
    goal: tuple[float, float, float | None]
    robot: str | None = None
    model: str = "default"
    lidar: str | None = None
    lidar_hz: float | None = None  # the sim's scans a second (None: its 10 Hz)
    cfg: NavigateConfig = field(default_factory=NavigateConfig)
    # the mapper as mtrmap navigate's: its rolling tolerance (the node's own default is 0,
    # every map equal to mtrmap map's)
    mapper_args: tuple[str, ...] = ("--tolerance", str(TOLERANCE_M))
    any_robot: bool = False


def task_robot(task: Task):
    """The task's :class:`~mtrmap.robots.RobotFile`: its robot file, or its model's robot."""
    from mtrmap.models.checkpoint import read_meta
    from mtrmap.pretrained import pretrained_student
    from mtrmap.robots import load_robot, robot_for_model

    if task.robot:
        return load_robot(task.robot)
    model = pretrained_student() if task.model == "default" else Path(task.model)
    return robot_for_model(read_meta(model), str(model))


def private_environment() -> dict[str, str]:
    """The children's environment: the caller's, with a domain of this run's own and
    discovery on localhost where the caller set neither."""
    env = dict(os.environ)
    env.setdefault("ROS_DOMAIN_ID", str(102 + os.getpid() % 120))
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return env


def _die_with_parent() -> None:
    """In the child, before exec: SIGTERM when the parent dies, even by SIGKILL."""
    libc = ctypes.CDLL("libc.so.6", use_errno=True)
    libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def node_commands(task: Task) -> dict[str, list[str]]:
    """The five nodes' ``mtrmap ros2`` arguments for ``task`` (:mod:`mtrmap.ros2.loop`)."""
    opts = LoopOptions(
        robot=task.robot, any_robot=task.any_robot, model=task.model,
        sim=(str(task.terrain), sim_start(task.start), task.lidar),
        sim_lidar_hz=task.lidar_hz, sim_pose=task.cfg.pose, sim_drift=task.cfg.drift,
        cycle_hz=task.cfg.cycle_hz, speed_mps=task.cfg.speed_mps,
        goal_yaw=task.goal[2] is not None, mapper_args=task.mapper_args,
    )  # fmt: skip
    return node_commands_of(opts)


class Run:
    """One navigation over ROS 2: the children, the judging node, the record."""

    def __init__(self, task: Task, logs: Path, record: Path | None = None):
        self.task, self.logs, self.record = task, logs, record
        self.env = private_environment()
        self.procs: dict[str, subprocess.Popen] = {}
        self.odom: list[tuple[float, float, float, float, float]] = []  # t, x, y, yaw, tilt
        self.roll_pitch: list[tuple[float, float]] = []
        self.statuses: list[str] = []
        self.sim_status = ""
        self.diagnostics: dict[str, dict[str, str]] = {}  # status name -> its values
        self.plan = np.zeros((0, 2))
        self.offsets: list[float] = []
        self.estimate: tuple[float, float] | None = None  # the robot's latest on /odom
        self.pose_errors: list[float] = []
        self.seen = MapCoverage(task.terrain)
        self._lock = threading.Lock()
        self.judge = Judge.of(task.cfg, task_robot(task).robot.drivetrain.turns_on_spot)
        self._judged, self._judged_t = 0, None  # statuses fed to the judge, and when

    # -- processes --

    def start_nodes(self) -> None:
        self.logs.mkdir(parents=True, exist_ok=True)
        for name, args in node_commands(self.task).items():
            log = (self.logs / f"{name}.log").open("w")
            self.procs[name] = subprocess.Popen(
                [sys.executable, "-m", "mtrmap.cli", "ros2", *args],
                env=self.env, stdout=log, stderr=subprocess.STDOUT,
                preexec_fn=_die_with_parent,
            )  # fmt: skip

    def stop_nodes(self) -> None:
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        deadline = time.monotonic() + 3.0
        for proc in self.procs.values():
            try:
                proc.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()

    def _dead_node(self) -> str:
        for name, proc in self.procs.items():
            if proc.poll() is not None:
                tail = (self.logs / f"{name}.log").read_text().strip().splitlines()[-3:]
                return f"{name} exited with {proc.returncode}: {' | '.join(tail)}"
        return ""

    # -- judging --

    def run(self) -> dict:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        os.environ.update(
            ROS_DOMAIN_ID=self.env["ROS_DOMAIN_ID"],
            ROS_AUTOMATIC_DISCOVERY_RANGE=self.env["ROS_AUTOMATIC_DISCOVERY_RANGE"],
        )
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=int(self.env["ROS_DOMAIN_ID"]))
        node = rclpy.create_node("mtrmap_navigate", context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        spin = threading.Thread(target=executor.spin, daemon=True)
        recorder = None
        try:
            self._wire(node)
            if self.record is not None:
                recorder = Recorder(node, self.record)
            spin.start()
            self.start_nodes()
            self._wait_for_graph(node)
            return self._judge(node)
        finally:
            self.stop_nodes()
            executor.shutdown()
            if recorder is not None:
                recorder.close()
            node.destroy_node()
            context.try_shutdown()

    def _wire(self, node) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseStamped
        from grid_map_msgs.msg import GridMap
        from nav_msgs.msg import Odometry, Path
        from std_msgs.msg import String

        # judged on the truth; the robot's own estimate on /odom for its tracking and error
        node.create_subscription(Odometry, "/mtrmap/sim/ground_truth", self._on_odom, 10)
        node.create_subscription(Odometry, "/odom", self._on_estimate, 10)
        node.create_subscription(String, "/mtrmap/status", self._on_status, 10)
        node.create_subscription(String, "/mtrmap/sim/status", self._on_sim, 10)
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 10)
        node.create_subscription(Path, "/plan", self._on_plan, 10)
        node.create_subscription(GridMap, "/elevation_map", self.seen.add, 10)
        self.goal_pub = node.create_publisher(PoseStamped, "/goal_pose", 10)

    def _on_odom(self, msg) -> None:
        t = messages.stamp_ns(msg.header.stamp) / 1e9
        x, y, yaw = messages.planar_pose(msg.pose.pose)
        r = messages.rotation_of(msg.pose.pose.orientation)
        roll, pitch = math.atan2(r[2, 1], r[2, 2]), -math.asin(max(-1.0, min(1.0, r[2, 0])))
        with self._lock:
            self.odom.append((t, x, y, yaw))
            self.roll_pitch.append((roll, pitch))

    def _on_estimate(self, msg) -> None:
        x, y, _ = messages.planar_pose(msg.pose.pose)
        with self._lock:
            self.estimate = (x, y)
            if self.odom:  # its error against the latest truth
                self.pose_errors.append(math.hypot(x - self.odom[-1][1], y - self.odom[-1][2]))
            if len(self.plan) > 1:  # the plan is in the frame the robot believes in
                self.offsets.append(offset_from(np.array([x, y]), self.plan))

    def _on_plan(self, msg) -> None:
        poses = messages.poses_of(msg)[:, :2]
        with self._lock:
            self.plan = poses

    def _on_diagnostics(self, msg) -> None:
        with self._lock:
            for status in msg.status:
                self.diagnostics[status.name] = {v.key: v.value for v in status.values}

    def _on_status(self, msg) -> None:
        with self._lock:
            self.statuses.append(msg.data)

    def _on_sim(self, msg) -> None:
        self.sim_status = msg.data

    def _wait_for_graph(self, node, timeout: float = 120.0) -> None:
        deadline = time.monotonic() + timeout
        while not set(NODES) <= set(node.get_node_names()):
            dead = self._dead_node()
            if dead:
                raise MtrmapError(f"a node did not start: {dead}")
            if time.monotonic() > deadline:
                missing = set(NODES) - set(node.get_node_names())
                raise MtrmapError(f"nodes {sorted(missing)} never showed in the graph")
            time.sleep(0.1)

    def _goal_msg(self):
        from geometry_msgs.msg import Point, Pose, PoseStamped

        x, y, yaw = self.task.goal
        pose = Pose(position=Point(x=float(x), y=float(y)),
                    orientation=messages.quaternion(0, 0, yaw or 0.0))  # fmt: skip
        return PoseStamped(header=messages.header("map", 0), pose=pose)

    def _judge(self, node) -> dict:
        cfg, task = self.task.cfg, self.task
        speed = cfg.speed_mps or task_robot(task).motion_limits().speed_mps
        limit = cfg.time_limit_for(math.hypot(task.goal[0] - task.start[0],
                                              task.goal[1] - task.start[1]), speed)  # fmt: skip
        reason = detail = ""
        last_goal = 0.0
        wall0 = time.monotonic()
        while not reason:
            if time.monotonic() - last_goal > 1.0:
                self.goal_pub.publish(self._goal_msg())
                last_goal = time.monotonic()
            time.sleep(0.05)
            reason, detail = self._verdict(limit)
            dead = self._dead_node()
            if not reason and dead:
                reason, detail = "physics", f"a node died: {dead}"
            if not reason and time.monotonic() - wall0 > 10 * limit + 120:
                reason, detail = "time out", "the simulation made no progress in wall time"
        return self._result(reason, detail)

    def _verdict(self, limit: float) -> tuple[str, str]:
        cfg = self.task.cfg
        with self._lock:
            if not self.odom:
                return "", ""
            t, x, y, yaw = self.odom[-1]
            roll, pitch = self.roll_pitch[-1]
            statuses = list(self.statuses)
        goal = self.task.goal
        if math.hypot(goal[0] - x, goal[1] - y) <= cfg.goal_tolerance_m:
            return "reached", "reached the goal"
        with self._lock:
            believed = self.estimate
        lost = believed_arrival(goal, (x, y), believed, cfg) if believed else ""
        if lost:
            return "lost", lost
        if max(abs(roll), abs(pitch)) > math.radians(DriveConfig().max_tilt_deg):
            return (
                "tilt",
                f"tipped over: roll {math.degrees(roll):.0f}°, pitch {math.degrees(pitch):.0f}°",
            )
        if self.sim_status:
            from mtrmap.navigation.loop import _reason_of

            return _reason_of(self.sim_status), self.sim_status
        if t >= limit:
            return "time out", f"time limit {limit:.0f} s passed"
        for status in statuses[self._judged :]:
            self._judged += 1
            verdict = self._judge_status(status, t, (x, y, yaw))
            if verdict[0]:
                return verdict
        return "", ""

    def _judge_status(self, status: str, t: float, pose) -> tuple[str, str]:
        """Feed one planner status (:mod:`mtrmap.ros2.planner`'s words) at simulated time
        ``t`` and ``pose`` to the give-up rule."""
        since, self._judged_t = self._judged_t, t
        if status in ("following", "replanned"):
            stall = self.judge.following(t - since if since is not None else 0.0, pose)
            return ("stall", stall) if stall else ("", "")
        why = {"searching": SEARCHING, "budget spent": BUDGET}.get(status)
        if why is None and status.startswith("no path: "):
            why = status[len("no path: ") :]
        if why is None:  # waiting, reached: the judge has nothing to weigh
            return "", ""
        detail = self.judge.standing(t, why if why != "no path" else PROVED)
        return ("no path", detail) if detail else ("", "")

    def _result(self, reason: str, detail: str) -> dict:
        with self._lock:
            odom, rp, statuses = list(self.odom), list(self.roll_pitch), list(self.statuses)
            pose_errors = list(self.pose_errors)
            offsets = np.array(self.offsets or [0.0])
        track = np.array([row[1:3] for row in odom]) if odom else np.zeros((0, 2))
        t, x, y, yaw = odom[-1] if odom else (0.0, *self.task.start)
        rp = np.abs(np.array(rp)) if rp else np.zeros((1, 2))
        return {
            "success": reason == "reached",
            "reason": reason,
            "final_x": round(x, 4),
            "final_y": round(y, 4),
            "final_yaw_deg": round(math.degrees(yaw), 4),
            "time_s": round(t - (odom[0][0] if odom else 0.0), 4),
            "distance_m": round(float(np.hypot(*np.diff(track, axis=0).T).sum()), 4)
            if len(track) > 1
            else 0.0,  # noqa: E501
            "max_roll_deg": round(math.degrees(float(rp[:, 0].max())), 4),
            "max_pitch_deg": round(math.degrees(float(rp[:, 1].max())), 4),
            "detail": detail,
            "replans": sum(s == "replanned" for s in statuses),
            "cycles": sum(not s.startswith("waiting") for s in statuses),
            "observed_fraction": round(self.seen.fraction(), 4),
            "map_error_m": self.seen.error(),
            "pose": self.task.cfg.pose,
            "pose_error_m": error_stats(pose_errors or [0.0]),
            **self._compute(),
            "cycle_hz": self.task.cfg.cycle_hz,
            "max_offset_m": round(float(offsets.max()), 4),
            "p95_offset_m": round(float(np.percentile(offsets, 95)), 4),
            **self._recomputed(),
            "track": [[round(v, 4) for v in row] for row in odom[:: max(1, len(odom) // 2000)]],
        }

    def _compute(self) -> dict:
        """compute_ms per part from the nodes' last /diagnostics (median and p95 ms over the
        run) and keeps_up: each part's p95 within the cycle. The parts run in their own
        processes, a pipeline, so the loop keeps its rate when every stage does (in
        ``mtrmap navigate`` they run one after another and their sum must fit)."""
        with self._lock:
            diagnostics = dict(self.diagnostics)
        compute = {}
        for name, part in PARTS.items():
            values = diagnostics.get(name, {})
            compute[part] = {k: float(values.get(f"{k}_ms", "nan")) for k in ("median", "p95")}
        period_ms = 1000.0 / self.task.cfg.cycle_hz
        keeps_up = all(v["p95"] <= period_ms for v in compute.values())  # NaN: False
        return {"compute_ms": compute, "keeps_up": keeps_up}

    def _recomputed(self) -> dict:
        with self._lock:
            values = self.diagnostics.get("mtrmap_mapper: map", {})
        keys = ("recomputed_fraction", "changed_fraction", "new_fraction")
        return {k: float(values.get(k, "nan")) for k in keys}


class MapCoverage:
    """The fused elevation windows a run published, against the terrain it drove on: the
    share of the terrain's cells observed and the fused heights' error (the windows are in
    the map frame, the terrain's)."""

    def __init__(self, terrain_path: Path):
        from mtrmap.io import load_elevation

        self.terrain = load_elevation(terrain_path)
        self.fused = np.full(self.terrain.shape, np.nan, np.float32)
        self._lock = threading.Lock()

    def add(self, msg) -> None:
        try:
            window = messages.elevation_of(msg)
        except MtrmapError:
            return
        t = self.terrain
        r0, c0 = (int(v) for v in t.world_to_index(*window.cell_to_world(0, 0)))
        rows, cols = window.shape
        # the window's part that lies on the terrain
        tr, tc = (
            slice(max(r0, 0), min(r0 + rows, t.shape[0])),
            slice(max(c0, 0), min(c0 + cols, t.shape[1])),
        )
        if tr.start >= tr.stop or tc.start >= tc.stop:
            return
        part = window.heights[tr.start - r0 : tr.stop - r0, tc.start - c0 : tc.stop - c0]
        with self._lock:
            view = self.fused[tr, tc]
            view[np.isfinite(part)] = part[np.isfinite(part)]

    def fraction(self) -> float:
        with self._lock:
            return float(np.isfinite(self.fused).mean())

    def error(self) -> dict[str, float]:
        """Median and p95 of |fused - true| (m) over the cells observed."""
        with self._lock:
            return height_error(self.fused, self.terrain.heights)


def offset_from(xy: np.ndarray, path: np.ndarray) -> float:
    """Distance (m) from point ``xy`` (2,) to the polyline ``path`` (N, 2), N >= 2."""
    a, b = path[:-1], path[1:]
    ab = b - a
    t = np.clip(((xy - a) * ab).sum(1) / np.maximum((ab * ab).sum(1), 1e-12), 0.0, 1.0)
    return float(np.hypot(*(a + t[:, None] * ab - xy).T).min())


class Recorder:
    """Every topic of :data:`TOPICS` into a ROS 2 bag (MCAP), written as it arrives."""

    def __init__(self, node, path: Path):
        from rosbags.rosbag2 import StoragePlugin, Writer

        from mtrmap.io.gridmap import _typestore
        from mtrmap.ros2.interfaces import PACKAGES

        self.path = Path(path)
        if self.path.exists():
            raise MtrmapError(f"{path} exists; ROS 2 bags are folders and are never overwritten")
        store = _typestore()
        from rosbags.typesys import get_types_from_msg

        tf_text = PACKAGES["tf2_msgs"][0]["TFMessage"]
        store.register(get_types_from_msg(tf_text, "tf2_msgs/msg/TFMessage"))
        self.tmp = self.path.with_name(f".{self.path.name}.partial")
        if self.tmp.exists():
            import shutil

            shutil.rmtree(self.tmp)
        self.writer = Writer(self.tmp, version=8, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        self._lock = threading.Lock()
        self.count = 0
        import importlib

        for topic, msgtype in TOPICS.items():
            conn = self.writer.add_connection(topic, msgtype, typestore=store)
            pkg, _, name = msgtype.split("/")
            cls = getattr(importlib.import_module(f"{pkg}.msg"), name)
            qos = 10
            if topic == "/tf_static":
                from rclpy.qos import DurabilityPolicy, QoSProfile

                qos = QoSProfile(depth=10, durability=DurabilityPolicy.TRANSIENT_LOCAL)
            node.create_subscription(cls, topic, self._writer_for(conn), qos, raw=True)

    def _writer_for(self, conn):
        def write(raw: bytes) -> None:
            with self._lock:
                if self.writer is not None:
                    self.writer.write(conn, time.time_ns(), bytes(raw))
                    self.count += 1

        return write

    def close(self) -> None:
        with self._lock:
            writer, self.writer = self.writer, None
        if writer is not None:
            writer.close()
            self.tmp.rename(self.path)
