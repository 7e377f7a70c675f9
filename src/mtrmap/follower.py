"""The path follower: pure pursuit along a plan, from poses alone (docs/design.md §11).

It knows no simulator. :class:`Follower` takes a plan ((N, 3) centre poses and their
directions, :mod:`mtrmap.paths`) and, for each pose of the robot it is told, the command that
follows it: (speed, steering) for an Ackermann robot, (speed, yaw rate) for a skid robot, which
also turns on the spot where the plan does. The MuJoCo plant (:class:`mtrmap.sim.drive.Vehicle`)
steps the simulation with these commands; the ROS 2 follower (``mtrmap ros2 follower``) sends
them as ``geometry_msgs/Twist``. The geometry of pure pursuit is in :mod:`mtrmap.sim.drive`'s
docstring.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from mtrmap.errors import MtrmapError
from mtrmap.paths import TURN, direction_runs


class PathTrack:
    """A path's (x, y) polyline with arc length, for projection and look-ahead.

    The polyline is extended straight beyond its last point (along the last segment) so that
    a look-ahead near the end still points somewhere sensible.
    """

    def __init__(self, xy: np.ndarray, extend_m: float):
        xy = np.asarray(xy, np.float64)
        keep = np.r_[True, np.linalg.norm(np.diff(xy, axis=0), axis=1) > 1e-9]
        xy = xy[keep]
        if len(xy) < 2:
            raise MtrmapError("the path's points all coincide; a path must go somewhere")
        seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
        self.length_m = float(seg.sum())
        tail = (xy[-1] - xy[-2]) / seg[-1]
        self.xy = np.vstack([xy, xy[-1] + tail * max(extend_m, 1e-3)])
        self.s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(self.xy, axis=0), axis=1))]
        self._segment = 0
        self._last: tuple[np.ndarray, float] | None = None  # the last point projected, its s

    @functools.cached_property
    def curvature(self) -> np.ndarray:
        """(N,) |curvature| (1/m) at each vertex (computed when first asked for)."""
        return _vertex_curvature(self.xy, self.s)

    @property
    def end(self) -> np.ndarray:
        return self.xy[-2]

    def project(
        self, p: np.ndarray, window_m: float = 1.5, bounded: bool = True
    ) -> tuple[float, float]:
        """(arc length, signed offset to the left) of the point on the path nearest ``p``,
        searched from the last projection on, ``window_m`` ahead (so a path that crosses
        itself is followed in order); arc length is capped at the path's length.

        ``bounded``: the arc length advances by at most twice the distance ``p`` moved since
        the last projection. The foot of the perpendicular runs faster than the
        robot only inside a bend, by R / (R - offset): twice at half the radius. Unbounded, a
        robot far from its path had its progress run along the path (the window's far end
        was nearest, and the next window began there) to the end, never having driven it."""
        p = np.asarray(p, np.float64)
        lo = max(self._segment - 2, 0)
        hi = int(np.searchsorted(self.s, self.s[self._segment] + window_m)) + 1
        hi = min(max(hi, lo + 2), len(self.xy) - 1)
        a, b = self.xy[lo:hi], self.xy[lo + 1 : hi + 1]
        d = b - a
        length = np.sqrt(np.maximum((d**2).sum(axis=1), 1e-12))
        u = np.clip(((p - a) * d).sum(axis=1) / length**2, 0.0, 1.0)
        start = self.s[lo:hi]
        reachable = np.ones(len(a), bool)
        if bounded and self._last is not None:
            most = self._last[1] + 2 * float(np.hypot(*(p - self._last[0])))
            reachable = start <= most
            u = np.minimum(u, np.maximum(most - start, 0.0) / length)
        foot = a + u[:, None] * d
        dist = np.where(reachable, np.linalg.norm(p - foot, axis=1), np.inf)
        k = int(np.argmin(dist))
        self._segment = lo + k
        s = float(start[k] + u[k] * length[k])
        self._last = (p.copy(), s)
        cross = d[k, 0] * (p[1] - a[k, 1]) - d[k, 1] * (p[0] - a[k, 0])
        return min(s, self.length_m), float(math.copysign(dist[k], cross))

    def max_curvature(self, s0: float, s1: float) -> float:
        """The largest |curvature| (1/m) of the path between arc lengths s0 and s1."""
        lo = max(int(np.searchsorted(self.s, s0)) - 1, 0)
        hi = int(np.searchsorted(self.s, s1)) + 1
        return float(self.curvature[lo:hi].max()) if hi > lo else 0.0

    def point_at(self, s: float) -> np.ndarray:
        """The (x, y) at arc length ``s`` (clipped to the extended polyline)."""
        s = min(max(s, 0.0), self.s[-1])
        return np.array([np.interp(s, self.s, self.xy[:, 0]), np.interp(s, self.s, self.xy[:, 1])])


def _vertex_curvature(xy: np.ndarray, s: np.ndarray, span_m: float = 0.15) -> np.ndarray:
    """(N,) |curvature| (1/m) at each vertex of a polyline: the turn of its heading over the
    ``span_m`` around it (plans are sampled every few cm, where one segment's turn is noise)."""
    heading = np.unwrap(np.arctan2(*np.diff(xy, axis=0).T[::-1]))
    mid = (s[:-1] + s[1:]) / 2  # a segment's heading belongs to its middle
    lo = np.interp(s - span_m / 2, mid, heading)
    hi = np.interp(s + span_m / 2, mid, heading)
    length = np.minimum(s + span_m / 2, mid[-1]) - np.maximum(s - span_m / 2, mid[0])
    return np.abs(hi - lo) / np.maximum(length, 1e-3)


def pure_pursuit_steer(
    centre_xy: np.ndarray, yaw: float, target_xy: np.ndarray, wheelbase_m: float
) -> float:
    """Centre steering angle (rad, + = left) that puts the robot's centre, L/2 ahead of the
    rear axle, on a circle through ``target_xy`` (module docstring)."""
    rel = target_xy - centre_xy
    ld = float(np.hypot(*rel))
    if ld < 1e-6:
        return 0.0
    bearing = math.atan2(rel[1], rel[0]) - yaw
    return math.atan2(2 * wheelbase_m * math.sin(bearing), ld + wheelbase_m * math.cos(bearing))


def pure_pursuit_curvature(centre_xy: np.ndarray, yaw: float, target_xy: np.ndarray) -> float:
    """Curvature (1/m, + = left) of the circle through the centre, tangent to its heading, and
    ``target_xy``: 2 sin(a) / ld (a skid robot turns about its centre)."""
    rel = target_xy - centre_xy
    ld = float(np.hypot(*rel))
    if ld < 1e-6:
        return 0.0
    return 2 * math.sin(math.atan2(rel[1], rel[0]) - yaw) / ld


def pursuit_command(cfg, robot, track: PathTrack, xy, yaw: float, s: float, gear: float):
    """(speed m/s signed by the gear, steering rad) to follow ``track`` from arc length ``s``
    (a skid robot: yaw rate rad/s in place of the steering): the speed of
    :meth:`~mtrmap.sim.drive.DriveConfig.speed_for`, pure pursuit at the look-ahead of that
    speed. Backward, the robot pursues with its heading turned round and steers the other way,
    at no more than ``reverse_speed_mps`` and the shortest look-ahead. ``cfg`` is a
    :class:`~mtrmap.sim.drive.DriveConfig`, ``robot`` a :class:`~mtrmap.robot.RobotSpec`."""
    remaining = track.length_m - s
    bend = 0.0  # read only when bends slow the robot (off by default: the cruise speed)
    if cfg.curve_speed_mps < cfg.speed_mps:
        bend = track.max_curvature(s, s + cfg.lookahead_m + cfg.curve_preview_m)
    speed = cfg.speed_for(remaining, bend)
    steered = robot.drivetrain.steered  # else the second command is a yaw rate
    if gear > 0:
        target = track.point_at(s + cfg.lookahead_at(speed))
        if steered:
            return speed, pure_pursuit_steer(xy, yaw, target, robot.wheelbase_m)
        return speed, yaw_rate_limited(cfg, speed * pure_pursuit_curvature(xy, yaw, target))
    target = track.point_at(s + cfg.lookahead_min_m)
    speed = min(cfg.reverse_speed_mps, speed)
    # backing, the robot steers (or turns) as it would driving forward with its heading reversed
    if steered:
        return -speed, -pure_pursuit_steer(xy, yaw + math.pi, target, robot.wheelbase_m)
    rate = speed * pure_pursuit_curvature(xy, yaw + math.pi, target)
    return -speed, yaw_rate_limited(cfg, rate)


def yaw_rate_limited(cfg, rate: float) -> float:
    limit = math.radians(cfg.max_yaw_rate_deg_s)
    return min(max(rate, -limit), limit)


def turn_rate(cfg, error: float) -> float:
    """The yaw rate (rad/s) that turns a skid robot on the spot through ``error`` (rad): it
    slows down over the last 20 degrees so that it does not overshoot, but not below the
    floor, since a skid robot's slip makes small asked rates crawl."""
    floor = math.radians(cfg.turn_min_yaw_rate_deg_s)
    return yaw_rate_limited(cfg, math.copysign(max(3.0 * abs(error), floor), error))


def segments(path: np.ndarray, gears: np.ndarray):
    """(poses, gear) of each run of one direction along ``path``
    (:func:`mtrmap.paths.direction_runs`); runs under 5 cm are skipped, turns on the spot
    (gear 0) never."""
    for run, gear in direction_runs(gears):
        poses = path[run]
        if gear == TURN or (
            len(poses) >= 2 and np.hypot(*np.diff(poses[:, :2], axis=0).T).sum() >= 0.05
        ):
            yield poses, float(gear)


def left_path(cfg, xy, offset_m: float) -> str:
    """Why a robot at ``xy`` (2,), ``offset_m`` from the path it follows, has left it (farther
    than ``cfg.max_cross_track_m``, a :class:`~mtrmap.sim.drive.DriveConfig`), or ""."""
    if abs(offset_m) <= cfg.max_cross_track_m:
        return ""
    return (
        f"left the path at ({xy[0]:.2f}, {xy[1]:.2f}): {abs(offset_m):.2f} m from it "
        f"(limit {cfg.max_cross_track_m:g} m)"
    )


def wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


@dataclass(frozen=True)
class Command:
    """One control tick's command.

    Attributes:
        speed_mps: signed speed of the centre (m/s; < 0 backing).
        steer_rad: Ackermann robots: centre steering angle (rad, + left); skid robots: 0.
        yaw_rate_rad_s: skid robots: the yaw rate asked (rad/s, + counter-clockwise);
            Ackermann robots: the yaw rate the steering gives at ``speed_mps``.
        progress_m: arc length along the part being followed (m).
        offset_m: the centre's signed offset to the left of it (m).
        turning: a turn on the spot.
    """

    speed_mps: float
    steer_rad: float
    yaw_rate_rad_s: float
    progress_m: float
    offset_m: float
    turning: bool = False


class Follower:
    """Follows one plan, part by part, from the poses it is given.

    ``follow(path, directions)`` sets the plan; ``command(xy, yaw)`` is the command at the
    robot's centre ``xy`` (2,) and heading ``yaw`` (rad), or None once the plan's last part is
    done (abreast of its end). ``cfg`` is a :class:`~mtrmap.sim.drive.DriveConfig`, ``robot`` a
    :class:`~mtrmap.robot.RobotSpec`.
    """

    def __init__(self, cfg, robot):
        self.cfg, self.robot = cfg, robot
        self.parts: list[tuple[np.ndarray, float]] = []
        self.part = 0
        self.track: PathTrack | None = None

    def follow(self, path: np.ndarray, directions: np.ndarray | None = None) -> None:
        """Follow ``path`` ((N, 3) poses) from its start; ``directions`` (N,) +1 forward, -1
        backward, 0 a turn on the spot into each pose (default all forward)."""
        path = np.asarray(path, np.float64).reshape(-1, 3)
        gears = np.ones(len(path)) if directions is None else np.asarray(directions, float)
        if (gears == TURN).any():
            at = path[int(np.flatnonzero(gears == TURN)[0])]
            self.robot.drivetrain.refuse_turns_on_spot(f"({at[0]:.2f}, {at[1]:.2f})")
        self.parts, self.part, self.track = list(segments(path, gears)), 0, None

    @property
    def done(self) -> bool:
        return self.part >= len(self.parts)

    def command(self, xy: np.ndarray, yaw: float) -> Command | None:
        xy = np.asarray(xy, np.float64)
        while self.part < len(self.parts):
            poses, gear = self.parts[self.part]
            if gear == TURN:
                error = wrap(float(poses[-1, 2]) - yaw)
                if abs(error) > math.radians(self.cfg.turn_tolerance_deg):
                    rate = turn_rate(self.cfg, error)
                    return Command(0.0, 0.0, rate, 0.0, 0.0, turning=True)
            else:
                if self.track is None:
                    lookahead = self.cfg.lookahead_m if gear > 0 else self.cfg.lookahead_min_m
                    self.track = PathTrack(poses[:, :2], extend_m=2 * lookahead)
                s, offset = self.track.project(xy)
                if self.track.length_m - s > 1e-6:
                    speed, second = pursuit_command(
                        self.cfg, self.robot, self.track, xy, yaw, s, gear
                    )
                    drive = self.robot.drivetrain
                    rate = drive.yaw_rate(speed, second, self.robot.wheelbase_m)
                    return Command(speed, second if drive.steered else 0.0, rate, s, offset)
            self.part, self.track = self.part + 1, None
        return None
