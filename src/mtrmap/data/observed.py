"""The footprint unknown policy: how much of the terrain that decides a cell and heading was seen.

Direction k of a cell is decided by the area the robot's body sweeps while its front centre
crosses the cell's circumcircle (docs/design.md §3): in the heading frame (u forward, v left,
origin at the cell centre) u in [-r - L, r], v in [-W/2, W/2], with L and W the robot's length
and width.
Its *footprint* here is the set of map cells whose centres lie in that rectangle (22 x 17 cells
for the Hunter SE at 4 cm), and the *observed fraction* of a cell and heading is the share of
those cells with a known height (cells off the map count as unknown). An output is given where
that share reaches a threshold (default 0.5) and is NaN otherwise.

A whole map is processed in blocks with a halo of the footprint's reach (21 cells for the
Hunter SE, inside the student's 22-cell half receptive field) and gets the same fractions
(:func:`map_observed`).

Cost: one summed-area table for the 4 axis headings (their footprints are axis-aligned boxes)
and one on the 45-degree lattice for the 4 diagonal ones (there a footprint is a box in
(s, t) = (row + col, row - col), every other lattice point being a map cell), so 8 box sums per
cell whatever the robot's size. The sheared lattice is addressed with strided views of the
table, not gathers. Measured in README ("Unknown policy").
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numpy.lib.stride_tricks import as_strided

from mtrmap.errors import MtrmapError
from mtrmap.grid import HEADINGS_RAD, NUM_DIRECTIONS

DEFAULT_OBSERVED_THRESHOLD = 0.5
# The tables count modulo 2^16: a box sum is a difference of four entries, exact in modular
# arithmetic as long as the box holds fewer than 2^16 cells, and uint16 halves the memory the
# tables stream through (the cost of the policy is memory traffic, not arithmetic).
SAT_DTYPE = np.uint16


@functools.lru_cache(maxsize=32)
def footprint_offsets(
    resolution: float, length_m: float, width_m: float, k: int
) -> tuple[tuple[int, int], ...]:
    """The (drow, dcol) offsets of the cells in heading k's footprint (see the module docstring),
    by rasterising the swept rectangle: a cell belongs when its centre is inside."""
    r = resolution * math.sqrt(2) / 2
    u0, u1, v0, v1 = -r - length_m, r, -width_m / 2, width_m / 2
    reach = int(math.ceil(math.hypot(length_m + r, width_m / 2) / resolution)) + 1
    di, dj = np.mgrid[-reach : reach + 1, -reach : reach + 1]
    c, s = math.cos(HEADINGS_RAD[k]), math.sin(HEADINGS_RAD[k])
    dx, dy = dj * resolution, di * resolution
    u, v = dx * c + dy * s, -dx * s + dy * c
    eps = 1e-9 * resolution
    inside = (u >= u0 - eps) & (u <= u1 + eps) & (v >= v0 - eps) & (v <= v1 + eps)
    return tuple(zip(di[inside].tolist(), dj[inside].tolist(), strict=True))


@functools.lru_cache(maxsize=32)
def _boxes(resolution: float, length_m: float, width_m: float) -> tuple[tuple[int, ...], ...]:
    """Per heading (a0, a1, b0, b1, cells): the footprint as a box of (drow, dcol) for even k,
    of (s, t) = (drow + dcol, drow - dcol) for odd k, and its cell count. Checked against the
    rasterised footprint, so the box sums below are exact."""
    out = []
    for k in range(NUM_DIRECTIONS):
        cells = np.array(footprint_offsets(resolution, length_m, width_m, k))
        if not len(cells):
            raise MtrmapError(
                f"the robot's footprint ({length_m:g} x {width_m:g} m) holds no {resolution:g} m "
                "cell; check the robot spec"
            )
        a, b = (
            (cells[:, 0], cells[:, 1]) if k % 2 == 0 else (cells.sum(1), cells[:, 0] - cells[:, 1])
        )
        box = (int(a.min()), int(a.max()), int(b.min()), int(b.max()))
        full = (box[1] - box[0] + 1) * (box[3] - box[2] + 1)
        expected = full if k % 2 == 0 else _same_parity_points(*box)
        if len(cells) != expected:  # not a (lattice) box: would need another summation
            raise AssertionError(f"footprint {k} is not a box: {len(cells)} of {expected} cells")
        if len(cells) >= np.iinfo(SAT_DTYPE).max:
            raise MtrmapError(
                f"the robot's footprint holds {len(cells)} cells at {resolution:g} m, more than "
                "the observed-share tables count; use a coarser map"
            )
        out.append((*box, len(cells)))
    return tuple(out)


def _same_parity_points(a0: int, a1: int, b0: int, b1: int) -> int:
    """Points (a, b) of the box with a = b (mod 2): the (s, t) of integer (row, col)."""
    return sum(1 for a in range(a0, a1 + 1) for b in range(b0, b1 + 1) if (a - b) % 2 == 0)


@functools.lru_cache(maxsize=32)
def footprint_reach(resolution: float, length_m: float, width_m: float) -> int:
    """The largest |drow| or |dcol| of any heading's footprint, cells."""
    return max(
        max(abs(d) for cell in footprint_offsets(resolution, length_m, width_m, k) for d in cell)
        for k in range(NUM_DIRECTIONS)
    )


def observed_fraction(
    known: np.ndarray, resolution: float, length_m: float, width_m: float
) -> np.ndarray:
    """(8, H, W) float32 share of each cell's footprint at heading k with a known height.

    Args:
        known: (H, W) bool, True where the height is observed.
        resolution: cell size, m; length_m, width_m: the robot's overall length and width, m.
    """
    known = np.asarray(known, bool)
    rows, cols = known.shape
    boxes = _boxes(float(resolution), float(length_m), float(width_m))
    m = footprint_reach(float(resolution), float(length_m), float(width_m))
    padded = np.pad(known, m).astype(SAT_DTYPE)  # off the map: unknown
    out = np.empty((NUM_DIRECTIONS, rows, cols), np.float32)
    axis_sat = _sat(padded)
    lattice_sat, lattice_width = _lattice_sat(padded)
    for k, (a0, a1, b0, b1, cells) in enumerate(boxes):
        if k % 2 == 0:
            total = _box_sum(axis_sat, m, a0, a1, b0, b1, rows, cols)
        else:
            total = _lattice_box_sum(
                lattice_sat, lattice_width, m, padded.shape[1], a0, a1, b0, b1, rows, cols
            )
        np.divide(total, np.float32(cells), out=out[k], dtype=np.float32)
    return out


def _sat(a: np.ndarray) -> np.ndarray:
    """Summed-area table with a leading zero row and column: S[i, j] = a[:i, :j].sum(), modulo
    2^16 (:data:`SAT_DTYPE`)."""
    s = np.zeros((a.shape[0] + 1, a.shape[1] + 1), SAT_DTYPE)
    np.cumsum(a, axis=1, out=s[1:, 1:])
    for i in range(2, s.shape[0]):  # down the rows: ~5x faster than numpy's cumsum on axis 0
        np.add(s[i], s[i - 1], out=s[i])
    return s


def _box_sum(s, m, r0, r1, c0, c1, rows, cols) -> np.ndarray:
    """(rows, cols) sums over rows [i + r0, i + r1] and cols [j + c0, j + c1] of the padded
    array (map cell (i, j) is padded cell (i + m, j + m))."""

    def at(dr, dc):
        return s[m + dr : m + dr + rows, m + dc : m + dc + cols]

    return at(r1 + 1, c1 + 1) - at(r0, c1 + 1) - at(r1 + 1, c0) + at(r0, c0)


def _lattice_sat(padded: np.ndarray) -> tuple[np.ndarray, int]:
    """The summed-area table of the padded array on the 45-degree lattice: cell (i, j) sits at
    (s, t) = (i + j, i - j + W - 1); returns the table (with a zero first row and column) and
    the lattice's side N."""
    h, w = padded.shape
    n = h + w - 1
    lattice = np.zeros((n, n), SAT_DTYPE)
    item = lattice.itemsize
    view = as_strided(lattice[0, w - 1 :], shape=(h, w), strides=((n + 1) * item, (n - 1) * item))
    view[...] = padded
    return _sat(lattice), n


def _lattice_box_sum(s, n, m, w, s0, s1, t0, t1, rows, cols) -> np.ndarray:
    """(rows, cols) sums over s in [s_c + s0, s_c + s1], t in [t_c + t0, t_c + t1] around each
    map cell's lattice point (s_c, t_c) = (i + j + 2m, i - j + W - 1), W the padded width."""
    item = s.itemsize
    side = n + 1  # the table's row length
    flat = s.ravel()

    def at(ds, dt):  # table[s_c + ds, t_c + dt] for every map cell, as a strided view
        start = (2 * m + ds) * side + (w - 1 + dt)
        return as_strided(
            flat[start:], shape=(rows, cols), strides=((side + 1) * item, (side - 1) * item)
        )

    return at(s1 + 1, t1 + 1) - at(s0, t1 + 1) - at(s1 + 1, t0) + at(s0, t0)


def map_observed(
    unobserved: np.ndarray, resolution: float, length_m: float, width_m: float, block: int = 1024
) -> np.ndarray:
    """(8, H, W) float32 :func:`observed_fraction` of a whole map, from its (H, W) cells
    without an observed height, in blocks of ``block`` cells a side with a halo of the
    footprint's reach (the same numbers as one pass, in bounded memory). A complete map is 1
    except within that reach of the edge, and the band depends only on the distance to the
    edges, so it is copied from a small complete map instead of computed over the whole map."""
    rows, cols = unobserved.shape
    reach = footprint_reach(resolution, length_m, width_m)
    if not unobserved.any() and min(rows, cols) > 2 * reach + 1:
        return _complete_map_observed(rows, cols, resolution, length_m, width_m)
    known = np.pad(~unobserved, reach)
    out = np.empty((NUM_DIRECTIONS, rows, cols), np.float32)
    for r0 in range(0, rows, block):
        r1 = min(r0 + block, rows)
        for c0 in range(0, cols, block):
            c1 = min(c0 + block, cols)
            frac = observed_fraction(
                known[r0 : r1 + 2 * reach, c0 : c1 + 2 * reach], resolution, length_m, width_m
            )
            out[:, r0:r1, c0:c1] = frac[:, reach : reach + r1 - r0, reach : reach + c1 - c0]
    return out


def _complete_map_observed(rows, cols, resolution, length_m, width_m) -> np.ndarray:
    """:func:`map_observed` of a (rows, cols) map without unknown cells (both > 2 reach + 1)."""
    band = footprint_reach(resolution, length_m, width_m)
    small = _small_complete_observed(resolution, length_m, width_m)  # (8, 2b + 1, 2b + 1)
    out = np.ones((NUM_DIRECTIONS, rows, cols), np.float32)
    if band == 0:
        return out
    out[:, :band, :] = small[:, :band, band : band + 1]
    out[:, -band:, :] = small[:, -band:, band : band + 1]
    out[:, :, :band] = small[:, band : band + 1, :band]
    out[:, :, -band:] = small[:, band : band + 1, -band:]
    for rs in (slice(None, band), slice(-band, None)):
        for cs in (slice(None, band), slice(-band, None)):
            out[:, rs, cs] = small[:, rs, cs]  # the corners
    return out


@functools.lru_cache(maxsize=8)
def _small_complete_observed(resolution: float, length_m: float, width_m: float) -> np.ndarray:
    """The observed fraction of a complete map of 2 reach + 1 cells a side: its centre cell is
    the only one whose footprint stays on the map."""
    side = 2 * footprint_reach(resolution, length_m, width_m) + 1
    frac = observed_fraction(np.ones((side, side), bool), resolution, length_m, width_m)
    frac.flags.writeable = False
    return frac
