"""Gridded maps and the direction convention every module shares (docs/design.md §2).

Frames: map frame x east, y north, z up, SI units. ``heights[row, col]`` with ``row`` growing
with +y and ``col`` with +x; ``origin`` is the (x, y) of the outer corner of cell (0, 0), so the
centre of cell (i, j) is ``origin + ((j + 0.5) * res, (i + 0.5) * res)``. Unknown cells are NaN.

Directions: k = 0..7, heading ``theta_k = k * pi / 4`` counter-clockwise from +x; direction k
means the robot *travels* with heading theta_k. Channels are named ``trav_k{k}``.

Rotation note: because rows grow *north*, ``np.rot90(heights)`` turns the terrain clockwise in
the map frame. A counter-clockwise quarter turn of the terrain is ``np.rot90(heights, -1)``, and
it moves direction k to k + 2. :meth:`ElevationMap.rot90` does this bookkeeping.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from mtrmap.errors import MtrmapError

NUM_DIRECTIONS = 8
HEADINGS_RAD = np.arange(NUM_DIRECTIONS) * (np.pi / 4)
DIRECTION_NAMES = tuple(f"trav_k{k}" for k in range(NUM_DIRECTIONS))
COMPASS = ("E", "NE", "N", "NW", "W", "SW", "S", "SE")


def rotate_direction(k: int | np.ndarray, quarter_turns: int) -> int | np.ndarray:
    """Index of direction ``k`` after the terrain turns ``quarter_turns`` x 90 deg CCW."""
    return (k + 2 * quarter_turns) % NUM_DIRECTIONS


def mirror_direction(k: int | np.ndarray) -> int | np.ndarray:
    """Index of direction ``k`` after mirroring across the x axis (y -> -y, a row flip)."""
    return (-k) % NUM_DIRECTIONS


def heading_to_direction(heading_rad: float) -> int:
    """The nearest of the 8 bin directions to a heading in radians."""
    return int(round(heading_rad / (np.pi / 4))) % NUM_DIRECTIONS


def _check_resolution(resolution: float) -> float:
    resolution = float(resolution)
    if not math.isfinite(resolution) or resolution <= 0:
        raise MtrmapError(f"resolution must be a positive number of metres, got {resolution}")
    return resolution


# Heights beyond this are not terrain (Everest is 8.8 km): a unit mix-up or a no-data value.
MAX_ABS_HEIGHT_M = 10_000.0


def scale_heights(values: np.ndarray, height_scale: float) -> np.ndarray:
    """``values`` (any real numbers, e.g. integer centimetres) times ``height_scale`` m/unit."""
    scale = float(height_scale)
    if not math.isfinite(scale) or scale <= 0:
        raise MtrmapError(f"height_scale must be a positive number of metres per unit, got {scale}")
    values = np.asarray(values)
    if not (np.issubdtype(values.dtype, np.integer) or np.issubdtype(values.dtype, np.floating)):
        raise MtrmapError(f"heights must be real numbers, got dtype {values.dtype}")
    return values.astype(np.float64) * scale


def check_height_dtype(dtype: np.dtype) -> None:
    """Refuse a dtype heights in metres cannot have: integers (their unit must be given: they
    are usually millimetres or centimetres), complex, bool, strings, objects."""
    if np.issubdtype(dtype, np.integer):
        raise MtrmapError(
            f"heights are integers ({dtype}), so their unit is unknown: give it as metres per "
            "unit with --height-scale (height_scale=), e.g. 0.001 for millimetres, 0.01 for "
            "centimetres, 1 for metres"
        )
    if not np.issubdtype(dtype, np.floating):
        hint = "; take the real part yourself if that is what it means" if dtype.kind == "c" else ""
        raise MtrmapError(f"heights must be real floating-point metres, got dtype {dtype}{hint}")


def _heights_in_metres(values: np.ndarray) -> tuple[np.ndarray, int]:
    """(H, W) float32 metres (+-inf -> NaN, unknown) and the number of infinite values.

    Refuses what cannot be metres: see :func:`check_height_dtype`, and finite values beyond
    :data:`MAX_ABS_HEIGHT_M`.
    """
    check_height_dtype(values.dtype)
    finite = np.isfinite(values)
    peak = float(np.max(np.abs(values), where=finite, initial=0.0))
    if peak > MAX_ABS_HEIGHT_M:
        raise MtrmapError(
            f"a height of {peak:.4g} m in magnitude is beyond +-{MAX_ABS_HEIGHT_M:g} m, so these "
            "are not terrain heights in metres: check the unit (--height-scale) or mark no-data "
            "cells NaN"
        )
    heights = np.ascontiguousarray(values, dtype=np.float32)
    count = int(np.isinf(values).sum())
    if count:
        heights = np.where(finite, heights, np.float32(np.nan))
    return heights, count


@dataclass(frozen=True, eq=False)
class _Grid:
    """Shared geometry of a regular grid: resolution (m/cell) and origin (m, corner of cell 0,0)."""

    resolution: float
    origin: tuple[float, float] = (0.0, 0.0)
    frame_id: str = "map"

    @property
    def shape(self) -> tuple[int, int]:  # pragma: no cover - overridden
        raise NotImplementedError

    @property
    def size_m(self) -> tuple[float, float]:
        """(width along x, height along y) in metres."""
        rows, cols = self.shape
        return cols * self.resolution, rows * self.resolution

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the outer cell edges, for matplotlib ``extent``."""
        width, height = self.size_m
        x0, y0 = self.origin
        return x0, x0 + width, y0, y0 + height

    def cell_to_world(self, rows, cols) -> tuple[np.ndarray, np.ndarray]:
        """Map-frame (x, y) in metres of the centres of cells (rows, cols); fractional allowed."""
        x = self.origin[0] + (np.asarray(cols, dtype=np.float64) + 0.5) * self.resolution
        y = self.origin[1] + (np.asarray(rows, dtype=np.float64) + 0.5) * self.resolution
        return x, y

    def world_to_cell(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """Fractional (row, col) of map-frame points; cell centres land on integers."""
        col = (np.asarray(x, dtype=np.float64) - self.origin[0]) / self.resolution - 0.5
        row = (np.asarray(y, dtype=np.float64) - self.origin[1]) / self.resolution - 0.5
        return row, col

    def world_to_index(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """Integer (row, col) of the cells containing map-frame points (may be out of bounds)."""
        row, col = self.world_to_cell(x, y)
        return np.floor(row + 0.5).astype(np.int64), np.floor(col + 0.5).astype(np.int64)

    def contains(self, x, y) -> np.ndarray:
        """Whether map-frame points fall inside the grid."""
        row, col = self.world_to_index(x, y)
        rows, cols = self.shape
        return (row >= 0) & (row < rows) & (col >= 0) & (col < cols)

    def _rotated_origin(self, quarter_turns: int) -> tuple[float, float]:
        """Origin after a CCW rotation about the grid centre (the centre stays fixed)."""
        x0, x1, y0, y1 = self.extent
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        width, height = self.size_m
        if quarter_turns % 2:
            width, height = height, width
        return cx - width / 2, cy - height / 2

    def _crop_origin(self, row0: int, col0: int) -> tuple[float, float]:
        return (
            self.origin[0] + col0 * self.resolution,
            self.origin[1] + row0 * self.resolution,
        )


@dataclass(frozen=True, eq=False)
class ElevationMap(_Grid):
    """A 2.5-D elevation map: ``heights`` (rows, cols) float32 metres, NaN = unknown.

    Attributes:
        heights: (H, W) float32, metres, row = +y, col = +x (docs/design.md §2).
        resolution: cell size in metres.
        origin: map-frame (x, y) in metres of the outer corner of cell (0, 0).
        frame_id: name of the map frame (kept from ROS messages).
    """

    heights: np.ndarray = field(default=None, kw_only=True)  # type: ignore[assignment]
    # How many +-inf values the heights were built from (now NaN = unknown); for summaries.
    infinite_cells: int = field(default=0, init=False, repr=False)

    def __post_init__(self) -> None:
        heights = np.asarray(self.heights)
        if heights.ndim != 2 or min(heights.shape) < 1:
            raise MtrmapError(
                f"an elevation map must be a 2-D array of heights, got shape {heights.shape}"
            )
        heights, infinite = _heights_in_metres(heights)
        object.__setattr__(self, "heights", heights)
        object.__setattr__(self, "infinite_cells", infinite)
        object.__setattr__(self, "resolution", _check_resolution(self.resolution))
        origin = tuple(float(v) for v in np.asarray(self.origin, dtype=np.float64).ravel())
        if len(origin) != 2:
            raise MtrmapError(f"origin must be (x, y) in metres, got {self.origin}")
        object.__setattr__(self, "origin", origin)

    @classmethod
    def from_array(
        cls,
        heights,
        resolution: float,
        origin=(0.0, 0.0),
        frame_id="map",
        height_scale: float | None = None,
    ):
        """Wrap an array of heights at ``resolution`` m/cell: metres, or file units times
        ``height_scale`` (metres per unit, e.g. 0.01 for centimetres; required for integers)."""
        heights = np.asarray(heights)
        if height_scale is not None:
            heights = scale_heights(heights, height_scale)
        return cls(resolution=resolution, origin=origin, frame_id=frame_id, heights=heights)

    @property
    def shape(self) -> tuple[int, int]:
        return self.heights.shape  # type: ignore[return-value]

    @property
    def valid(self) -> np.ndarray:
        """(H, W) bool, True where the height is known."""
        return np.isfinite(self.heights)

    def replace(self, **changes) -> ElevationMap:
        """A copy with some fields changed."""
        return dataclasses.replace(self, **changes)

    def crop(self, rows: slice, cols: slice) -> ElevationMap:
        """The sub-map ``heights[rows, cols]`` with its origin moved to match."""
        r0, r1, _ = rows.indices(self.shape[0])
        c0, c1, _ = cols.indices(self.shape[1])
        if r1 <= r0 or c1 <= c0:
            raise MtrmapError(f"crop rows {rows} cols {cols} is empty for a map of {self.shape}")
        return self.replace(heights=self.heights[r0:r1, c0:c1], origin=self._crop_origin(r0, c0))

    def crop_world(self, x_min: float, x_max: float, y_min: float, y_max: float) -> ElevationMap:
        """The cells whose centres lie inside the map-frame box (metres)."""
        res = self.resolution
        c0 = max(int(np.ceil((x_min - self.origin[0]) / res - 0.5)), 0)
        c1 = int(np.floor((x_max - self.origin[0]) / res - 0.5)) + 1
        r0 = max(int(np.ceil((y_min - self.origin[1]) / res - 0.5)), 0)
        r1 = int(np.floor((y_max - self.origin[1]) / res - 0.5)) + 1
        return self.crop(slice(r0, r1), slice(c0, c1))

    def resample(self, resolution: float) -> ElevationMap:
        """The same area at another cell size, keeping the outer extent's corner at ``origin``.

        Downsampling by an integer factor averages blocks (a block with any unknown cell is
        unknown); any other ratio interpolates bilinearly between cell centres, and a new cell is
        unknown if any of the four input cells it reads is unknown.
        """
        resolution = _check_resolution(resolution)
        factor = resolution / self.resolution
        if factor > 1 and abs(factor - round(factor)) < 1e-9:
            return self._block_mean(int(round(factor)))
        width, height = self.size_m
        rows = max(int(round(height / resolution)), 1)
        cols = max(int(round(width / resolution)), 1)
        out = ElevationMap.from_array(np.zeros((rows, cols)), resolution, self.origin)
        rr, cc = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
        x, y = out.cell_to_world(rr, cc)
        return out.replace(heights=self.sample_bilinear(x, y), frame_id=self.frame_id)

    def _block_mean(self, factor: int) -> ElevationMap:
        rows, cols = (s // factor for s in self.shape)
        if rows < 1 or cols < 1:
            raise MtrmapError(f"map of {self.shape} cells is too small to downsample {factor}x")
        block = self.heights[: rows * factor, : cols * factor]
        block = block.reshape(rows, factor, cols, factor).mean(axis=(1, 3))
        return self.replace(heights=block, resolution=self.resolution * factor)

    def sample_bilinear(self, x, y) -> np.ndarray:
        """Heights (m) at map-frame points by bilinear interpolation between cell centres.

        Points outside the grid, or whose four neighbouring cells include an unknown one, are NaN.
        """
        row, col = self.world_to_cell(x, y)
        rows, cols = self.shape
        r0 = np.floor(row).astype(np.int64)
        c0 = np.floor(col).astype(np.int64)
        # Clamp so single-row / single-column maps and exact edges still interpolate.
        inside = (
            (row >= -1e-6) & (row <= rows - 1 + 1e-6) & (col >= -1e-6) & (col <= cols - 1 + 1e-6)
        )
        r0 = np.clip(r0, 0, max(rows - 2, 0))
        c0 = np.clip(c0, 0, max(cols - 2, 0))
        r1, c1 = np.minimum(r0 + 1, rows - 1), np.minimum(c0 + 1, cols - 1)
        fr = np.clip(row - r0, 0, 1).astype(np.float32)
        fc = np.clip(col - c0, 0, 1).astype(np.float32)
        h = self.heights
        top = h[r0, c0] * (1 - fc) + h[r0, c1] * fc
        bottom = h[r1, c0] * (1 - fc) + h[r1, c1] * fc
        value = top * (1 - fr) + bottom * fr
        return np.where(inside, value, np.nan).astype(np.float32)

    def rot90(self, quarter_turns: int = 1) -> ElevationMap:
        """The terrain turned ``quarter_turns`` x 90 deg counter-clockwise about the map centre.

        Direction k of the original corresponds to direction :func:`rotate_direction`(k, q) here.
        """
        q = quarter_turns % 4
        return self.replace(heights=np.rot90(self.heights, -q), origin=self._rotated_origin(q))

    def mirror_y(self) -> ElevationMap:
        """The terrain mirrored across the map's horizontal centre line (y -> -y, a row flip).

        Direction k of the original corresponds to direction :func:`mirror_direction`(k) here.
        """
        return self.replace(heights=self.heights[::-1])

    def describe(self) -> str:
        """One line for logs: size, resolution, height range, unknown fraction."""
        valid = self.valid
        rows, cols = self.shape
        width, height = self.size_m
        if valid.any():
            lo, hi = np.nanmin(self.heights), np.nanmax(self.heights)
            span = f"heights {lo:.3f}..{hi:.3f} m"
        else:
            span = "no known heights"
        unknown = 100 * (1 - valid.mean())
        infinite = f" ({self.infinite_cells} of them +-inf)" if self.infinite_cells else ""
        return (
            f"{cols} x {rows} cells at {self.resolution:g} m ({width:.2f} x {height:.2f} m), "
            f"{span}, {unknown:.1f} % unknown{infinite}"
        )


@dataclass(frozen=True, eq=False)
class MTrMap(_Grid):
    """A multi-directional traversability map.

    Attributes:
        trav: (8, H, W) float32 probability that direction k (heading k*pi/4) is traversable;
            NaN where unknown (unknown input or outside the receptive field).
        resolution, origin, frame_id: as :class:`ElevationMap`.
        model_id: identifier of the model that produced it ("" if none).
        observed: optional (8, H, W) float32, the observed share of the robot's footprint at
            each cell and heading (the terrain that decides trav there; README, "Unknown
            policy"); None for maps made without it.
    """

    trav: np.ndarray = field(default=None, kw_only=True)  # type: ignore[assignment]
    model_id: str = field(default="", kw_only=True)
    observed: np.ndarray | None = field(default=None, kw_only=True)

    def __post_init__(self) -> None:
        trav = np.asarray(self.trav, dtype=np.float32)
        if trav.ndim != 3 or trav.shape[0] != NUM_DIRECTIONS:
            raise MtrmapError(f"an MTrMap needs trav of shape (8, H, W), got {trav.shape}")
        object.__setattr__(self, "trav", np.ascontiguousarray(trav))
        if self.observed is not None:
            observed = np.asarray(self.observed, dtype=np.float32)
            if observed.shape != trav.shape:
                raise MtrmapError(
                    f"an MTrMap's observed layer must have trav's shape {trav.shape}, got "
                    f"{observed.shape}"
                )
            object.__setattr__(self, "observed", np.ascontiguousarray(observed))
        object.__setattr__(self, "resolution", _check_resolution(self.resolution))
        object.__setattr__(self, "origin", tuple(float(v) for v in self.origin))

    @property
    def shape(self) -> tuple[int, int]:
        return self.trav.shape[1:]  # type: ignore[return-value]

    def channel(self, name: str) -> np.ndarray:
        """The (H, W) layer ``trav_k{k}`` by name."""
        if name not in DIRECTION_NAMES:
            raise MtrmapError(f"unknown MTrMap channel {name!r}; channels are {DIRECTION_NAMES}")
        return self.trav[DIRECTION_NAMES.index(name)]

    def rot90(self, quarter_turns: int = 1) -> MTrMap:
        """The map turned CCW like :meth:`ElevationMap.rot90`, with channels re-indexed."""
        q = quarter_turns % 4
        turned = np.rot90(self.trav, -q, axes=(1, 2))
        order = [rotate_direction(k, -q) for k in range(NUM_DIRECTIONS)]
        return dataclasses.replace(self, trav=turned[order], origin=self._rotated_origin(q))

    def mirror_y(self) -> MTrMap:
        """The map mirrored across the x axis, with channel k moved to -k."""
        order = [mirror_direction(k) for k in range(NUM_DIRECTIONS)]
        return dataclasses.replace(self, trav=self.trav[order, ::-1])
