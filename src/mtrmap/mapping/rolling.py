"""Incremental MTrMaps for a rolling elevation map (a robot's map that moves with it).

Between two frames of a robot-centric map most of the terrain is the same: the window has
moved by a few cells, and the sensor has re-observed part of it. ``RollingMTrMapper``
recomputes only the output cells whose 45 x 45 receptive field holds an input cell that
changed by more than ``tolerance_m`` (or became known or unknown, or entered the window):

1. the previous frame's input and network output are shifted into the new window (same
   shape and resolution, origins a whole number of cells apart; anything else starts afresh);
2. changed input cells are dilated by the 22-cell half receptive field into dirty outputs;
   outputs the unknown policy hides this frame are skipped (an output becomes visible only
   when an unknown cell in its receptive field becomes known, which is a change);
3. dirty outputs are grouped into ``block`` x ``block`` tiles, the dirty tiles into
   rectangles (runs along a row, stacked while the rows below repeat them), and each
   rectangle is computed in one call on its window plus the 22-cell margin and copied in
   (the whole map in one call when that costs less, margins and call overheads counted).

Because the student has no padding, an output computed on a window equals the one computed
on the whole map (to float rounding), so with ``tolerance_m = 0`` the result is the full
recompute's; a tolerance trades exactness for speed where re-observation only adds noise.
The unknown policy is applied afresh every frame. A cell's reference height moves only when it
counts as changed, while recomputed windows read the current heights, so what the network saw
of a cell is within 2 x ``tolerance_m`` of its current height.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from mtrmap.errors import MtrmapError
from mtrmap.grid import ElevationMap
from mtrmap.mapping.mtrmapper import (
    MapResult,
    MTrMapper,
    fill_small_holes,
    fill_unknown,
    receptive_field_unknown,
)

# A network call costs its input area (output plus the 44-cell margin) plus a fixed overhead
# of about a 64 x 64-cell call; rectangles are grown to multiples of QUANTUM cells so that
# their shapes repeat from frame to frame (PyTorch's oneDNN and ONNX Runtime prepare kernels
# per input shape). When the rectangles would cost more than FULL_COST of one call on the
# whole map, the whole map is recomputed instead.
CALL_OVERHEAD_CELLS = 64 * 64
QUANTUM = 32
FULL_COST = 0.8


@dataclass(frozen=True)
class UpdateStats:
    """What one update recomputed: share of output cells and number of network calls; and why:
    the shares of input cells that moved past the tolerance (or became unknown) and that
    became known or entered the window (NaN on a first frame)."""

    recomputed_fraction: float
    calls: int
    full: bool
    changed_fraction: float = float("nan")
    new_fraction: float = float("nan")


# a fused height that moved by at most this (m) counts as unchanged: `mtrmap navigate`'s
# setting, below the fusion's noise once a cell has a few returns (benchmarks/rolling_map.py
# measures what it costs against the full map)
TOLERANCE_M = 0.005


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
        tolerance_m: float = TOLERANCE_M,
        block: int = 16,
        fill_holes_cells: int = 0,
    ):
        if block < 1 or tolerance_m < 0:
            raise MtrmapError(
                f"RollingMTrMapper needs block >= 1 cell and tolerance_m >= 0, got block "
                f"{block}, tolerance_m {tolerance_m}"
            )
        self.mapper, self.tolerance_m, self.block = mapper, float(tolerance_m), int(block)
        self.fill_holes_cells = fill_holes_cells
        self._last: tuple[ElevationMap, np.ndarray, np.ndarray] | None = None  # map, ref, raw
        self.stats = UpdateStats(1.0, 0, True)

    def reset(self) -> None:
        self._last = None

    def update(self, emap: ElevationMap) -> MapResult:
        """The MTrMap of ``emap`` (a frame of the rolling map); see the module docstring."""
        self.mapper.check(emap)
        heights, filled = fill_small_holes(emap.heights, self.fill_holes_cells)
        unknown = np.isnan(heights)
        shifted = self._shifted_last(emap)
        # a mask-input student's policy (the footprint's observed share) hides nothing here
        hidden = (
            np.zeros_like(unknown)
            if self.mapper.mask_input
            else receptive_field_unknown(unknown, self.mapper.receptive_field)
        )
        if shifted is None:
            raw = self.mapper._raw(heights)
            self.stats = UpdateStats(1.0, 1, True)
            heights_ref = heights.copy()  # never the caller's buffer, which it may reuse
        else:
            reference, raw = shifted
            changed = _changed(reference, heights, self.tolerance_m)
            new = np.isfinite(heights) & ~np.isfinite(reference)
            heights_ref = np.where(changed, heights, reference)
            # outputs that changed inputs reach or the last frame did not have, except those
            # the unknown policy hides anyway (they become visible only through a change)
            size = self.mapper.receptive_field
            reach = ndimage.maximum_filter(changed, size=size, mode="constant")
            dirty = (reach | np.isnan(raw[0])) & ~hidden
            self.stats = dataclasses.replace(
                self._recompute(raw, heights, unknown, dirty),
                changed_fraction=float((changed & ~new).mean()),
                new_fraction=float(new.mean()),
            )
        self._last = (emap, heights_ref, raw)
        return self.mapper._result(emap, raw, unknown, filled, hidden)

    def _shifted_last(self, emap: ElevationMap):
        """The last frame's input heights and raw output in ``emap``'s grid (NaN where the
        window is new), or None if there is no last frame on a compatible grid."""
        if self._last is None:
            return None
        last, heights, raw = self._last
        res = emap.resolution
        offset = (np.asarray(emap.origin) - np.asarray(last.origin)) / res  # (dx, dy) cells
        whole_cells = np.abs(offset - np.round(offset)).max() <= 1e-6
        if last.resolution != res or last.shape != emap.shape or not whole_cells:
            return None
        dc, dr = (int(v) for v in np.round(offset))
        raw = _shift(raw, dr, dc)
        if not self.mapper.mask_input:  # a mask-input student maps the edge as well
            edge, h = np.ones(emap.shape, bool), self.mapper.half
            edge[h:-h, h:-h] = False
            raw[:, edge] = np.nan  # outputs the new window's edge cannot have
        return _shift(heights, dr, dc), raw

    def _recompute(self, raw, heights, unknown, dirty) -> UpdateStats:
        """Recompute the dirty outputs of ``raw`` (8, H, W) in place: one network call per
        rectangle of dirty tiles (:func:`_boxes`, grown to multiples of ``QUANTUM``), or one
        for the whole map when that is cheaper (``FULL_COST``)."""
        rows, cols = heights.shape
        half = self.mapper.half
        if self.mapper.mask_input:  # outputs everywhere, from the map padded with unknown cells
            lo, out_r, out_c = 0, rows, cols
        else:  # outputs inside the 22-cell edge, from the map with unknown heights filled
            lo, out_r, out_c = half, rows - 2 * half, cols - 2 * half
        b = self.block
        tiles = _tile_any(dirty[lo : lo + out_r, lo : lo + out_c], b)
        cells = [
            (_quantised(r.start * b, r.stop * b, out_r), _quantised(c.start * b, c.stop * b, out_c))
            for r, c in _boxes(tiles)
        ]
        whole = _cost(slice(0, out_r), slice(0, out_c), half)
        if sum(_cost(r, c, half) for r, c in cells) > FULL_COST * whole:
            raw[:] = self.mapper._raw(heights)
            return UpdateStats(1.0, 1, True)
        if not cells:
            return UpdateStats(0.0, 0, False)
        if self.mapper.mask_input:
            h_in = np.pad(heights.astype(np.float32), half, constant_values=np.nan)
        else:
            h_in = fill_unknown(heights)
        done = np.zeros((out_r, out_c), bool)
        for r, c in cells:
            window = h_in[r.start : r.stop + 2 * half, c.start : c.stop + 2 * half]
            raw[:, lo + r.start : lo + r.stop, lo + c.start : lo + c.stop] = (
                self.mapper.probabilities(window)
            )
            done[r, c] = True
        return UpdateStats(float(done.mean()), len(cells), False)


def _quantised(start: int, stop: int, size: int) -> slice:
    """[start, stop) grown to a multiple of QUANTUM cells, kept inside [0, size)."""
    length = min(-(-(min(stop, size) - start) // QUANTUM) * QUANTUM, size)
    start = min(start, size - length)
    return slice(start, start + length)


def _cost(rows: slice, cols: slice, half: int) -> int:
    """Cost of one network call on an output rectangle: its input area (``half`` cells more
    on every side) plus the overhead."""
    h, w = rows.stop - rows.start + 2 * half, cols.stop - cols.start + 2 * half
    return h * w + CALL_OVERHEAD_CELLS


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


def _changed(reference: np.ndarray, new: np.ndarray, tolerance_m: float) -> np.ndarray:
    """(H, W) bool: input cells that moved more than the tolerance from the height they had
    when last counted as changed (so slow drift adds up), became known or unknown, or are
    new to the window (NaN reference)."""
    both = np.isfinite(reference) & np.isfinite(new)
    changed = np.isfinite(reference) != np.isfinite(new)
    return changed | (both & (np.abs(np.where(both, new - reference, 0.0)) > tolerance_m))


def _tile_any(mask: np.ndarray, b: int) -> np.ndarray:
    """(ceil(H / b), ceil(W / b)) bool: tiles of ``mask`` holding any True."""
    rows, cols = mask.shape
    padded = np.zeros((-(-rows // b) * b, -(-cols // b) * b), bool)
    padded[:rows, :cols] = mask
    return padded.reshape(padded.shape[0] // b, b, padded.shape[1] // b, b).any(axis=(1, 3))


def _boxes(tiles: np.ndarray) -> list[tuple[slice, slice]]:
    """Rectangles (row slice, col slice) of tiles covering every True of ``tiles``: the runs
    of each row, a run extended downwards while the next row has the same run."""
    done, open_boxes = [], {}  # open: (c0, c1) -> first row
    for r, row in enumerate(tiles):
        edges = np.diff(np.concatenate([[0], row.astype(np.int8), [0]]))
        runs = set(zip(np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0], strict=True))
        for run in set(open_boxes) - runs:
            done.append((slice(open_boxes.pop(run), r), slice(*run)))
        for run in runs - set(open_boxes):
            open_boxes[run] = r
    done += [(slice(r0, len(tiles)), slice(*run)) for run, r0 in open_boxes.items()]
    return done
