"""Lidar scans from poses along a trajectory, fused into the robot's elevation map.

Each pose (x, y, yaw) puts the robot on the terrain: the sensor origin follows the ground
under the robot plus the mount, tilted with the plane fitted under the robot's footprint.
Rays are cast from the *true* pose; the returns are registered into the map with the
robot's *estimated* pose, which drifts from the true one by a random walk (odometry drift).
Returns carry range noise, dropouts and mixed pixels at depth edges. Cells with no return
stay NaN: nothing here fills holes (that is :mod:`mtrmap.sensing.inpaint`, called
explicitly).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mtrmap.config import require
from mtrmap.errors import MtrmapError
from mtrmap.grid import ElevationMap
from mtrmap.robot import RobotSpec
from mtrmap.sensing.lidar import SpinningLidar, rotation_rpy
from mtrmap.sensing.raycast import TerrainRaycaster
from mtrmap.sensing.trajectory import check_on_terrain

FUSIONS = ("mean", "max")


@dataclass(frozen=True)
class ScanConfig:
    """How scans become a map.

    Attributes:
        fusion: per-cell height from its returns: ``mean`` (the estimate an elevation
            mapper's per-cell Kalman update converges to with equal point variances) or
            ``max`` (the highest return: conservative for obstacles).
        drift_xy_std_m: std of the pose-estimate random walk per pose step, x and y (m).
        drift_yaw_std_deg: the same for yaw (deg).
        tilt_with_terrain: tilt the sensor with the plane fitted under the robot (else level).
    """

    fusion: str = "mean"
    drift_xy_std_m: float = 0.005
    drift_yaw_std_deg: float = 0.05
    tilt_with_terrain: bool = True

    def __post_init__(self) -> None:
        require(self, drift_xy_std_m="[0, inf)", drift_yaw_std_deg="[0, inf)")
        if self.fusion not in FUSIONS:
            raise MtrmapError(f"ScanConfig.fusion must be one of {FUSIONS}, got {self.fusion!r}")


@dataclass(frozen=True, eq=False)
class SensorMap:
    """The robot's elevation map of a terrain, on the terrain's grid.

    Attributes:
        elevation: heights (H, W) m, NaN where no return landed.
        variance: (H, W) m^2, the spread of the returns plus the range noise of their mean
            (NaN where no return).
        hits: (H, W) int32, returns per cell.
        poses: (N, 3) the true poses (x m, y m, yaw rad); estimated: the drifted estimates.
    """

    elevation: ElevationMap
    variance: np.ndarray
    hits: np.ndarray
    poses: np.ndarray
    estimated: np.ndarray

    def arrays(self) -> dict[str, np.ndarray]:
        """The npz layers: heights (NaN = unknown), variance, hits, resolution, origin,
        frame_id, poses and estimated_poses (x m, y m, yaw rad)."""
        emap = self.elevation
        return {
            "heights": emap.heights,
            "variance": self.variance,
            "hits": self.hits,
            "resolution": np.float64(emap.resolution),
            "origin": np.asarray(emap.origin, np.float64),
            "frame_id": np.array(emap.frame_id),
            "poses": self.poses,
            "estimated_poses": self.estimated,
        }

    @property
    def known_fraction(self) -> float:
        """Share of the map's cells that got at least one return."""
        return float((self.hits > 0).mean())


def sensor_frame(
    terrain: ElevationMap, pose: np.ndarray, lidar: SpinningLidar, robot: RobotSpec, tilt: bool
) -> tuple[np.ndarray, np.ndarray]:
    """(3,) origin and (3, 3) sensor-to-map rotation of the lidar on the robot at ``pose``.

    Raises:
        MtrmapError: the robot's centre is off the terrain or on an unknown cell.
    """
    x, y, yaw = (float(v) for v in pose)
    ground = float(terrain.sample_bilinear(np.array([x]), np.array([y]))[0])
    if not math.isfinite(ground):
        raise MtrmapError(
            f"pose ({x:.2f}, {y:.2f}) is off the terrain or on an unknown cell; the terrain "
            f"spans x {terrain.extent[0]:.2f}..{terrain.extent[1]:.2f}, y "
            f"{terrain.extent[2]:.2f}..{terrain.extent[3]:.2f} m"
        )
    roll, pitch = _footprint_tilt(terrain, x, y, yaw, robot) if tilt else (0.0, 0.0)
    body = rotation_rpy(roll, pitch, yaw)
    mount = np.array([lidar.mount_x_m, lidar.mount_y_m, lidar.mount_z_m])
    return np.array([x, y, ground]) + body @ mount, body @ lidar.mount_rotation()


def _footprint_tilt(terrain, x, y, yaw, robot) -> tuple[float, float]:
    """(roll, pitch) rad of the least-squares plane under the robot's footprint (5 x 5
    points); unknown points are left out, and too few points give level."""
    u, v = np.meshgrid(np.linspace(-0.5, 0.5, 5) * robot.length_m, np.linspace(-0.5, 0.5, 5))
    u, v = u.ravel(), v.ravel() * robot.width_m
    c, s = math.cos(yaw), math.sin(yaw)
    z = terrain.sample_bilinear(x + c * u - s * v, y + s * u + c * v).astype(np.float64)
    ok = np.isfinite(z)
    if ok.sum() < 6:
        return 0.0, 0.0
    a = np.stack([np.ones(ok.sum()), u[ok], v[ok]], axis=1)
    _, du, dv = np.linalg.lstsq(a, z[ok], rcond=None)[0]
    pitch = -math.atan(du)  # ground rising ahead: nose up, negative pitch (x toward +z)
    roll = math.atan(dv * math.cos(pitch))
    return roll, pitch


def scan_points(
    caster: TerrainRaycaster,
    lidar: SpinningLidar,
    origin: np.ndarray,
    rotation: np.ndarray,
    rng: np.random.Generator,
) -> np.ndarray:
    """(B, A) measured ranges (m, NaN = no return) of one turn of the lidar.

    Ray casting gives the true ranges; then mixed pixels at depth edges, range noise,
    dropouts and the range window are applied, in that order.
    """
    sensor_dirs = lidar.directions()  # (B, A, 3)
    shape = sensor_dirs.shape[:2]
    dirs = sensor_dirs.reshape(-1, 3) @ rotation.T
    ranges, normals = caster.cast(origin, dirs, lidar.max_range_m)
    ranges = ranges.reshape(shape)
    ranges = _mixed_pixels(ranges, normals.reshape(*shape, 3), dirs.reshape(*shape, 3), lidar, rng)
    ranges = ranges + rng.normal(0.0, lidar.range_noise_std_m, shape)
    ranges[rng.random(shape) < lidar.dropout_prob] = np.nan
    ranges[(ranges < lidar.min_range_m) | (ranges > lidar.max_range_m)] = np.nan
    return ranges


def depth_edges(ranges: np.ndarray, normals: np.ndarray, dirs: np.ndarray, gap_m: float):
    """(B, A) bool: rays that straddle a depth edge with a neighbour (next azimuth, wrapping
    round; next beam up) and are the farther of the pair. A pair straddles an edge when each
    hit lies more than ``gap_m`` off the other's tangent plane: on a continuous surface the
    tangent plane predicts the neighbour (exactly on a plane, even at grazing angles);
    across a step it does not."""
    edge = np.zeros(ranges.shape, bool)
    nxt = (np.roll(ranges, -1, 1), np.roll(normals, -1, 1), np.roll(dirs, -1, 1))
    far_a, far_b = _far_of_pair((ranges, normals, dirs), nxt, gap_m)
    edge |= far_a | np.roll(far_b, 1, axis=1)
    far_a, far_b = _far_of_pair(
        (ranges[:-1], normals[:-1], dirs[:-1]), (ranges[1:], normals[1:], dirs[1:]), gap_m
    )
    edge[:-1] |= far_a
    edge[1:] |= far_b
    return edge


def _far_of_pair(a, b, gap_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Of neighbouring rays a and b (range, normal, direction), where they straddle an edge:
    (a is the farther, b is the farther)."""
    (ra, na, da), (rb, nb, db) = a, b
    straddle = (_off_plane(ra, na, da, rb, db) > gap_m) & (_off_plane(rb, nb, db, ra, da) > gap_m)
    return straddle & (ra > rb), straddle & (rb > ra)


def _off_plane(ra, na, da, rb, db) -> np.ndarray:
    """Distance (m) of hit b from the tangent plane at hit a (both from the same origin);
    NaN compares false, so misses are never edges."""
    with np.errstate(invalid="ignore"):
        return np.abs(np.einsum("...k,...k->...", na, rb[..., None] * db - ra[..., None] * da))


def _mixed_pixels(ranges, normals, dirs, lidar, rng) -> np.ndarray:
    """Ranges with mixed pixels: a ray straddling a depth edge returns, with probability
    ``mixed_pixel_prob``, a range uniformly between its foreground neighbour and itself."""
    if lidar.mixed_pixel_prob == 0:
        return ranges
    edge = depth_edges(ranges, normals, dirs, lidar.mixed_pixel_gap_m)
    edge &= rng.random(ranges.shape) < lidar.mixed_pixel_prob
    near = _nearest_neighbour_range(ranges)
    out = ranges.copy()
    u = rng.random(ranges.shape)
    out[edge] = near[edge] + u[edge] * (ranges[edge] - near[edge])
    return out


def _nearest_neighbour_range(ranges: np.ndarray) -> np.ndarray:
    """(B, A) the smallest range among each ray's four neighbours (NaN-aware)."""
    stack = [np.roll(ranges, 1, axis=1), np.roll(ranges, -1, axis=1)]
    pad = np.full((1, ranges.shape[1]), np.nan)
    stack += [np.vstack([pad, ranges[:-1]]), np.vstack([ranges[1:], pad])]
    with np.errstate(all="ignore"):
        return np.fmin.reduce(np.stack(stack), axis=0)


def drifted_poses(poses: np.ndarray, cfg: ScanConfig, rng: np.random.Generator) -> np.ndarray:
    """(N, 3) pose estimates: the true poses plus a random walk in x, y, yaw that starts at
    zero (the map is anchored at the first pose)."""
    steps = rng.normal(0.0, 1.0, (len(poses), 3))
    steps *= [cfg.drift_xy_std_m, cfg.drift_xy_std_m, math.radians(cfg.drift_yaw_std_deg)]
    steps[0] = 0.0
    return poses + np.cumsum(steps, axis=0)


def register(
    ranges: np.ndarray,
    lidar: SpinningLidar,
    caster: TerrainRaycaster,
    true_frame: tuple[np.ndarray, np.ndarray],
    true_pose: np.ndarray,
    estimated_pose: np.ndarray,
    dz_m: float = 0.0,
) -> np.ndarray:
    """(M, 3) map-frame points of the returns, placed with the estimated pose: the sensor
    frame's offset from the true pose is applied to the estimate (x, y, yaw error, and
    ``dz_m``, the estimate's height error). Returns that truly landed on an unknown terrain
    cell are dropped (nothing is known there)."""
    ok = np.isfinite(ranges)
    local = ranges[ok][:, None] * lidar.directions()[ok]  # sensor frame
    origin, rotation = true_frame
    points = local @ rotation.T + origin
    points = points[caster.on_known(points)]
    return believed_frame(points, true_pose, estimated_pose, dz_m)


def believed_frame(
    points: np.ndarray, true_pose, estimated_pose, dz_m: float = 0.0
) -> np.ndarray:
    """(M, 3) map-frame ``points`` of the robot's world moved to where the robot believes
    they are: their offset from the true pose (x, y, yaw) applied to the ``estimated_pose``,
    and ``dz_m``, the estimate's height error, added."""
    points = np.asarray(points, np.float64).reshape(-1, 3)
    dyaw = float(estimated_pose[2] - true_pose[2])
    c, s = math.cos(dyaw), math.sin(dyaw)
    rel = points[:, :2] - np.asarray(true_pose[:2], np.float64)
    xy = rel @ np.array([[c, s], [-s, c]]) + np.asarray(estimated_pose[:2], np.float64)
    return np.column_stack([xy, points[:, 2] + dz_m])


def fuse(terrain: ElevationMap, points: np.ndarray, fusion: str, noise_std_m: float):
    """Bin map-frame points into the terrain's grid.

    Returns:
        heights (H, W) float32 (NaN = no point), variance (H, W) float32 m^2, hits (H, W)
        int32. The variance is the points' spread plus ``noise_std_m^2 / hits``.
    """
    shape = terrain.shape
    rows, cols = terrain.world_to_index(points[:, 0], points[:, 1])
    inside = (rows >= 0) & (rows < shape[0]) & (cols >= 0) & (cols < shape[1])
    flat = np.ravel_multi_index((rows[inside], cols[inside]), shape)
    z = points[inside, 2]
    size = shape[0] * shape[1]
    hits = np.bincount(flat, minlength=size)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.bincount(flat, z, size) / hits
        spread = np.bincount(flat, z * z, size) / hits - mean**2
        variance = np.maximum(spread, 0.0) + noise_std_m**2 / hits
    if fusion == "max":
        top = np.full(size, -np.inf)
        np.maximum.at(top, flat, z)
        mean = np.where(hits > 0, top, np.nan)
    variance = np.where(hits > 0, variance, np.nan)
    grids = (a.reshape(shape).astype(np.float32) for a in (mean, variance))
    return *grids, hits.reshape(shape).astype(np.int32)


def scan_terrain(
    terrain: ElevationMap,
    poses: np.ndarray,
    lidar: SpinningLidar,
    cfg: ScanConfig = ScanConfig(),
    rng: np.random.Generator | None = None,
    robot: RobotSpec | None = None,
) -> SensorMap:
    """The robot's elevation map of ``terrain`` from one lidar turn at each of ``poses``.

    Args:
        terrain: the clean terrain (the one the labels come from).
        poses: (N, 3) x m, y m, yaw rad in the map frame.
        rng: noise, dropout, mixed pixels and drift (default: seed 0).

    Raises:
        MtrmapError: no poses, or a pose off the terrain.
    """
    poses = np.asarray(poses, np.float64).reshape(-1, 3)
    if len(poses) == 0 or not np.isfinite(poses).all():
        raise MtrmapError("a scan needs at least one pose of finite x, y, yaw")
    check_on_terrain(terrain, poses)
    rng = np.random.default_rng(0) if rng is None else rng
    robot = RobotSpec() if robot is None else robot
    frames = [sensor_frame(terrain, p, lidar, robot, cfg.tilt_with_terrain) for p in poses]
    caster = TerrainRaycaster(terrain)
    estimated = drifted_poses(poses, cfg, rng)
    clouds = []
    for pose, est, frame in zip(poses, estimated, frames, strict=True):
        ranges = scan_points(caster, lidar, *frame, rng)
        clouds.append(register(ranges, lidar, caster, frame, pose, est))
    points = np.concatenate(clouds) if clouds else np.empty((0, 3))
    heights, variance, hits = fuse(terrain, points, cfg.fusion, lidar.range_noise_std_m)
    return SensorMap(terrain.replace(heights=heights), variance, hits, poses, estimated)
