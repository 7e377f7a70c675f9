"""Patch extraction from tiles held in memory (docs/design.md §3), vectorised over samples.

- Uni-directional patch (teacher input): ``size x size`` cells (the teacher's ``patch_cells``,
  27 by default) at the map resolution in the robot's heading frame (u forward, v left, origin
  at the target cell centre), centred at u = -L/2 (``RobotSpec.uni_patch_centre_u_m``), v = 0,
  sampled bilinearly. Patch column j grows with u, row i with v, so the heading is always
  "+col" inside a patch.
- Multi-directional patch (student input): a plain ``size x size`` (45) crop of the map centred
  on the cell, rows = +y, cols = +x. No rotation, no interpolation.
- :func:`split_patches`: the uni-directional patches of a dataset split's labelled samples,
  optionally without the samples whose patch reaches terrain of some kinds (leave-kind-out).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from mtrmap.data.dataset import Dataset, cells_near_kinds
from mtrmap.errors import MtrmapError
from mtrmap.grid import ElevationMap
from mtrmap.robot import RobotSpec, uni_patch_reach

_CHUNK = 4096  # samples per vectorised block (bounds temporary memory)


def uni_offsets(size: int, resolution: float, centre_u_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(u, v) in metres of every patch cell centre: (size, size) each, [row=v, col=u]."""
    idx = (np.arange(size) - (size - 1) / 2) * resolution
    u = centre_u_m + idx[None, :]
    v = idx[:, None]
    return np.broadcast_to(u, (size, size)), np.broadcast_to(v, (size, size))


def uni_patches(
    emap: ElevationMap,
    x: np.ndarray,
    y: np.ndarray,
    heading_rad: np.ndarray,
    size: int,
    centre_u_m: float,
) -> np.ndarray:
    """(N, size, size) float32 heights (m) of the uni-directional patches of N samples.

    Args:
        x, y: target cell centres, map frame (m). heading_rad: travel heading of each sample.
        size: patch side, cells (the teacher's ``patch_cells``).
        centre_u_m: patch centre along the heading, metres
            (:attr:`~mtrmap.robot.RobotSpec.uni_patch_centre_u_m`, -L/2).
    Cells that fall off the map or next to unknown cells are NaN.
    """
    x, y, heading = (np.atleast_1d(np.asarray(a, np.float64)) for a in (x, y, heading_rad))
    u, v = uni_offsets(size, emap.resolution, centre_u_m)
    out = np.empty((x.size, size, size), np.float32)
    for s in range(0, x.size, _CHUNK):
        sl = slice(s, s + _CHUNK)
        c, sn = np.cos(heading[sl])[:, None, None], np.sin(heading[sl])[:, None, None]
        px = x[sl, None, None] + u * c - v * sn
        py = y[sl, None, None] + u * sn + v * c
        out[sl] = emap.sample_bilinear(px, py)
    return out


def multi_patches(
    emap: ElevationMap, rows: np.ndarray, cols: np.ndarray, size: int = 45
) -> np.ndarray:
    """(N, size, size) float32 plain crops centred on cells (rows, cols); NaN off the map."""
    if size % 2 == 0:
        raise MtrmapError(f"multi-directional patch size must be odd, got {size}")
    half = size // 2
    padded = np.pad(emap.heights, half, constant_values=np.nan)
    rows, cols = np.atleast_1d(rows).astype(np.int64), np.atleast_1d(cols).astype(np.int64)
    idx = np.arange(size)
    return padded[(rows[:, None] + idx)[:, :, None], (cols[:, None] + idx)[:, None, :]]


def split_patches(
    ds: Dataset,
    split: str,
    size: int,
    robot: RobotSpec,
    limit: int = 0,
    exclude_kinds: tuple[str, ...] = (),
):
    """(patches (N, size, size) float32, traversable (N,) bool, columns) of a split's
    valid samples (at most ``limit`` of them, drawn with seed 0; 0 = all), leaving out those
    whose patch may reach a cell of a kind in ``exclude_kinds`` (:func:`near_kinds`)."""
    s = ds.samples(split)
    valid = s["label"] >= 0
    if exclude_kinds:
        valid &= ~near_kinds(ds, s, exclude_kinds, uni_patch_reach_m(size, ds, robot))
    keep = np.nonzero(valid)[0]
    if limit and keep.size > limit:
        keep = np.sort(np.random.default_rng(0).choice(keep, limit, replace=False))
    cols = {k: v[keep] for k, v in s.items()}
    patches = sample_uni_patches(cols, lambda t: ds.tile(t)[0], size, robot)
    return patches, cols["label"] == 1, cols


def uni_patch_reach_m(size: int, ds: Dataset, robot: RobotSpec) -> float:
    """Farthest distance (m) from a sample's cell centre that its uni-directional patch reaches,
    at any heading: the patch centre's offset plus its half diagonal."""
    return uni_patch_reach(robot, size, ds.tile(0)[0].resolution)


def near_kinds(
    ds: Dataset, cols: dict[str, np.ndarray], kinds: tuple[str, ...], reach_m: float
) -> np.ndarray:
    """(N,) bool: the sample's cell is within ``reach_m`` of a cell whose terrain kind is in
    ``kinds`` (per-cell ``kind_map`` of its tile; the cell's own kind counts). Leave-kind-out
    training drops these, so no patch it learns from shows any of the held-out terrain."""
    out = np.zeros(len(cols["tile_index"]), bool)
    for tile in np.unique(cols["tile_index"]).tolist():
        emap, kind_map, names = ds.tile(tile)
        near = cells_near_kinds(kind_map, names, kinds, reach_m, emap.resolution)
        sel = cols["tile_index"] == tile
        out[sel] = near[cols["row"][sel], cols["col"][sel]]
    return out


def sample_uni_patches(
    cols: dict[str, np.ndarray],
    tile_map: Callable[[int], ElevationMap],
    size: int,
    robot: RobotSpec,
) -> np.ndarray:
    """(N, size, size) uni-directional patches of samples (columns ``tile_index``, ``x``,
    ``y``, ``heading_rad``), cut from ``tile_map(tile index)``; NaN where unknown or off it."""
    patches = np.empty((len(cols["tile_index"]), size, size), np.float32)
    for tile in np.unique(cols["tile_index"]):
        sel = cols["tile_index"] == tile
        patches[sel] = uni_patches(
            tile_map(int(tile)),
            cols["x"][sel],
            cols["y"][sel],
            cols["heading_rad"][sel],
            size,
            robot.uni_patch_centre_u_m,
        )
    return patches
