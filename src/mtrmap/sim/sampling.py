"""Which samples to simulate: tile splits and per-tile sample plans (docs/design.md §8).

Splits are by tile, never by sample. Train tiles get random target cells with continuous
random headings; val and test tiles get random cells at the 8 bin headings exactly, so teacher
and student are scored on identical samples. Every plan is a pure function of the seed and the
tile index, so the dataset does not depend on how many workers simulate it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mtrmap.errors import MtrmapError
from mtrmap.grid import HEADINGS_RAD, NUM_DIRECTIONS, ElevationMap

SPLITS = ("train", "val", "test")
_SPLIT_STREAM, _SAMPLE_STREAM = 0x5B117, 0x5A3B1E


@dataclass(frozen=True)
class PlanConfig:
    """How samples are drawn.

    Attributes:
        samples: total number of samples over all tiles.
        val_fraction, test_fraction: share of tiles held out (paper: ~15 % each).
        force_split: put every tile into this split ("train", "val" or "test"); "" = by fraction.
        edge_margin_m: target cells keep this distance from the tile edge, so the robot and the
            student's 45 x 45 patch stay on the map.
        shard_size: samples per shard file.
    """

    samples: int = 10_000
    val_fraction: float = 0.15
    test_fraction: float = 0.15
    force_split: str = ""
    edge_margin_m: float = 1.2
    shard_size: int = 250

    def __post_init__(self) -> None:
        if self.samples < 1:
            raise MtrmapError(f"--samples must be at least 1, got {self.samples}")
        if self.force_split and self.force_split not in SPLITS:
            raise MtrmapError(f"split must be one of {SPLITS}, got {self.force_split!r}")
        if not 0 <= self.val_fraction + self.test_fraction < 1:
            raise MtrmapError("val_fraction + test_fraction must be in [0, 1)")
        if self.shard_size < 1:
            raise MtrmapError("shard_size must be positive")


def assign_splits(n_tiles: int, cfg: PlanConfig, seed: int) -> list[str]:
    """The split of each tile: a seeded shuffle cut at the configured fractions."""
    if cfg.force_split:
        return [cfg.force_split] * n_tiles
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(_SPLIT_STREAM,)))
    order = rng.permutation(n_tiles)
    n_val = int(round(cfg.val_fraction * n_tiles))
    n_test = int(round(cfg.test_fraction * n_tiles))
    if n_tiles >= 3 and cfg.val_fraction > 0:
        n_val = max(n_val, 1)
    if n_tiles >= 3 and cfg.test_fraction > 0:
        n_test = max(n_test, 1)
    splits = ["train"] * n_tiles
    for i in order[:n_val]:
        splits[i] = "val"
    for i in order[n_val : n_val + n_test]:
        splits[i] = "test"
    return splits


def samples_per_tile(cfg: PlanConfig, n_tiles: int, split: str) -> int:
    """Samples planned for one tile: an equal share, a multiple of 8 for val / test tiles
    (every held-out cell is simulated at all 8 headings)."""
    share = max(1, math.ceil(cfg.samples / n_tiles))
    if split == "train":
        return share
    return max(NUM_DIRECTIONS, share // NUM_DIRECTIONS * NUM_DIRECTIONS)


def valid_cells(emap: ElevationMap, margin_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of cells at least ``margin_m`` from the edge whose heights are known."""
    m = int(math.ceil(margin_m / emap.resolution))
    rows, cols = emap.shape
    if rows <= 2 * m or cols <= 2 * m:
        raise MtrmapError(
            f"a {emap.size_m[0]:.1f} x {emap.size_m[1]:.1f} m tile has no cells {margin_m} m from "
            "its edge; use larger tiles or a smaller edge_margin_m"
        )
    inner = np.zeros(emap.shape, bool)
    inner[m : rows - m, m : cols - m] = True
    return np.nonzero(inner & emap.valid)


def tile_plan(
    emap: ElevationMap, split: str, count: int, seed: int, tile_index: int, margin_m: float
) -> dict:
    """Columns (row, col, x, y, heading_rad, direction) of a tile's ``count`` samples.

    ``direction`` is the bin index k for val/test samples and the nearest bin for train ones.
    """
    rng = np.random.default_rng(
        np.random.SeedSequence(seed, spawn_key=(_SAMPLE_STREAM, tile_index))
    )
    rows, cols = valid_cells(emap, margin_m)
    if split == "train":
        pick = rng.integers(0, rows.size, count)
        heading = rng.uniform(0.0, 2 * np.pi, count)
        direction = np.rint(heading / (np.pi / 4)).astype(np.int64) % NUM_DIRECTIONS
    else:
        if count % NUM_DIRECTIONS:
            raise MtrmapError(f"a {split} tile needs a multiple of 8 samples, got {count}")
        n_cells = count // NUM_DIRECTIONS
        pick = np.repeat(
            rng.choice(rows.size, n_cells, replace=n_cells > rows.size), NUM_DIRECTIONS
        )
        direction = np.tile(np.arange(NUM_DIRECTIONS), n_cells)
        heading = HEADINGS_RAD[direction]
    r, c = rows[pick], cols[pick]
    x, y = emap.cell_to_world(r, c)
    return {"row": r, "col": c, "x": x, "y": y, "heading_rad": heading, "direction": direction}
