"""Fusing lidar returns into a world-frame elevation map, one scan at a time, as a robot's
elevation mapper does it (after Fankhauser et al.'s elevation_mapping).

Every cell holds a height estimate and its variance. A scan's returns in a cell are first
combined (inverse-variance mean, the top return kept beside it); the cell is then updated:

- an empty cell takes the measurement;
- a measurement within ``gate_sigma`` standard deviations of the estimate (Mahalanobis
  distance with both variances) is fused with a 1-D Kalman update;
- one above the gate is a new top surface (an obstacle's top, a step seen from farther
  away): the cell takes it;
- one below the gate is an outlier (a ray that grazed past an edge, a mixed pixel): it is
  not fused, but the cell's variance grows by ``outlier_variance_m2``, so a surface that
  really is lower wins after a few scans (elevation_mapping's "multi-height noise").

A return's variance is its range noise projected on the vertical plus the beam's angular
spread at its range: var = (sigma_r * sin(elevation))^2 + (range * sigma_angle)^2 * cos^2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mtrmap.config import require
from mtrmap.errors import MtrmapError
from mtrmap.grid import ElevationMap


@dataclass(frozen=True)
class FusionConfig:
    """How returns update the map.

    Attributes:
        range_noise_std_m: a return's range noise (the lidar's, m).
        angle_noise_std_rad: the beam's angular spread (rad).
        gate_sigma: Mahalanobis gate of the Kalman update (standard deviations).
        outlier_variance_m2: variance added to a cell per scan whose returns there are below
            the gate: (5 cm)^2, so a top that was wrong by dh (a mixed pixel, a removed
            object) is forgotten after about (dh / gate_sigma)^2 / 0.0025 scans, 10 for 40 cm.
        min_variance_m2: floor of a cell's variance (keeps it open to new surfaces).
    """

    range_noise_std_m: float = 0.03
    angle_noise_std_rad: float = 0.003
    gate_sigma: float = 2.5
    outlier_variance_m2: float = 0.0025
    min_variance_m2: float = 1e-5

    def __post_init__(self) -> None:
        require(
            self,
            range_noise_std_m="(0, inf)",
            angle_noise_std_rad="[0, inf)",
            gate_sigma="(0, inf)",
            outlier_variance_m2="[0, inf)",
            min_variance_m2="(0, inf)",
        )


class ElevationFusion:
    """The robot's elevation map on a fixed world grid (that of ``grid``), fused scan by scan.

    Attributes:
        height: (H, W) float64 m, NaN where nothing was measured.
        variance: (H, W) float64 m^2 (inf where nothing was measured).
    """

    def __init__(self, grid: ElevationMap, cfg: FusionConfig = FusionConfig()):
        self._grid = grid
        self.resolution, self.origin = grid.resolution, grid.origin
        self.frame_id, self.shape = grid.frame_id, grid.shape
        self.cfg = cfg
        self.height = np.full(self.shape, np.nan)
        self.variance = np.full(self.shape, np.inf)

    def add(self, points: np.ndarray, sensor_origin: np.ndarray) -> int:
        """Fuse one scan's (N, 3) map-frame returns, measured from ``sensor_origin`` (3,);
        returns the number of cells it updated. Returns off the grid are ignored."""
        points = np.asarray(points, np.float64).reshape(-1, 3)
        if not np.isfinite(points).all():
            raise MtrmapError("lidar returns must be finite (drop the rays without a return)")
        cell, z, var = self._measurements(points, np.asarray(sensor_origin, np.float64))
        if cell.size == 0:
            return 0
        h, v = self.height.ravel()[cell], self.variance.ravel()[cell]
        empty = np.isnan(h)
        v = np.where(empty, 1.0, v)  # an empty cell takes the measurement (no inf / inf)
        distance = np.where(empty, np.inf, np.abs(z - np.where(empty, 0.0, h)) / np.sqrt(v + var))
        inside = ~empty & (distance <= self.cfg.gate_sigma)
        above = ~empty & ~inside & (z > h)
        below = ~empty & ~inside & ~above
        gain = np.where(inside, v / (v + var), 0.0)
        new_h = np.where(empty | above, z, h + gain * (z - h))
        new_v = np.where(empty | above, var, (1 - gain) * v)
        new_v = np.where(below, v + self.cfg.outlier_variance_m2, new_v)
        self.height.ravel()[cell] = new_h
        self.variance.ravel()[cell] = np.maximum(new_v, self.cfg.min_variance_m2)
        return int(cell.size)

    def _measurements(self, points: np.ndarray, origin: np.ndarray):
        """(cells, height, variance) of one scan: the returns of a cell combined by inverse
        variance, or its top return where that is above the mean by more than the gate (an
        edge: the top is the surface the robot meets)."""
        rows, cols = self._grid.world_to_index(points[:, 0], points[:, 1])
        ok = (rows >= 0) & (rows < self.shape[0]) & (cols >= 0) & (cols < self.shape[1])
        points, rows, cols = points[ok], rows[ok], cols[ok]
        if len(points) == 0:
            return np.zeros(0, np.int64), np.zeros(0), np.zeros(0)
        var = self.return_variance(points, origin)
        flat = rows.astype(np.int64) * self.shape[1] + cols
        cells, inverse = np.unique(flat, return_inverse=True)
        w = 1.0 / var
        wsum = np.bincount(inverse, w)
        mean = np.bincount(inverse, w * points[:, 2]) / wsum
        mean_var = 1.0 / wsum
        top = np.full(len(cells), -np.inf)
        np.maximum.at(top, inverse, points[:, 2])
        gate = self.cfg.gate_sigma * np.sqrt(np.bincount(inverse, var) / np.bincount(inverse))
        use_top = top - mean > gate
        return cells, np.where(use_top, top, mean), np.where(use_top, var.max(), mean_var)

    def return_variance(self, points: np.ndarray, origin: np.ndarray) -> np.ndarray:
        """(N,) height variance of returns measured from ``origin`` (module docstring)."""
        d = points - origin
        rng = np.maximum(np.linalg.norm(d, axis=1), 1e-6)
        sin_el = np.abs(d[:, 2]) / rng
        cos_el = np.sqrt(np.maximum(1 - sin_el**2, 0.0))
        cfg = self.cfg
        return (cfg.range_noise_std_m * sin_el) ** 2 + (rng * cfg.angle_noise_std_rad * cos_el) ** 2

    @property
    def known(self) -> np.ndarray:
        """(H, W) bool: cells with a height."""
        return np.isfinite(self.height)

    def elevation(self) -> ElevationMap:
        """The whole fused map (float32 heights, NaN = never measured)."""
        return ElevationMap.from_array(
            self.height.astype(np.float32), self.resolution, self.origin, self.frame_id
        )

    def window(self, x: float, y: float, side_m: float) -> ElevationMap:
        """The ``side_m`` square of the map centred as near ``(x, y)`` as whole cells allow
        (so successive windows differ by whole cells), clipped to the grid."""
        rows, cols = self._window_cells(x, y, side_m)
        origin = (self.origin[0] + cols.start * self.resolution,
                  self.origin[1] + rows.start * self.resolution)  # fmt: skip
        heights = self.height[rows, cols].astype(np.float32)
        return ElevationMap.from_array(heights, self.resolution, origin, self.frame_id)

    def window_variance(self, x: float, y: float, side_m: float) -> np.ndarray:
        """The fused variance (m^2, float32, NaN where never measured) on :meth:`window`'s
        cells."""
        v = self.variance[self._window_cells(x, y, side_m)].astype(np.float32)
        return np.where(np.isfinite(v), v, np.nan)

    def _window_cells(self, x: float, y: float, side_m: float) -> tuple[slice, slice]:
        n = int(round(side_m / self.resolution))
        r0 = int(round((y - self.origin[1]) / self.resolution)) - n // 2
        c0 = int(round((x - self.origin[0]) / self.resolution)) - n // 2
        r0 = min(max(r0, 0), max(self.shape[0] - n, 0))
        c0 = min(max(c0, 0), max(self.shape[1] - n, 0))
        return slice(r0, r0 + n), slice(c0, c0 + n)


def height_error(fused: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    """Median and 95th percentile of |fused - truth| (m) over the cells both know: a fused
    map's height error against the terrain it was made of (same grid)."""
    with np.errstate(invalid="ignore"):
        err = np.abs(np.asarray(fused, np.float64) - truth)
    err = err[np.isfinite(err)]
    if not err.size:
        return {"median": math.nan, "p95": math.nan}
    return {"median": round(float(np.median(err)), 4),
            "p95": round(float(np.percentile(err, 95)), 4)}  # fmt: skip
