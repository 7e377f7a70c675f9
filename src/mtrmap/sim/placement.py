"""Where the robot starts: front-end centre at the near end of the target cell's circumcircle,
oriented to follow the terrain, just above the ground (docs/design.md §5, step 1).

A robot dropped level onto a side slope tips over, so roll and pitch come from the terrain
under the four wheels, and the height is the lowest at which no wheel and no part of the
chassis floor is below the ground.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from mtrmap.grid import ElevationMap
from mtrmap.robot import RobotSpec

# Sample points across a tyre's footprint: along the tyre (fraction of radius) and across it.
_ALONG = np.linspace(-0.8, 0.8, 5)
_ACROSS = np.array([-0.5, 0.0, 0.5])


@dataclass(frozen=True)
class Placement:
    """Start state. ``qpos`` is the free joint's (x, y, z, qw, qx, qy, qz); ``near_end`` and
    ``far_end`` are the circle's ends (map frame, m); ``direction`` the unit heading (x, y)."""

    qpos: np.ndarray
    near_end: np.ndarray
    far_end: np.ndarray
    centre: np.ndarray
    direction: np.ndarray
    reason: str = ""  # why the pose cannot be simulated ("" if it can)


def rotation(yaw: float, pitch_up: float, roll: float) -> np.ndarray:
    """Body-to-world rotation for a heading, a nose-up pitch and a left-up roll (radians)."""
    cy, sy = math.cos(yaw), math.sin(yaw)
    # A nose-up pitch is a negative rotation about the body y (left) axis.
    cp, sp = math.cos(-pitch_up), math.sin(-pitch_up)
    cr, sr = math.cos(roll), math.sin(roll)
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


def wheel_positions(robot: RobotSpec) -> np.ndarray:
    """(n, 3) wheel centres in the body frame, in the order of :attr:`RobotSpec.wheels`
    (FL, FR, RL, RR for four wheels)."""
    b = robot.track_m / 2
    return np.array(
        [[robot.axle_x_m(n), b if n.endswith("left") else -b, 0] for n in robot.wheels],
        dtype=np.float64,
    )


def chassis_floor_points(robot: RobotSpec, n_x: int = 7, n_y: int = 5) -> np.ndarray:
    """(n, 3) points on the chassis floor in the body frame."""
    x = np.linspace(-robot.length_m / 2, robot.length_m / 2, n_x)
    y = np.linspace(-robot.chassis_width_m / 2, robot.chassis_width_m / 2, n_y)
    xx, yy = np.meshgrid(x, y)
    z = np.full(xx.size, robot.ground_clearance_m - robot.wheel_radius_m)
    return np.stack([xx.ravel(), yy.ravel(), z], axis=1)


def place(
    fine: ElevationMap,
    coarse: ElevationMap,
    robot: RobotSpec,
    target_xy: tuple[float, float],
    heading_rad: float,
    gap_m: float,
) -> Placement:
    """The start state for target cell centre ``target_xy`` and heading ``heading_rad``.

    ``fine`` is the terrain the wheels touch (NaN = unknown), ``coarse`` the pooled copy the
    chassis touches.
    """
    r = fine.resolution * math.sqrt(2) / 2
    d = np.array([math.cos(heading_rad), math.sin(heading_rad)])
    centre = np.asarray(target_xy, np.float64)
    near, far = centre - r * d, centre + r * d
    base_xy = near - robot.length_m / 2 * d
    wheels = wheel_positions(robot)
    level = rotation(heading_rad, 0.0, 0.0)
    ground = _wheel_ground(fine, robot, base_xy, level, wheels)
    if not np.isfinite(ground).all():
        return Placement(np.zeros(7), near, far, centre, d, _why_not(fine, base_xy, robot))
    front, rear = ground[:2].mean(), ground[-2:].mean()
    left, right = ground[0::2].mean(), ground[1::2].mean()
    pitch = math.atan2(front - rear, robot.wheelbase_m)
    roll = math.atan2(left - right, robot.track_m)
    rot = rotation(heading_rad, pitch, roll)
    z = _lowest_base_height(fine, coarse, robot, base_xy, rot, wheels) + gap_m
    quat = np.empty(4)  # (w, x, y, z), MuJoCo's free-joint order
    mujoco.mju_mat2Quat(quat, rot.ravel())
    qpos = np.concatenate([[base_xy[0], base_xy[1], z], quat])
    return Placement(qpos, near, far, centre, d)


def _wheel_ground(fine, robot, base_xy, rot, wheels) -> np.ndarray:
    """(n,) ground height under each wheel centre (m), NaN off the map or over unknown cells."""
    pts = base_xy + (wheels @ rot.T)[:, :2]
    return fine.sample_bilinear(pts[:, 0], pts[:, 1]).astype(np.float64)


def _lowest_base_height(fine, coarse, robot, base_xy, rot, wheels) -> float:
    """Lowest base z at which no tyre and no chassis-floor point is below the ground."""
    rad, width = robot.wheel_radius_m, robot.wheel_width_m
    fwd, left = rot[:2, 0], rot[:2, 1]
    along = _ALONG * rad
    lift = np.sqrt(rad**2 - along**2)  # tyre bottom rises away from the contact point
    need = []
    for w in wheels @ rot.T:
        pts = base_xy + w[:2] + along[:, None, None] * fwd + (_ACROSS * width)[None, :, None] * left
        ground = fine.sample_bilinear(pts[..., 0], pts[..., 1])
        need.append(np.nanmax(ground + lift[:, None]) - w[2])
    floor = chassis_floor_points(robot) @ rot.T
    under = coarse.sample_bilinear(base_xy[0] + floor[:, 0], base_xy[1] + floor[:, 1])
    if np.isfinite(under).any():
        need.append(np.nanmax(under - floor[:, 2]))
    return float(max(need))


def _why_not(fine: ElevationMap, base_xy, robot: RobotSpec) -> str:
    """Explain why a pose has no ground under a wheel."""
    reach = np.hypot(robot.length_m, robot.width_m) / 2
    x0, x1, y0, y1 = fine.extent
    if not (x0 + reach <= base_xy[0] <= x1 - reach and y0 + reach <= base_xy[1] <= y1 - reach):
        return "pose off the map or too close to its edge for the robot's footprint"
    return "unknown terrain (NaN) under the robot"


def footprint_has_unknown(fine: ElevationMap, placement: Placement, robot: RobotSpec) -> bool:
    """Whether any cell the robot sweeps while crossing the circle is unknown (NaN)."""
    d = placement.direction
    left = np.array([-d[1], d[0]])
    u = np.linspace(-robot.length_m - 2 * fine.resolution, 2 * fine.resolution, 25)
    v = np.linspace(-robot.width_m / 2, robot.width_m / 2, 9)
    pts = placement.centre + u[:, None, None] * d + v[None, :, None] * left
    values = fine.sample_bilinear(pts[..., 0], pts[..., 1])
    return bool(np.isnan(values).any())
