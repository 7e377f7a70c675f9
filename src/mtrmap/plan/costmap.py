"""What a planner needs from a map: P(traversable) at a point for a heading, and what it costs.

A :class:`DirectionalCostmap` wraps the MTrMap's (8, H, W) probabilities. A pose's probability
is read where the label of docs/design.md §5 is about: the robot's front centre, half its
length ahead of its centre, which is the point that crosses the target cell in the rollout that
made the label. Between heading bins it is interpolated linearly (P at 10° = 7/9 of bin 0 +
2/9 of bin 1).

Isotropic variants, for comparison with the same search (:func:`isotropic`):
``min`` (every heading gets the worst one), ``max`` (the best one) and ``geometric`` (the
geometric baseline's thresholds on isotropic footprint features: the slope magnitude, the
largest step and the roughness over a robot-sized window, as a scalar costmap would have).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from mtrmap.config import require
from mtrmap.errors import MtrmapError
from mtrmap.grid import NUM_DIRECTIONS, ElevationMap, MTrMap
from mtrmap.mapping.geometric import GeometricThresholds

ISOTROPIC = ("min", "max", "geometric")


@dataclass(frozen=True)
class CostConfig:
    """How P(traversable) becomes a cost.

    Attributes:
        min_probability: poses below this P are forbidden. 0.7, not the class boundary 0.5:
            driving the plans in MuJoCo (benchmarks/planning.py, README) showed that the
            student's errors sit at P 0.5..0.7, at the edges of steps and ramps.
        weight: lambda, the extra cost per metre of (1 - P): a metre at P costs 1 + lambda (1 - P).
        unknown_cost: None (default): unknown cells are forbidden; a number: they are allowed and
            cost 1 + this per metre.
        margin_cells: a pose's P is the least P of its heading within this many cells of the
            point read (a morphological erosion): the follower's tracking error and the map's
            blur at sharp edges (steps, path borders) then stay on the allowed side (2 cells,
            8 cm: over twice the follower's largest tracking error, 3.3 cm, measured by
            benchmarks/follower.py on bends, slopes and rough ground). Unknown cells rank as
            what they cost: where they are forbidden, as the lowest P (unknown spreads);
            where they are allowed, a forbidden cell's P spreads into them and known cells
            take the least P of their known neighbours (so a wall beside unseen ground keeps
            its margin).
    """

    min_probability: float = 0.7
    weight: float = 5.0
    unknown_cost: float | None = None
    margin_cells: int = 2

    def __post_init__(self) -> None:
        require(self, min_probability="[0, 1]", weight="[0, inf)", margin_cells="[0, 50]")
        if self.unknown_cost is not None:
            require(self, unknown_cost="[0, inf)")


class DirectionalCostmap:
    """P(traversable) of poses, and the cost per metre of driving through them.

    Args:
        trav: (8, H, W) P(traversable) per heading bin k * 45 deg, NaN = unknown.
        resolution: cell size, metres.
        origin: map-frame (x, y) of the outer corner of cell (0, 0), metres.
        front_offset_m: the robot's front centre is this far ahead of its centre (L / 2).
    """

    def __init__(
        self,
        trav: np.ndarray,
        resolution: float,
        origin: tuple[float, float],
        front_offset_m: float,
        cfg: CostConfig = CostConfig(),
    ):
        self.trav = np.asarray(trav, np.float32)
        if self.trav.ndim != 3 or self.trav.shape[0] != NUM_DIRECTIONS:
            raise MtrmapError(f"a costmap needs (8, H, W) probabilities, got {self.trav.shape}")
        if cfg.margin_cells:
            self.trav = _eroded(self.trav, cfg)
        self.resolution, self.origin = float(resolution), tuple(map(float, origin))
        self.front_offset_m, self.cfg = float(front_offset_m), cfg
        self.shape = self.trav.shape[1:]
        # where the map has a value for some heading: the robot's centre must be there too, so
        # that its body (not only the front point the labels are about) stays on known ground
        with np.errstate(invalid="ignore"):
            self.known = np.isfinite(self.trav).any(axis=0)
        self.reverse_forbidden: np.ndarray | None = None  # (8, H, W): limit_reverse_slopes

    @classmethod
    def from_mtrmap(
        cls, mtr: MTrMap, front_offset_m: float, cfg: CostConfig = CostConfig()
    ) -> DirectionalCostmap:
        return cls(mtr.trav, mtr.resolution, mtr.origin, front_offset_m, cfg)

    def cells(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(row, col, inside) of the cells holding map-frame points (row, col clipped)."""
        col = np.floor((np.asarray(x) - self.origin[0]) / self.resolution).astype(np.int64)
        row = np.floor((np.asarray(y) - self.origin[1]) / self.resolution).astype(np.int64)
        inside = (row >= 0) & (row < self.shape[0]) & (col >= 0) & (col < self.shape[1])
        return np.clip(row, 0, self.shape[0] - 1), np.clip(col, 0, self.shape[1] - 1), inside

    def limit_reverse_slopes(
        self, emap: ElevationMap, max_climb_deg: float, max_descent_deg: float
    ) -> None:
        """Forbid backing up slopes steeper than ``max_climb_deg`` and down slopes steeper
        than ``max_descent_deg``, read on ``emap`` (the robot's map, on this costmap's grid).
        The labels were driven forward, and the Hunter SE stalls backing up 20 deg, which it
        climbs forward, and tipped over backing down a 30 cm drop (benchmarks/reverse.py).
        The slope is the terrain's gradient along the direction of travel, over the
        wheelbase's scale (heights smoothed with a 3-cell Gaussian, which turns a 25 cm step
        into a 40 deg slope); unknown heights do not forbid."""
        if emap.shape != self.shape:
            raise MtrmapError(f"the elevation map is {emap.shape}, the costmap {self.shape}")
        z = emap.heights.astype(np.float64)
        known = np.isfinite(z)
        z = ndimage.gaussian_filter(np.where(known, z, 0.0), 3.0)
        weight = ndimage.gaussian_filter(known.astype(np.float64), 3.0)
        z = np.divide(z, weight, out=np.zeros_like(z), where=weight > 1e-6)
        gy, gx = np.gradient(z, self.resolution)
        angles = np.arange(NUM_DIRECTIONS) * np.pi / 4
        climb = np.cos(angles)[:, None, None] * gx + np.sin(angles)[:, None, None] * gy
        steep = (climb > np.tan(np.radians(max_climb_deg))) | (
            climb < -np.tan(np.radians(max_descent_deg))
        )
        self.reverse_forbidden = steep & known

    def probability(self, x, y, yaw, backward: bool = False) -> np.ndarray:
        """P(traversable) of robot poses (centre x, y in metres, yaw in rad); NaN where the
        front centre is on an unknown cell, or the centre is where the map has no value at any
        heading (within 22 cells of the edge, or of unknown input); 0 where the centre or the
        front centre is off the map: the robot cannot drive off it, even where unknown cells
        are allowed. ``backward`` (a bool, or bools broadcast against ``x``): ``yaw`` is the
        direction of travel of a robot backing up, and the slopes
        :meth:`limit_reverse_slopes` forbids are 0."""
        x, y, yaw = np.broadcast_arrays(*(np.asarray(v, np.float64) for v in (x, y, yaw)))
        fx = x + self.front_offset_m * np.cos(yaw)
        fy = y + self.front_offset_m * np.sin(yaw)
        row, col, inside = self.cells(fx, fy)
        k = np.mod(yaw, 2 * np.pi) / (np.pi / 4)
        k0 = np.floor(k).astype(np.int64) % NUM_DIRECTIONS
        w = (k - np.floor(k)).astype(np.float32)
        p = (1 - w) * self.trav[k0, row, col] + w * self.trav[(k0 + 1) % NUM_DIRECTIONS, row, col]
        backward = np.asarray(backward)
        if self.reverse_forbidden is not None and backward.any():
            nearest = np.round(k).astype(np.int64) % NUM_DIRECTIONS
            p = np.where(backward & self.reverse_forbidden[nearest, row, col], 0.0, p)
        crow, ccol, centre_inside = self.cells(x, y)
        on_map = inside & centre_inside
        return np.where(on_map, np.where(self.known[crow, ccol], p, np.nan), 0.0)

    def cost_per_metre(self, p: np.ndarray) -> np.ndarray:
        """Cost of a metre driven at probability ``p``; inf where forbidden."""
        cfg = self.cfg
        cost = np.where(p >= cfg.min_probability, 1 + cfg.weight * (1 - p), np.inf)
        if cfg.unknown_cost is not None:
            cost = np.where(np.isnan(p), 1 + cfg.unknown_cost, cost)
        return cost

    def without_footprint(
        self, x: float, y: float, yaw: float, half_length_m: float, half_width_m: float
    ) -> DirectionalCostmap:
        """A copy in which the cells under the robot at (x, y, yaw), a rectangle of half sides
        ``half_length_m`` along its heading and ``half_width_m`` across, are unknown. A robot
        that replans from where it stands uses it: the map cannot judge the ground under the
        robot (its lidar's blind zone, its own footprint), and the robot is on it anyway.
        Only the footprint: what lies ahead of the bumper is read as mapped, so a wall there
        stays a wall."""
        out = copy.copy(self)
        reach = np.hypot(half_length_m, half_width_m)
        r0, c0, _ = self.cells(x - reach, y - reach)
        r1, c1, _ = self.cells(x + reach, y + reach)
        rows, cols = np.ogrid[r0 : r1 + 1, c0 : c1 + 1]
        dx = self.origin[0] + (cols + 0.5) * self.resolution - x
        dy = self.origin[1] + (rows + 0.5) * self.resolution - y
        along = dx * np.cos(yaw) + dy * np.sin(yaw)
        across = -dx * np.sin(yaw) + dy * np.cos(yaw)
        under = (np.abs(along) <= half_length_m) & (np.abs(across) <= half_width_m)
        out.trav = self.trav.copy()
        out.trav[:, r0 : r1 + 1, c0 : c1 + 1][:, under] = np.nan
        # the centre may stand there (the robot does): a pose's P is then its front's, unknown
        # inside the footprint and as mapped beyond it (marking the centre unknown made every
        # pose centred in the footprint unknown, and the plan's first half metre could push
        # the bumper into a wall just ahead)
        out.known = self.known.copy()
        out.known[r0 : r1 + 1, c0 : c1 + 1][under] = True
        return out

    def forbidding(
        self, points: list[tuple[float, float, float]], radius_m: float, half_angle_rad: float
    ) -> DirectionalCostmap:
        """A copy in which the poses whose front centre (the point a pose's P is read at)
        lies within ``radius_m`` of a point (x, y) of ``points`` at a heading within
        ``half_angle_rad`` of its heading are forbidden (P 0): every heading bin within the
        half angle, so that the headings between two forbidden bins are forbidden too."""
        out = copy.copy(self)
        out.trav = self.trav.copy()
        bins = np.arange(NUM_DIRECTIONS) * (2 * np.pi / NUM_DIRECTIONS)
        for x, y, heading in points:
            r0, c0, _ = self.cells(x - radius_m, y - radius_m)
            r1, c1, _ = self.cells(x + radius_m, y + radius_m)
            rows, cols = np.ogrid[r0 : r1 + 1, c0 : c1 + 1]
            dx = self.origin[0] + (cols + 0.5) * self.resolution - x
            dy = self.origin[1] + (rows + 0.5) * self.resolution - y
            disc = np.hypot(dx, dy) <= radius_m
            near = np.abs(np.angle(np.exp(1j * (bins - heading)))) <= half_angle_rad
            for k in np.flatnonzero(near):
                out.trav[k, r0 : r1 + 1, c0 : c1 + 1][disc] = 0.0
        return out

    def path_cost(
        self,
        poses: np.ndarray,
        directions: np.ndarray | None = None,
        turn_cost_m: float = 0.0,
    ) -> float:
        """Cost of driving the (N, 3) poses (x, y, yaw) in order: each segment's length times
        the cost per metre at its end pose, read at the heading of travel (yaw + pi where
        ``directions`` (N,) is -1: backward), and each turn on the spot (direction 0) its
        angle times ``turn_cost_m`` times the cost per metre there, as the planner counts it;
        inf if any pose is forbidden."""
        poses = np.asarray(poses, np.float64)
        if len(poses) < 2:
            return 0.0
        step = np.hypot(*np.diff(poses[:, :2], axis=0).T)
        if directions is not None and turn_cost_m and (np.asarray(directions)[1:] == 0).any():
            turned = np.abs(np.angle(np.exp(1j * np.diff(poses[:, 2]))))
            step = np.where(np.asarray(directions)[1:] == 0, turn_cost_m * turned, step)
        heading = poses[1:, 2]
        p = self.probability(poses[1:, 0], poses[1:, 1], heading)
        if directions is not None and (np.asarray(directions)[1:] < 0).any():
            back = np.asarray(directions)[1:] < 0
            p_back = self.probability(poses[1:, 0], poses[1:, 1], heading + np.pi, backward=True)
            p = np.where(back, p_back, p)
        per_metre = self.cost_per_metre(p)
        if not np.isfinite(per_metre).all():  # a forbidden pose, also where the step is 0
            return math.inf
        return float((step * per_metre).sum())

    def heading_probabilities(self) -> np.ndarray:
        """(8, H, W) P per bin, NaN unknown (the heuristic's graph uses it)."""
        return self.trav


def _eroded(trav: np.ndarray, cfg: CostConfig) -> np.ndarray:
    """(8, H, W) the least P within ``cfg.margin_cells`` of each cell, per heading
    (:class:`CostConfig`'s ``margin_cells`` says how unknown cells rank)."""
    size = (1, 2 * cfg.margin_cells + 1, 2 * cfg.margin_cells + 1)
    unknown = np.isnan(trav)
    if cfg.unknown_cost is None:  # unknown is forbidden: it ranks lowest and spreads
        low = ndimage.minimum_filter(np.where(unknown, -1.0, trav), size=size, mode="nearest")
        return np.where(low < 0, np.nan, low).astype(np.float32)
    # unknown is allowed: the least known P around (2: no known neighbour)
    low = ndimage.minimum_filter(np.where(unknown, 2.0, trav), size=size, mode="nearest")
    spread = unknown & (low < cfg.min_probability)  # a forbidden cell's margin reaches it
    return np.where(unknown & ~spread, np.nan, low).astype(np.float32)


def isotropic(
    mtr: MTrMap, kind: str, front_offset_m: float, cfg: CostConfig = CostConfig()
) -> DirectionalCostmap:
    """The ``min`` or ``max`` over headings of an MTrMap, the same for every heading."""
    if kind not in ("min", "max"):
        raise MtrmapError(f"isotropic variant must be one of {ISOTROPIC}, got {kind!r}")
    reduce = np.min if kind == "min" else np.max
    with np.errstate(invalid="ignore"):
        one = reduce(mtr.trav, axis=0)  # NaN anywhere -> NaN: unknown stays unknown
    trav = np.broadcast_to(one, mtr.trav.shape)
    return DirectionalCostmap(trav, mtr.resolution, mtr.origin, front_offset_m, cfg)


def geometric_costmap(
    emap: ElevationMap,
    thresholds: GeometricThresholds,
    window_m: float,
    front_offset_m: float,
    cfg: CostConfig = CostConfig(),
) -> DirectionalCostmap:
    """The geometric baseline as an isotropic costmap: a cell is traversable (P = 1) iff over
    the ``window_m`` square around it the plane's slope is below the strictest of the
    baseline's pitch and roll limits, the largest step between neighbours is below its step
    limit and the roughness (residual std) below its roughness limit; else P = 0."""
    res = emap.resolution
    size = max(int(round(window_m / res)) | 1, 3)
    known = np.isfinite(emap.heights)
    z = np.where(known, emap.heights, np.nanmean(emap.heights)).astype(np.float64)
    slope, roughness = _plane_fit(z, size, res)
    step = np.zeros_like(z)
    for axis in (0, 1):
        d = np.abs(np.diff(z, axis=axis))
        pad = [(0, 0), (0, 0)]
        pad[axis] = (0, 1)
        step = np.maximum(step, np.pad(d, pad))
    step = ndimage.maximum_filter(step, size=size, mode="nearest")
    limit = min(thresholds.pitch_up, thresholds.pitch_down, thresholds.roll_max)
    free = (slope < limit) & (step < thresholds.step_max_m)
    free &= roughness < thresholds.roughness_max_m
    # unknown where the window holds an unknown cell, as the student's policy
    unknown = ndimage.maximum_filter((~known).astype(np.uint8), size=size, mode="constant", cval=1)
    p = np.where(unknown > 0, np.nan, free.astype(np.float32))
    trav = np.broadcast_to(p.astype(np.float32), (NUM_DIRECTIONS, *p.shape))
    return DirectionalCostmap(trav, res, emap.origin, front_offset_m, cfg)


def _plane_fit(z: np.ndarray, size: int, res: float) -> tuple[np.ndarray, np.ndarray]:
    """(slope angle rad, residual std m) of the least-squares plane over each ``size`` square,
    from box-filtered moments (the window's coordinates are centred, so x and y decouple)."""
    mean = lambda a: ndimage.uniform_filter(a, size=size, mode="nearest")  # noqa: E731
    rows, cols = np.indices(z.shape, dtype=np.float64)
    x, y = cols * res, rows * res
    mx, my, mz = mean(x), mean(y), mean(z)
    sxx = mean(x * x) - mx * mx
    syy = mean(y * y) - my * my
    sxz = mean(x * z) - mx * mz
    syz = mean(y * z) - my * mz
    gx = np.divide(sxz, sxx, out=np.zeros_like(z), where=sxx > 1e-12)
    gy = np.divide(syz, syy, out=np.zeros_like(z), where=syy > 1e-12)
    var = mean(z * z) - mz * mz - gx * sxz - gy * syz
    return np.arctan(np.hypot(gx, gy)), np.sqrt(np.maximum(var, 0))
