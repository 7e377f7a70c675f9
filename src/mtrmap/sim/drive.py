"""Drive a path in the simulation: place the robot at its start, let it settle, follow the path
with pure pursuit, and judge the drive (issue 11, section 3).

A path is (N, 3) poses (x, y, yaw) of the robot's *centre*, the body origin of
:class:`~mtrmap.robot.RobotSpec` (chassis centre at axle height, midway between the axles):
the point :mod:`mtrmap.sim.placement` places and rollouts record. Map frame, metres, yaw in
radians counter-clockwise from +x. The follower reads only the path's (x, y); its yaws give
the start heading.

Pure pursuit for a reference point ahead of the rear axle: the centre sits b = L/2 ahead of
the rear axle, so the circle through the centre and the look-ahead point P, about a turn
centre on the rear-axle line, has radius R = (ld + 2 b cos a) / (2 sin a) at the rear axle,
with ld = |P - centre| and a the bearing of P from the body's heading. The steering angle is
atan(L / R) = atan2(2 L sin a, ld + L cos a); on a circle of the path it is exact.

A skid-steer robot (:data:`mtrmap.drives.SKID`) pursues the same look-ahead point about
its centre: the circle through the centre and P has curvature 2 sin(a) / ld, and the robot is
told the yaw rate speed x curvature (capped at ``max_yaw_rate_deg_s``). Where the path turns
on the spot (consecutive poses at one (x, y), direction 0 in :mod:`mtrmap.paths`) it stops and
turns to the pose's yaw first.

A drive succeeds iff it ends within ``goal_tolerance_m`` of the last pose (and within
``goal_yaw_tolerance_deg`` of the goal heading when one is given), |roll| and |pitch| never
exceed ``max_tilt_deg``, it never stalls (progress along the path < ``stall_distance_m`` in
``stall_time_s``), it never strays more than ``max_cross_track_m`` from the path, and it ends
within the time limit.
"""

from __future__ import annotations

import csv
import math
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import ndimage

from mtrmap.config import require
from mtrmap.errors import MtrmapError
from mtrmap.follower import (  # noqa: F401  (PathTrack and pursuit: their old home)
    Follower,
    PathTrack,
    left_path,
    pure_pursuit_curvature,
    pure_pursuit_steer,
    pursuit_command,
    segments,
    turn_rate,
    wrap,
)
from mtrmap.grid import ElevationMap
from mtrmap.paths import TURN, direction_runs, with_spot_turns
from mtrmap.robot import RobotSpec, SteeringSpec, circumcircle_radius
from mtrmap.robots import RobotFile
from mtrmap.sim.config import PhysicsConfig
from mtrmap.sim.mujoco_scene import TerrainScene, import_mujoco
from mtrmap.sim.odometry import Odometry, OdometryConfig
from mtrmap.sim.placement import Placement, footprint_has_unknown, place

TRACK_COLUMNS = ("t_s", "x_m", "y_m", "yaw_rad", "roll_rad", "pitch_rad", "progress_m", "offset_m")


@dataclass(frozen=True)
class DriveConfig:
    """How the follower drives and how a drive is judged. ``DriveConfig()`` is the default
    motion's (0.5 m/s) with the Hunter SE's turns; a robot's own is
    :meth:`DriveConfig.for_robot` (its file's speeds, yaw rate and planning radius), which every
    command and the loop use.

    Attributes:
        speed_mps: cruise speed of the rear-axle centre (issue 11: 0.5 m/s).
        lookahead_min_m, lookahead_time_s: pure-pursuit look-ahead distance along the path,
            max(lookahead_min_m, lookahead_time_s * speed): 0.35 m at 0.5 m/s. Pure pursuit
            cuts a bend's entry and exit by about the look-ahead squared over twice the
            radius; at 0.6 m the robot strayed up to 7 cm from the planner's tightest bends,
            at 0.35 m up to 3.3 cm, on flat, sloped (20 deg) and rough ground alike
            (benchmarks/follower.py), well inside the planner's 8 cm margin.
        slow_distance_m, min_speed_mps: within this distance of the path's end the speed
            falls linearly, to no less than min_speed_mps (or the cruise speed if lower).
            The default is the labelling protocol's 0.2 m/s: at 0.1 m/s the simulated wheel
            speed loop stick-slips on slopes near the climbing limit and stalls on a 27 deg
            ramp that it climbs at 0.2 m/s.
        arrive_distance_m: the robot stops once its centre is this close to the last pose,
            or abreast of or past it.
        goal_tolerance_m, goal_yaw_tolerance_deg: success radius and heading tolerance.
        max_tilt_deg: |roll| or |pitch| beyond this ends the drive as a failure.
        stall_distance_m, stall_time_s: less progress than this along the path in this long
            is a stall.
        max_cross_track_m: the centre farther than this from the path ends the drive ("left
            the path", with the offset): the ground beside the path is not what the plan
            checked. 1 m: 30 times the follower's largest tracking error on the planner's
            bends (3.3 cm, benchmarks/follower.py), and over the 0.25 m at which the closed
            loop replans from where the robot is.
        time_limit_s: None: 1.5 x path length / speed + 10 s.
        settle_time_s: the longest hold with zero command before driving (it ends early once
            the robot is at rest).
        control_hz, record_hz: follower update rate and track recording rate.
        drop_gap_m: the robot is placed this far above the ground.
        reverse_speed_mps: the speed backward (a path's reversing parts; the labelling
            protocol's 0.2 m/s, at which the labels were driven).
        curve_speed_mps, curve_radius_m: the speed on a bend of ``curve_radius_m`` (the
            planner's tightest turn) or tighter; between straight and that bend the speed
            falls linearly with the path's curvature, read over the look-ahead plus
            ``curve_preview_m`` ahead so that the robot has slowed before the bend (its
            look-ahead follows the speed). Off by default (the cruise speed): at 0.5 m/s it
            took the Hunter SE 25-45 % longer through bends and reduced its tracking error
            by under 0.5 cm once the look-ahead was short (benchmarks/follower.py); a faster
            robot may need it.
        max_yaw_rate_deg_s: skid robots: the largest yaw rate asked for, driving or turning
            on the spot (120 deg/s: each side at 0.55 m/s on the Hunter SE's track). The
            robot turns slower than asked (its wheels slip sideways): Coulomb friction gives
            about half for a square layout, and a drive's geared wheels
            (:func:`drive_physics`) reach three quarters of that in MuJoCo
            (docs/guide/robots.md).
        turn_tolerance_deg, turn_time_s: a turn on the spot ends within this of its yaw; one
            that takes longer than ``turn_time_s`` fails ("could not turn on the spot"): 60 s
            (geared wheels turn the shipped skid robots at 21-33 deg/s asked for 57, bare
            ones at 3-16, benchmarks/skid_turn.py).
        turn_min_yaw_rate_deg_s: turning on the spot, the asked yaw rate falls with the error
            left (3/s) but not below this (at 50 Hz, 1.2 degrees a control step).
    """

    speed_mps: float = 0.5
    lookahead_min_m: float = 0.35
    lookahead_time_s: float = 0.7
    slow_distance_m: float = 0.5
    min_speed_mps: float = 0.2
    arrive_distance_m: float = 0.05
    goal_tolerance_m: float = 0.5
    goal_yaw_tolerance_deg: float = 30.0
    max_tilt_deg: float = 45.0
    stall_distance_m: float = 0.05
    stall_time_s: float = 3.0
    max_cross_track_m: float = 1.0
    time_limit_s: float | None = None
    settle_time_s: float = 1.0
    control_hz: float = 50.0
    record_hz: float = 20.0
    drop_gap_m: float = 0.01
    reverse_speed_mps: float = 0.2
    curve_speed_mps: float = 0.5
    curve_radius_m: float = 1.75
    curve_preview_m: float = 0.5
    max_yaw_rate_deg_s: float = 120.0
    turn_min_yaw_rate_deg_s: float = 60.0
    turn_tolerance_deg: float = 3.0
    turn_time_s: float = 60.0

    @classmethod
    def for_robot(cls, robot: RobotFile, **fields) -> DriveConfig:
        """The follower of ``robot``: the speeds of its motion section (or of the stated
        default), for a robot that turns on the spot its yaw rate, and bends (when
        ``curve_speed_mps`` slows them) read against its planning radius. ``fields``
        override; one given as None is left to the robot."""
        motion = robot.motion_limits()
        fields = {k: v for k, v in fields.items() if v is not None}
        values = {
            "speed_mps": motion.speed_mps,
            "reverse_speed_mps": motion.reverse_speed_mps,
            "curve_radius_m": robot.planning_radius_m,
        }
        if motion.yaw_rate_deg_s is not None:
            values["max_yaw_rate_deg_s"] = motion.yaw_rate_deg_s
        values.update(fields)
        values.setdefault("curve_speed_mps", values["speed_mps"])  # off unless asked for
        return cls(**values)

    def __post_init__(self) -> None:
        require(
            self,
            speed_mps="(0, 5]",
            lookahead_min_m="(0, inf)",
            lookahead_time_s="[0, inf)",
            slow_distance_m="[0, inf)",
            min_speed_mps="(0, inf)",
            arrive_distance_m="(0, inf)",
            goal_tolerance_m="(0, inf)",
            goal_yaw_tolerance_deg="(0, 180]",
            max_tilt_deg="(0, 90]",
            stall_distance_m="[0, inf)",
            stall_time_s="(0, inf)",
            max_cross_track_m="(0, inf)",
            settle_time_s="[0, inf)",
            control_hz="(0, 1000]",
            record_hz="(0, 1000]",
            drop_gap_m="[0, inf)",
            reverse_speed_mps="(0, 5]",
            curve_speed_mps="(0, 5]",
            curve_radius_m="(0, inf)",
            curve_preview_m="[0, inf)",
            max_yaw_rate_deg_s="(0, 360]",
            turn_min_yaw_rate_deg_s="(0, 360]",
            turn_tolerance_deg="(0, 45]",
            turn_time_s="(0, inf)",
        )
        if self.time_limit_s is not None:
            require(self, time_limit_s="(0, inf)")

    @property
    def lookahead_m(self) -> float:
        """The look-ahead at cruise speed (the longest)."""
        return self.lookahead_at(self.speed_mps)

    def lookahead_at(self, speed_mps: float) -> float:
        return max(self.lookahead_min_m, self.lookahead_time_s * speed_mps)

    def speed_for(self, remaining_m: float, curvature: float) -> float:
        """The speed command with ``remaining_m`` of path left and the path's largest
        ``curvature`` (1/m) ahead: cruise, slower on bends, and a linear ramp at the end."""
        low = min(self.min_speed_mps, self.speed_mps)
        bend = min(abs(curvature) * self.curve_radius_m, 1.0)
        speed = self.speed_mps - bend * max(self.speed_mps - self.curve_speed_mps, 0.0)
        if remaining_m >= self.slow_distance_m:
            return speed
        return min(speed, max(low, self.speed_mps * remaining_m / self.slow_distance_m))

    def time_limit_for(self, path_length_m: float) -> float:
        if self.time_limit_s is not None:
            return self.time_limit_s
        return 1.5 * path_length_m / self.speed_mps + 10.0


@dataclass(frozen=True)
class DriveResult:
    """The outcome of one drive (SI units, map frame; angles in degrees where named so).

    Attributes:
        success, reason: the verdict and why, in words ("reached the goal", "tipped over:
            pitch 52° at t=12.3 s", ...).
        final_x, final_y, final_yaw_deg: the centre's last pose.
        time_s: from the drive command until the robot stopped or the drive ended.
        distance_m: horizontal distance the centre travelled while driving.
        max_roll_deg, max_pitch_deg: largest |roll|, |pitch| while driving.
        goal_distance_m: final distance from the path's last point.
        path_length_m, progress_m: the path's length and how far along it the robot got.
        max_offset_m, mean_offset_m: distance of the centre from the path (tracking error).
        unknown_distance_m: distance driven with the centre over unknown (NaN) cells, which
            the simulation filled with their nearest known heights.
        track: (T, 8) rows of :data:`TRACK_COLUMNS` (radians) at ``record_hz``.
    """

    success: bool
    reason: str
    final_x: float
    final_y: float
    final_yaw_deg: float
    time_s: float
    distance_m: float
    max_roll_deg: float
    max_pitch_deg: float
    goal_distance_m: float
    path_length_m: float
    progress_m: float
    max_offset_m: float
    mean_offset_m: float
    unknown_distance_m: float
    track: np.ndarray = field(repr=False)

    def summary(self) -> dict:
        """The scalar fields as a JSON-ready dict."""
        out = {}
        for name in self.__dataclass_fields__:
            if name != "track":
                value = getattr(self, name)
                out[name] = value if isinstance(value, bool | str) else round(float(value), 4)
        return out


# --- reading paths ------------------------------------------------------------------------


def read_path_csv(path: str | Path) -> np.ndarray:
    """(N, 3) float64 poses (x m, y m, yaw rad) from a CSV with a header holding at least the
    columns x, y, yaw_deg (map frame, degrees counter-clockwise from +x); other columns are
    ignored.

    Raises:
        MtrmapError: a missing file, missing columns, a value that is not a finite number
            (naming its line), or fewer than two rows.
    """
    path = Path(path)
    if not path.is_file():
        raise MtrmapError(f"path file {path} does not exist; give a CSV with x, y, yaw_deg")
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        header = [h.strip() for h in reader.fieldnames or []]
        missing = [c for c in ("x", "y", "yaw_deg") if c not in header]
        if missing:
            raise MtrmapError(
                f"path file {path} lacks the column(s) {', '.join(missing)}; its header is "
                f"{','.join(header) or '(empty)'}, expected at least x,y,yaw_deg"
            )
        reader.fieldnames = header
        poses = [_pose_of(row, path, reader.line_num) for row in reader]
    if len(poses) < 2:
        raise MtrmapError(f"path file {path} has {len(poses)} pose(s); a path needs at least 2")
    out = np.array(poses, np.float64)
    out[:, 2] = np.radians(out[:, 2])
    return out


def _pose_of(row: dict, path: Path, line: int) -> tuple[float, float, float]:
    values = []
    for name in ("x", "y", "yaw_deg"):
        text = (row.get(name) or "").strip()
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not math.isfinite(value):
            raise MtrmapError(f"{path} line {line}: {name} must be a finite number, got {text!r}")
        values.append(value)
    return values[0], values[1], values[2]


# --- the path as a polyline -----------------------------------------------------------------


# --- the drive ------------------------------------------------------------------------------

# The wheel armature of a skid robot's drives (PhysicsConfig.wheel_armature_mass_ratio, which
# says why and what it costs).
SKID_DRIVE_ARMATURE = 1.0


def drive_physics(robot: RobotSpec) -> PhysicsConfig:
    """The physics a drive (``mtrmap drive``, ``navigate``, the planning benchmarks) uses when
    given none: the labelling defaults, and for a skid robot geared wheels
    (:data:`SKID_DRIVE_ARMATURE`) so that it turns as friction lets it, where its labels, driven
    straight, keep bare ones."""
    if robot.drivetrain.geared:
        return PhysicsConfig(wheel_armature_mass_ratio=SKID_DRIVE_ARMATURE)
    return PhysicsConfig()


def drive_path(
    emap: ElevationMap,
    path: np.ndarray,
    cfg: DriveConfig,
    robot: RobotSpec,
    steering: SteeringSpec,
    goal_yaw_rad: float | None = None,
    physics: PhysicsConfig | None = None,
) -> DriveResult:
    """Follow ``path`` ((N, 3) centre poses x, y, yaw; see the module docstring) on ``emap``
    in MuJoCo and judge the drive.

    Raises:
        MtrmapError: a path of the wrong shape, or a start pose off the map, too close to its
            edge, or with unknown (NaN) terrain under the robot. Everything that happens
            after the start (tipping, stalling, leaving the map) is a failed
            :class:`DriveResult`, never an exception.
    """
    path = _checked_path(path)
    robot.require_simulated()
    physics = physics or drive_physics(robot)
    parts = _parts(path, robot)
    track = PathTrack(path[:, :2], extend_m=2 * cfg.lookahead_m)
    scene = TerrainScene(_filled(emap), robot, physics, steering)
    placement = _start_placement(emap, scene, robot, path[0], cfg.drop_gap_m)
    return _Drive(emap, scene, track, cfg, goal_yaw_rad, parts).run(placement)


def _parts(path: np.ndarray, robot: RobotSpec) -> list | None:
    """The path as parts driven in turn, ("turn", yaw) and ("drive", poses), or None when it
    has no turn on the spot (one part: the whole path).

    Raises:
        MtrmapError: a turn on the spot in the path of a robot that cannot turn so.
    """
    directions = with_spot_turns(path)
    if not (directions == TURN).any():
        return None
    at = path[int(np.flatnonzero(directions == TURN)[0])]
    robot.drivetrain.refuse_turns_on_spot(f"({at[0]:.2f}, {at[1]:.2f})")
    parts = []
    for run, direction in direction_runs(directions):
        poses = path[run]
        if direction == TURN:
            parts.append(("turn", float(poses[-1, 2])))
        elif np.hypot(*np.diff(poses[:, :2], axis=0).T).sum() >= 1e-3:
            parts.append(("drive", poses))
    return parts


def _checked_path(path: np.ndarray) -> np.ndarray:
    path = np.asarray(path, np.float64)
    if path.ndim != 2 or path.shape[1] < 3 or len(path) < 2:
        raise MtrmapError(f"a path is (N >= 2, 3) poses x, y, yaw; got shape {path.shape}")
    if not np.isfinite(path[:, :3]).all():
        raise MtrmapError("a path's poses must be finite numbers")
    return path[:, :3]


def _filled(emap: ElevationMap) -> ElevationMap:
    """The map with unknown cells set to their nearest known height (for the physics only)."""
    unknown = ~emap.valid
    if not unknown.any():
        return emap
    if unknown.all():
        raise MtrmapError("the elevation map has no known heights; nothing to drive on")
    _, (rows, cols) = ndimage.distance_transform_edt(unknown, return_indices=True)
    return emap.replace(heights=emap.heights[rows, cols])


def _start_placement(emap, scene, robot, start, gap_m) -> Placement:
    """The placement whose robot centre is the path's first pose, or an error saying why not."""
    x, y, yaw = (float(v) for v in start)
    d = np.array([math.cos(yaw), math.sin(yaw)])
    # place() puts the front centre at the near end of a cell's circle; aim that at the start.
    target = np.array([x, y]) + (robot.length_m / 2 + circumcircle_radius(emap.resolution)) * d
    placement = place(emap, scene.chassis_map, robot, tuple(target), yaw, gap_m)
    where = f"the path's start ({x:.2f}, {y:.2f}) on {emap.describe()}"
    if placement.reason:
        raise MtrmapError(f"{where}: {placement.reason}")
    if footprint_has_unknown(emap, placement, robot):
        raise MtrmapError(f"{where}: unknown terrain (NaN) under the robot")
    return placement


class _Drive:
    """One drive's state: the scene, the follower, the record and the running checks."""

    def __init__(self, emap, scene, track, cfg: DriveConfig, goal_yaw_rad, parts=None):
        self.emap, self.scene, self.track, self.cfg = emap, scene, track, cfg
        self.parts, self.done_m = parts, 0.0  # done_m: arc length of the parts driven
        self.goal_yaw = goal_yaw_rad
        self.mujoco = import_mujoco()
        dt = scene.model.opt.timestep
        self.nstep = max(1, int(round(1.0 / (cfg.control_hz * dt))))
        self.dt = self.nstep * dt
        self.record_every = max(1, int(round(1.0 / (cfg.record_hz * self.dt))))
        self.limit_s = cfg.time_limit_for(track.length_m) if track is not None else math.inf
        turns = sum(kind == "turn" for kind, _ in parts or ())
        self.limit_s += turns * cfg.turn_time_s
        robot = scene.robot
        self.reach = math.hypot(robot.length_m, robot.width_m) / 2
        self.rows: list[tuple] = []
        self.t = self.distance = self.unknown = 0.0
        self.max_roll = self.max_pitch = 0.0
        self.offsets: list[float] = []
        self.progress = 0.0
        self.part_t0 = 0.0
        self.odometry = None  # the robot's pose estimate, where it has one (start_odometry)

    # -- the phases --

    def run(self, placement: Placement) -> DriveResult:
        m, d = self.scene.model, self.scene.data
        self.mujoco.mj_resetData(m, d)
        d.qpos[:7] = placement.qpos
        self.mujoco.mj_forward(m, d)
        reason = self._settle()
        if not reason:
            self.scene.steer_ref_rad = 0.0
            reason = self._follow() if self.parts is None else self._follow_parts()
        if not reason:
            reason = self._stop_and_judge()
        return self._result(reason)

    def _follow_parts(self) -> str:
        """Drive each part of the path in turn (:func:`_parts`); "" or why it failed. The
        path's length and the goal stay the whole path's; progress adds up the parts."""
        path_track = self.track
        for kind, part in self.parts:
            if kind == "turn":
                reason = self.turn_in_place(part)
            else:
                self.track = PathTrack(part[:, :2], extend_m=2 * self.cfg.lookahead_m)
                reason = self._follow()
                self.done_m += self.track.length_m
            if reason:
                break
        self.track = path_track
        return reason

    def _settle(self) -> str:
        """Hold still until at rest; "" or why the drive cannot start."""
        m, d = self.scene.model, self.scene.data
        t = 0.0
        while t < self.cfg.settle_time_s - 1e-9:
            self.scene.drive_command(0.0, 0.0, self.dt)
            self.mujoco.mj_step(m, d, nstep=self.nstep)
            t += self.dt
            if not self._physics_ok():
                return "physics diverged while settling at the start"
            if t >= 0.3 and float(np.linalg.norm(d.qvel[:3])) < 0.01:
                break
        roll, pitch, _ = self._attitude()
        worst = max(abs(roll), abs(pitch))
        if worst > math.radians(self.cfg.max_tilt_deg):
            axis = "roll" if abs(roll) >= abs(pitch) else "pitch"
            return f"tipped over while settling at the start: {axis} {math.degrees(worst):.1f}°"
        return ""

    def _follow(self) -> str:
        """Drive until arrival ("") or a failure (its reason)."""
        track = self.track
        history: deque[tuple[float, float]] = deque()
        self.part_t0 = self.t  # stalls count from the start of this part of the path
        tick = 0
        while True:
            xy, yaw = self._centre()
            s, offset = track.project(xy)
            self.progress = max(self.progress, self.done_m + s)
            self.offsets.append(abs(offset))
            if tick % self.record_every == 0:
                self._record(xy, yaw, self.done_m + s, offset)
            failure = self._failure(xy, s, history, offset)
            if failure:
                return failure
            if self._arrived(xy, s):
                return ""
            self._step(*self.command(track, xy, yaw, s, 1.0))
            tick += 1

    def command(self, track: PathTrack, xy, yaw: float, s: float, gear: float):
        """(speed m/s signed by the gear, steering rad or yaw rate rad/s): the follower's law
        (:func:`mtrmap.follower.pursuit_command`)."""
        return pursuit_command(self.cfg, self.scene.robot, track, xy, yaw, s, gear)

    def turn_in_place(self, target_yaw: float) -> str:
        """Turn a skid robot on the spot to ``target_yaw`` (rad): "" once within
        ``turn_tolerance_deg``, or why it could not."""
        cfg = self.cfg
        t_end = self.t + cfg.turn_time_s
        tick = 0
        while True:
            xy, yaw = self._centre()
            if tick % self.record_every == 0:
                self._record(xy, yaw, self.progress, 0.0)
            tick += 1
            error = wrap(target_yaw - yaw)
            if abs(error) <= math.radians(cfg.turn_tolerance_deg):
                return ""
            failure = self._hard_failure(xy)
            if failure:
                return failure
            if self.t >= t_end:
                return (
                    f"could not turn on the spot at ({xy[0]:.2f}, {xy[1]:.2f}): "
                    f"{math.degrees(abs(error)):.0f}° short after {cfg.turn_time_s:g} s"
                )
            self._step(0.0, turn_rate(cfg, error))

    def _stop_and_judge(self) -> str:
        """Brake to rest (up to 2 s), then "" for success or why the goal was missed."""
        d, cfg = self.scene.data, self.cfg
        for _ in range(int(round(2.0 / self.dt))):
            if float(np.linalg.norm(d.qvel[:3])) < 0.01:
                break
            self._step(0.0, self.scene.steer_ref_rad)
            failure = self._tilt_failure() or ("" if self._physics_ok() else "physics diverged")
            if failure:
                return failure
        xy, yaw = self._centre()
        # after parts, the whole path's projection never moved: search all of it
        window = 1.5 if self.parts is None else self.track.length_m + 1.0
        s, offset = self.track.project(xy, window, bounded=False)
        self._record(xy, yaw, s, offset)
        miss = float(np.hypot(*(xy - self.track.end)))
        if miss > cfg.goal_tolerance_m:
            return f"stopped {miss:.2f} m from the goal (tolerance {cfg.goal_tolerance_m:g} m)"
        if self.goal_yaw is not None:
            error = abs(math.degrees(wrap(yaw - self.goal_yaw)))
            if error > cfg.goal_yaw_tolerance_deg:
                return (
                    f"reached the goal position, but heading {error:.0f}° off the goal's "
                    f"(tolerance {cfg.goal_yaw_tolerance_deg:g}°)"
                )
        return ""

    # -- the checks --

    def _hard_failure(self, xy) -> str:
        """Why the robot cannot go on, whatever it is doing (physics, tilt, off the map), or ""."""
        if not self._physics_ok():
            return f"physics diverged at t={self.t:.1f} s"
        tilt = self._tilt_failure()
        if tilt:
            return tilt
        x0, x1, y0, y1 = self.emap.extent
        r = self.reach
        if not (x0 + r <= xy[0] <= x1 - r and y0 + r <= xy[1] <= y1 - r):
            return f"left the map at ({xy[0]:.2f}, {xy[1]:.2f})"
        return ""

    def _failure(self, xy, s, history, offset: float = 0.0) -> str:
        """Why the drive must end now, or ""."""
        hard = self._hard_failure(xy) or left_path(self.cfg, xy, offset)
        if hard:
            return hard
        history.append((self.t, s))
        while history and history[0][0] < self.t - self.cfg.stall_time_s - 1e-9:
            history.popleft()
        stalled = s - history[0][1] < self.cfg.stall_distance_m
        if self.t - self.part_t0 >= self.cfg.stall_time_s and stalled:
            return (
                f"stalled at ({xy[0]:.2f}, {xy[1]:.2f}): {100 * (s - history[0][1]):.0f} cm of "
                f"progress in the last {self.cfg.stall_time_s:g} s"
            )
        if self.t >= self.limit_s:
            miss = float(np.hypot(*(xy - self.track.end)))
            return f"time limit: {self.limit_s:.0f} s passed {miss:.2f} m from the goal"
        return ""

    def _tilt_failure(self) -> str:
        roll, pitch, _ = self._attitude()
        self.max_roll = max(self.max_roll, abs(roll))
        self.max_pitch = max(self.max_pitch, abs(pitch))
        limit = math.radians(self.cfg.max_tilt_deg)
        for axis, angle in (("pitch", pitch), ("roll", roll)):
            if abs(angle) > limit:
                return f"tipped over: {axis} {math.degrees(abs(angle)):.1f}° at t={self.t:.1f} s"
        return ""

    def _arrived(self, xy, s) -> bool:
        """Abreast of or past the last pose, or close to it near the path's end (a path that
        ends where it starts is not over at its start)."""
        remaining = self.track.length_m - s
        close = float(np.hypot(*(xy - self.track.end))) < self.cfg.arrive_distance_m
        return remaining <= 1e-6 or (close and remaining < self.cfg.lookahead_m)

    def _physics_ok(self) -> bool:
        d = self.scene.data
        bad = int(self.mujoco.mjtWarning.mjWARN_BADQACC)
        return bool(np.isfinite(d.qpos).all()) and d.warning[bad].number == 0

    # -- state and stepping --

    def _step(self, speed: float, steer: float) -> None:
        before, _ = self._centre()
        self.scene.drive_command(speed, steer, self.dt)
        self.mujoco.mj_step(self.scene.model, self.scene.data, nstep=self.nstep)
        self.t += self.dt
        if self.odometry is not None:
            self._sense_odometry()
        after, _ = self._centre()
        step = float(np.hypot(*(after - before)))
        self.distance += step
        if np.isnan(self.emap.sample_bilinear(after[0], after[1])):
            self.unknown += step

    def _sense_odometry(self) -> None:
        """One control step of the robot's odometry: its driven wheels, its gyro, its IMU."""
        data, body = self.scene.data, self.scene.base_body
        rotation = data.xmat[body].reshape(3, 3)
        wheels = data.qvel[self._wheel_dofs]
        self.odometry.step(self.dt, wheels, rotation, data.qvel[3:6], self._truth)

    def _truth(self) -> tuple[np.ndarray, float]:
        """(3,) position and yaw of the base: what a localisation fix reads."""
        xy, yaw = self._centre()
        return np.array([*xy, self.scene.data.xpos[self.scene.base_body][2]]), yaw

    def start_odometry(self, odometry) -> None:
        """Let ``odometry`` (:class:`~mtrmap.sim.odometry.Odometry`) estimate the pose from
        here, starting at the true one."""
        m, data, body = self.scene.model, self.scene.data, self.scene.base_body
        joints = [m.joint(name).id for name in self.scene.robot.driven_wheels]
        self._wheel_dofs = np.array([m.jnt_dofadr[j] for j in joints])
        # the centre's lever ahead of the driven wheels (an Ackermann robot's rear axle)
        rotation = data.xmat[body].reshape(3, 3)
        wheels = data.xpos[[m.jnt_bodyid[j] for j in joints]] - data.xpos[body]
        odometry.lever = -float((wheels @ rotation)[:, 0].mean())
        _, yaw = self._centre()
        odometry.reset(data.xpos[body].copy(), yaw)
        self.odometry = odometry

    def _centre(self) -> tuple[np.ndarray, float]:
        d, body = self.scene.data, self.scene.base_body
        xmat = d.xmat[body]
        return d.xpos[body][:2].copy(), math.atan2(xmat[3], xmat[0])

    def _attitude(self) -> tuple[float, float, float]:
        """(roll left-side-up, pitch nose-up, yaw) of the base, radians."""
        xmat = self.scene.data.xmat[self.scene.base_body]
        pitch = math.asin(max(-1.0, min(1.0, xmat[6])))
        return math.atan2(xmat[7], xmat[8]), pitch, math.atan2(xmat[3], xmat[0])

    def _record(self, xy, yaw, s, offset) -> None:
        roll, pitch, _ = self._attitude()
        self.rows.append((self.t, xy[0], xy[1], yaw, roll, pitch, s, offset))

    def _result(self, reason: str) -> DriveResult:
        xy, yaw = self._centre()
        offsets = np.asarray(self.offsets or [0.0])
        return DriveResult(
            success=not reason,
            reason=reason or "reached the goal",
            final_x=float(xy[0]),
            final_y=float(xy[1]),
            final_yaw_deg=math.degrees(yaw),
            time_s=self.t,
            distance_m=self.distance,
            max_roll_deg=math.degrees(self.max_roll),
            max_pitch_deg=math.degrees(self.max_pitch),
            goal_distance_m=float(np.hypot(*(xy - self.track.end))),
            path_length_m=self.track.length_m,
            progress_m=self.progress,
            max_offset_m=float(offsets.max()),
            mean_offset_m=float(offsets.mean()),
            unknown_distance_m=self.unknown,
            track=np.asarray(self.rows, np.float64).reshape(-1, len(TRACK_COLUMNS)),
        )


# --- the closed loop's plant ----------------------------------------------------------------


class Vehicle:
    """The simulated robot of a closed loop, stepped one control cycle at a time.

    :func:`drive_path` follows one path to its end; a navigating robot gets a new path every
    cycle, so a vehicle keeps its MuJoCo state between calls: :meth:`start` places and settles
    it, :meth:`follow` drives a path with pure pursuit for a given time, :meth:`hold` brakes.
    Each returns "" or why the robot cannot go on (tipped over, physics diverged, left the
    map), in the words of :class:`DriveResult`. The vehicle does not judge goals or stalls:
    the loop that drives it does.
    """

    def __init__(
        self,
        emap: ElevationMap,
        cfg: DriveConfig,
        robot: RobotSpec,
        steering: SteeringSpec,
        physics: PhysicsConfig | None = None,
        odometry: OdometryConfig | None = None,
    ):
        robot.require_simulated()
        scene = TerrainScene(_filled(emap), robot, physics or drive_physics(robot), steering)
        self._drive = _Drive(emap, scene, None, cfg, None)
        self.follower = Follower(cfg, robot)
        self.emap, self.robot = emap, robot
        self.odometry_cfg = odometry
        self._ticks = 0

    def start(self, pose: tuple[float, float, float]) -> str:
        """Place the robot's centre at ``pose`` (x, y, yaw) and hold it until at rest.

        Raises:
            MtrmapError: a start off the map, too close to its edge, or on unknown terrain.
        """
        d = self._drive
        placement = _start_placement(self.emap, d.scene, self.robot, pose, d.cfg.drop_gap_m)
        m, data = d.scene.model, d.scene.data
        d.mujoco.mj_resetData(m, data)
        data.qpos[:7] = placement.qpos
        d.mujoco.mj_forward(m, data)
        reason = d._settle()
        d.scene.steer_ref_rad = 0.0
        d.t = 0.0
        if self.odometry_cfg is not None:  # the robot's estimate starts where it stands
            d.start_odometry(Odometry(self.odometry_cfg, self.robot.wheel_radius_m))
        return reason

    def follow(
        self, path: np.ndarray, duration_s: float, directions: np.ndarray | None = None
    ) -> str:
        """Drive ``path`` ((N, 3) centre poses) for ``duration_s`` of simulated time, or
        until abreast of its end; "" or why the robot cannot go on. ``directions`` (N,): +1
        forward, -1 backward, 0 a turn on the spot into each pose (default: all forward); the
        commands are the :class:`~mtrmap.follower.Follower`'s, as a robot's
        follower node would send them."""
        d = self._drive
        self.follower.follow(_checked_path(path), directions)
        t_end = d.t + duration_s - 1e-9
        t_turn = d.t + d.cfg.turn_time_s
        steered = self.robot.drivetrain.steered
        while d.t < t_end:
            xy, yaw = d._centre()
            x, y, believed_yaw = self.estimated_pose()  # the robot follows what it believes
            cmd = self.follower.command(np.array([x, y]), believed_yaw)
            if cmd is None:
                break
            if not cmd.turning:
                d.offsets.append(abs(cmd.offset_m))
            if self._ticks % d.record_every == 0:
                d._record(xy, yaw, cmd.progress_m, cmd.offset_m)
            self._ticks += 1
            failure = d._hard_failure(xy) or left_path(d.cfg, xy, cmd.offset_m)
            if failure:
                return failure
            if cmd.turning and d.t >= t_turn:
                return (
                    f"could not turn on the spot at ({xy[0]:.2f}, {xy[1]:.2f}) in "
                    f"{d.cfg.turn_time_s:g} s"
                )
            d._step(cmd.speed_mps, cmd.steer_rad if steered else cmd.yaw_rate_rad_s)
        return ""

    def hold(self, duration_s: float) -> str:
        """Brake with the wheels straight for ``duration_s``; "" or why it failed."""
        return self.apply(0.0, 0.0, duration_s)

    def apply(self, speed_mps: float, second: float, duration_s: float) -> str:
        """Hold one command for ``duration_s``: ``speed_mps`` and the steering (rad, Ackermann)
        or yaw rate (rad/s, skid) ``second``, as a robot's driver applies ``/cmd_vel``; "" or
        why the robot cannot go on."""
        d = self._drive
        t_end = d.t + duration_s - 1e-9
        while d.t < t_end:
            d._step(speed_mps, second)
            failure = d._hard_failure(d._centre()[0])
            if failure:
                return failure
        return ""

    # -- what the robot's own sensors would tell it --

    @property
    def time_s(self) -> float:
        """Simulated time since the end of the settle (s)."""
        return self._drive.t

    def pose(self) -> tuple[float, float, float]:
        """(x m, y m, yaw rad) of the robot's centre (the base body) in the map frame."""
        xy, yaw = self._drive._centre()
        return float(xy[0]), float(xy[1]), yaw

    def estimated_pose(self) -> tuple[float, float, float]:
        """(x m, y m, yaw rad) the robot believes it has (its odometry's; the true pose
        without one)."""
        odometry = self._drive.odometry
        return self.pose() if odometry is None else odometry.pose()

    def estimated_height(self) -> float:
        """The base's height the robot believes it has (m, map frame)."""
        odometry = self._drive.odometry
        if odometry is None:
            return float(self._drive.scene.data.xpos[self._drive.scene.base_body][2])
        return float(odometry.position[2])

    def attitude(self) -> tuple[float, float]:
        """(roll left-side-up, pitch nose-up) of the base now, radians."""
        roll, pitch, _ = self._drive._attitude()
        return roll, pitch

    def body_frame(self) -> tuple[np.ndarray, np.ndarray]:
        """(3,) position and (3, 3) body-to-map rotation of the base: it rolls and pitches
        with the ground, and a sensor mounted on it with it."""
        data, body = self._drive.scene.data, self._drive.scene.base_body
        return data.xpos[body].copy(), data.xmat[body].reshape(3, 3).copy()

    def stats(self) -> dict:
        """Distance driven (m), the largest |roll|, |pitch| (deg) so far, and the centre's
        largest and 95th-percentile distance from the path it was following (m)."""
        d = self._drive
        offsets = np.asarray(d.offsets or [0.0])
        return {
            "distance_m": d.distance,
            "max_roll_deg": math.degrees(d.max_roll),
            "max_pitch_deg": math.degrees(d.max_pitch),
            "max_offset_m": float(offsets.max()),
            "p95_offset_m": float(np.percentile(offsets, 95)),
        }

    def track(self) -> np.ndarray:
        """(T, 8) rows of :data:`TRACK_COLUMNS` recorded so far (at ``record_hz``; s and
        offset are along the path being followed then)."""
        return np.asarray(self._drive.rows, np.float64).reshape(-1, len(TRACK_COLUMNS))
