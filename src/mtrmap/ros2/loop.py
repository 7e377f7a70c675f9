"""The loop's node commands, one place for ``mtrmap ros2 navigate`` and the launch file.

:func:`node_commands` turns :class:`LoopOptions` into the ``mtrmap ros2 ...`` argument list of
each node, named as it shows in the graph. ``mtrmap ros2 navigate`` starts them as child
processes around the MuJoCo robot; ``mtrmap.launch.py`` (``mtrmap ros2 launch-file`` prints
its path) starts the same commands with ROS 2's launch on a robot, where the robot's own
drivers publish the cloud and the odometry, or elevation_mapping the elevation map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path

LAUNCH_FILE = Path(__file__).with_name("launch") / "mtrmap.launch.py"
# LoopOptions fields a launch file on a robot does not take
SIM_ONLY = ("sim", "sim_lidar_hz", "sim_pose", "sim_drift", "mapper_args")


@dataclass
class LoopOptions:
    """Attributes:
    robot: robot file (None: the model's robot); any_robot: use the model with another robot.
    model: student checkpoint, or "default".
    elevation: "mtrmap" runs mtrmap's elevation node on ``points`` and ``odom``; "external"
        takes ``elevation_map`` from elevation_mapping (or any GridMap publisher).
    follower: "mtrmap" runs mtrmap's follower on ``plan``; "none" leaves the Path to another
        controller (Nav2's).
    sim: (terrain file, start "X,Y,YAW_DEG", lidar or None) runs the MuJoCo robot; None on a
        real robot. sim_lidar_hz: its scans a second (None: the sim's 10 Hz). sim_pose,
        sim_drift: what its odometry publishes (the robot's estimate, "odometry", or "true")
        and the estimate's drift (a fraction of the distance).
    cycle_hz, speed_mps, goal_yaw: the planner's rate, the follower's speed, whether the goal's
        yaw is required.
    the rest: topic names.
    """

    robot: str | None = None
    any_robot: bool = False
    model: str = "default"
    elevation: str = "mtrmap"
    follower: str = "mtrmap"
    sim: tuple[str, str, str | None] | None = None
    sim_lidar_hz: float | None = None
    sim_pose: str = "odometry"
    sim_drift: float = 0.0
    cycle_hz: float = 2.0
    speed_mps: float | None = None  # None: the robot file's
    goal_yaw: bool = False
    mapper_args: tuple[str, ...] = ()
    points: str = "/points"
    odom: str = "/odom"
    elevation_map: str = "/elevation_map"
    mtrmap: str = "/mtrmap"
    plan: str = "/plan"
    cmd_vel: str = "/cmd_vel"
    goal: str = "/goal_pose"

    @classmethod
    def from_strings(cls, values: dict[str, str]) -> LoopOptions:
        """From launch arguments (all strings; "" is unset, "true"/"false" booleans)."""
        kwargs = {}
        for f in fields(cls):
            value = values.get(f.name, "")
            if value == "" or f.name in SIM_ONLY:
                continue
            if f.type in ("bool",):
                kwargs[f.name] = value.lower() in ("1", "true", "yes")
            elif f.type == "float":
                kwargs[f.name] = float(value)
            else:
                kwargs[f.name] = value
        opts = cls(**kwargs)
        if opts.elevation not in ("mtrmap", "external"):
            raise ValueError(f"elevation:={opts.elevation}: expected mtrmap or external")
        if opts.follower not in ("mtrmap", "none"):
            raise ValueError(f"follower:={opts.follower}: expected mtrmap or none")
        return opts


def node_commands(opts: LoopOptions) -> dict[str, list[str]]:
    """Node name -> the arguments after ``mtrmap ros2`` that start it."""
    robot = ["--robot", opts.robot] if opts.robot else []
    if opts.any_robot:
        robot.append("--any-robot")
    model = ["--model", opts.model]
    odom = ["--odom", opts.odom]
    out: dict[str, list[str]] = {}
    if opts.sim is not None:
        terrain, start, lidar = opts.sim
        out["mtrmap_sim"] = ["sim", terrain, "--start", start, *robot, *model, *odom,
                             "--points", opts.points, "--cmd-vel", opts.cmd_vel]  # fmt: skip
        if lidar:
            out["mtrmap_sim"] += ["--lidar", lidar]
        if opts.sim_lidar_hz:
            out["mtrmap_sim"] += ["--lidar-hz", str(opts.sim_lidar_hz)]
        out["mtrmap_sim"] += ["--pose", opts.sim_pose, "--drift", f"{100 * opts.sim_drift:g}"]
    if opts.elevation == "mtrmap":
        out["mtrmap_elevation"] = ["elevation", "--points", opts.points, *odom,
                                   "--output", opts.elevation_map]  # fmt: skip
    out["mtrmap_mapper"] = ["mapper", "--input", opts.elevation_map, "--output", opts.mtrmap,
                            *model, *robot, *opts.mapper_args]  # fmt: skip
    out["mtrmap_planner"] = ["planner", "--map", opts.mtrmap, *odom, "--goal", opts.goal,
                             "--path", opts.plan, "--elevation", opts.elevation_map, *robot,
                             *model, "--cycle-hz", str(opts.cycle_hz)]  # fmt: skip
    if opts.goal_yaw:
        out["mtrmap_planner"].append("--goal-yaw")
    if opts.follower == "mtrmap":
        speed = [] if opts.speed_mps is None else ["--speed", str(opts.speed_mps)]
        out["mtrmap_follower"] = ["follower", "--path", opts.plan, *odom,
                                  "--cmd-vel", opts.cmd_vel, *robot, *model, *speed]  # fmt: skip
    return out


def sim_start(start: tuple[float, float, float]) -> str:
    """A start pose (m, m, rad) as the sim's ``--start X,Y,YAW_DEG``."""
    x, y, yaw = start
    return f"{x},{y},{math.degrees(yaw)}"
