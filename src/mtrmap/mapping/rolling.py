"""Incremental MTrMaps for a rolling elevation map (a robot's map that moves with it).

Between two frames of a robot-centric map most of the terrain is the same: the window has
moved by a few cells, and the sensor has re-observed part of it. ``RollingMTrMapper``
recomputes only the output cells whose 45 x 45 receptive field holds an input cell that
changed by more than ``tolerance_m`` (or became known or unknown, or entered the window):

1. the previous frame's input and network output are shifted into the new window (the
   origins must differ by whole cells; anything else starts afresh);
2. changed input cells are dilated by the 22-cell half receptive field into dirty outputs;
3. dirty outputs are grouped into ``block`` x ``block`` tiles, runs of dirty tiles along a
   row are computed in one call on their window plus the 22-cell margin, and copied in.

Because the student has no padding, an output computed on a window equals the one computed
on the whole map (to float rounding), so with ``tolerance_m = 0`` the result is the full
recompute's; a tolerance trades exactness for speed where re-observation only adds noise.
The unknown policy is applied afresh every frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from mtrmap.grid import ElevationMap
from mtrmap.mapping.mtrmapper import HALF, MapResult, MTrMapper, fill_small_holes


@dataclass(frozen=True)
class UpdateStats:
    """What one update recomputed: share of output cells and number of network calls."""

    recomputed_fraction: float
    calls: int
    full: bool


class RollingMTrMapper:
    """Keeps the last frame; ``update(emap)`` returns its MTrMap, recomputing only what changed.

    Args:
        mapper: the MTrMapper that runs the network (any backend).
        tolerance_m: a known height that moved by at most this much counts as unchanged.
        block: side of the output tiles dirty cells are grouped into (cells).
        fill_holes_cells: as in ``MTrMapper.map``.
    """

    def __init__(
        self,
        mapper: MTrMapper,
        tolerance_m: float = 0.005,
        block: int = 32,
        fill_holes_cells: int = 0,
    ):
        self.mapper, self.tolerance_m, self.block = mapper, float(tolerance_m), int(block)
        self.fill_holes_cells = fill_holes_cells
        self._last: tuple[ElevationMap, np.ndarray, np.ndarray] | None = None  # map, input, raw
        self.stats = UpdateStats(1.0, 0, True)

    def reset(self) -> None:
        self._last = None

    def update(self, emap: ElevationMap) -> MapResult:
        """The MTrMap of ``emap`` (a frame of the rolling map); see the module docstring."""
        self.mapper.check(emap)
        heights, filled = fill_small_holes(emap.heights, self.fill_holes_cells)
        unknown = np.isnan(heights)
        shifted = self._shifted_last(emap)
        if shifted is None:
            raw = self.mapper.raw(heights)
            self.stats = UpdateStats(1.0, 1, True)
        else:
            old_heights, raw = shifted
            # outputs that changed inputs reach, and those the last frame did not have
            dirty = _dirty_outputs(old_heights, heights, self.tolerance_m) | np.isnan(raw[0])
            self.stats = self._recompute(raw, heights, unknown, dirty)
        self._last = (emap, heights, raw)
        return self.mapper.result(emap, raw, unknown, filled)

    def _shifted_last(self, emap: ElevationMap):
        """The last frame's input heights and raw output in ``emap``'s grid (NaN where the
        window is new), or None if there is no last frame on a compatible grid."""
        if self._last is None:
            return None
        last, heights, raw = self._last
        res = emap.resolution
        offset = (np.asarray(emap.origin) - np.asarray(last.origin)) / res  # (dx, dy) cells
        if last.resolution != res or np.abs(offset - np.round(offset)).max() > 1e-6:
            return None
        dc, dr = (int(v) for v in np.round(offset))
        raw = _shift(raw, dr, dc)
        edge = np.ones(emap.shape, bool)
        edge[HALF:-HALF, HALF:-HALF] = False
        raw[:, edge] = np.nan  # outputs the new window's edge cannot have
        return _shift(heights, dr, dc), raw

    def _recompute(self, raw, heights, unknown, dirty) -> UpdateStats:
        """Recompute the dirty outputs of ``raw`` (8, H, W) in place."""
        rows, cols = heights.shape
        h_in = np.where(unknown, np.nanmedian(heights) if unknown.any() else 0.0, heights)
        b = self.block
        out_r, out_c = rows - 2 * HALF, cols - 2 * HALF
        tiles = _tile_any(dirty[HALF : rows - HALF, HALF : cols - HALF], b)
        calls = 0
        for tr in range(tiles.shape[0]):
            for c0, c1 in _runs(tiles[tr]):
                r0, r1 = tr * b, min((tr + 1) * b, out_r)
                q0, q1 = c0 * b, min(c1 * b, out_c)
                window = h_in[r0 : r1 + 2 * HALF, q0 : q1 + 2 * HALF]
                raw[:, HALF + r0 : HALF + r1, HALF + q0 : HALF + q1] = self.mapper.probabilities(
                    window
                )
                calls += 1
        share = float(tiles.sum() * b * b) / max(out_r * out_c, 1)
        return UpdateStats(min(share, 1.0), calls, False)


def _shift(a: np.ndarray, dr: int, dc: int) -> np.ndarray:
    """``a`` (..., H, W) seen from a grid whose origin is (dc, dr) cells further: new[i, j] =
    old[i + dr, j + dc], NaN where the old grid has no cell."""
    out = np.full_like(a, np.nan)
    rows, cols = a.shape[-2:]
    src_r = slice(max(dr, 0), rows + min(dr, 0))
    src_c = slice(max(dc, 0), cols + min(dc, 0))
    dst_r = slice(max(-dr, 0), rows + min(-dr, 0))
    dst_c = slice(max(-dc, 0), cols + min(-dc, 0))
    if src_r.start < src_r.stop and src_c.start < src_c.stop:
        out[..., dst_r, dst_c] = a[..., src_r, src_c]
    return out


def _dirty_outputs(old: np.ndarray, new: np.ndarray, tolerance_m: float) -> np.ndarray:
    """(H, W) bool: cells whose receptive field holds an input cell that changed (moved more
    than the tolerance, became known or unknown, or is new to the window)."""
    both = np.isfinite(old) & np.isfinite(new)
    changed = np.isfinite(old) != np.isfinite(new)
    changed |= both & (np.abs(np.where(both, new - old, 0.0)) > tolerance_m)
    return ndimage.maximum_filter(changed, size=2 * HALF + 1, mode="constant", cval=False)


def _tile_any(mask: np.ndarray, b: int) -> np.ndarray:
    """(ceil(H / b), ceil(W / b)) bool: tiles of ``mask`` holding any True."""
    rows, cols = mask.shape
    padded = np.zeros((-(-rows // b) * b, -(-cols // b) * b), bool)
    padded[:rows, :cols] = mask
    return padded.reshape(padded.shape[0] // b, b, padded.shape[1] // b, b).any(axis=(1, 3))


def _runs(row: np.ndarray) -> list[tuple[int, int]]:
    """[(start, stop)] of the runs of True in a 1-D bool array."""
    edges = np.diff(np.concatenate([[0], row.astype(np.int8), [0]]))
    return list(zip(np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0], strict=True))
