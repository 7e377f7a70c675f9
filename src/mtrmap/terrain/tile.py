"""The tile composer: a square tile filled with a mix of terrain types (docs/design.md §4).

The tile is split into ``blocks x blocks`` square blocks; each block gets one terrain type,
drawn from ``kinds``, and its own random base level. Neighbouring blocks are cross-faded over
``blend_m`` so block seams are slopes, not artificial cliffs. A per-cell ``kind_map`` records
which type dominates each cell, for per-terrain-type statistics downstream.
"""

from __future__ import annotations

import json
import math
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mtrmap.config import from_dict, require, to_dict
from mtrmap.errors import MtrmapError
from mtrmap.fsutil import save_npz
from mtrmap.grid import ElevationMap
from mtrmap.terrain.registry import GENERATORS, check_generator_config, get_generator

TILE_FORMAT = "mtrmap.tile/1"

# Memory generate_tile needs, per cell. The whole-tile arrays: total and weight (float64, 8 + 8),
# best (float32, 4), kind_map (uint8, 1), then total / weight and its clip (float64, 8 + 8) and
# the float32 heights (4): 41 bytes. Each block's generator works on its block plus blend
# margins; the hungriest (dunes) peaks near 100 bytes per block cell (measured with tracemalloc).
TILE_BYTES_PER_CELL = 41
BLOCK_BYTES_PER_CELL = 160
# Errors numpy and zipfile raise for a truncated or damaged .npz.
UNREADABLE_NPZ = (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile)


def kind_weight_table(
    weights: dict, kind_names: tuple[str, ...], name: str, known_as: str
) -> list[float]:
    """Weight of each of ``kind_names`` (1 for types ``weights`` does not name).

    Shared by the terrain mix (``TileConfig.kind_weights``) and the distillation crops
    (``StudentConfig.crop_kind_weights``). Raises MtrmapError, naming the option ``name``, when
    ``weights`` names a type outside ``kind_names`` (the message says they are not
    ``known_as``), holds anything but finite numbers >= 0, or makes every type weigh 0.
    """
    unused = set(weights) - set(kind_names)
    if unused:
        raise MtrmapError(f"{name} names {sorted(unused)}, which are not {known_as}")
    bad = {
        k: w
        for k, w in weights.items()
        if isinstance(w, bool) or not isinstance(w, int | float) or not 0 <= w < float("inf")
    }
    table = [] if bad else [float(weights.get(kind, 1.0)) for kind in kind_names]
    if not sum(table):
        raise MtrmapError(f"{name} must be numbers >= 0, not all zero; got {weights}")
    return table


@dataclass(frozen=True)
class TileConfig:
    """How tiles are composed.

    Attributes:
        size_m: side of the square tile, metres (paper: 21).
        resolution_m: cell size, metres (paper: 0.04).
        blocks: the tile is ``blocks x blocks`` blocks, each one terrain type.
        blend_m: width of the cross-fade between neighbouring blocks, metres.
        max_height_m: heights are clipped to [0, max_height_m] (paper: 2).
        base_jitter_m: each block's base level is drawn from [0, base_jitter_m].
        kinds: terrain types to draw from (names in the registry); empty = all.
        kind_weights: relative probability of drawing each type for a block, e.g.
            {"narrow_path": 2.0}; types not named weigh 1. Empty = all equally likely.
        generator_overrides: per-type config overrides, e.g. {"stairs": {"riser_m": [0.1, 0.2]}}.
    """

    size_m: float = 21.0
    resolution_m: float = 0.04
    blocks: int = 3
    blend_m: float = 0.8
    max_height_m: float = 2.0
    base_jitter_m: float = 0.3
    kinds: tuple[str, ...] = ()
    kind_weights: dict = field(default_factory=dict)
    generator_overrides: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        require(
            self,
            size_m="(0, inf)",
            resolution_m="(0, inf)",
            blocks="[1, inf)",
            blend_m="[0, inf)",
            max_height_m="(0, inf)",
            base_jitter_m="[0, inf)",
        )
        if self.size_m / self.resolution_m < 8:
            raise MtrmapError(f"a {self.size_m} m tile at {self.resolution_m} m is too small")
        for name in (*self.kinds, *self.kind_weights):
            get_generator(name)
        for name in self.generator_overrides:  # built now, so a bad override fails before work
            self.generator_config(name)
        kind_weight_table(self.kind_weights, self.kind_names, "kind_weights", "in kinds")

    @property
    def cells(self) -> int:
        """Cells per side."""
        return int(round(self.size_m / self.resolution_m))

    @property
    def kind_names(self) -> tuple[str, ...]:
        return self.kinds or tuple(GENERATORS)

    @property
    def kind_probabilities(self) -> list[float]:
        """Probability of each of ``kind_names`` being drawn for a block."""
        w = kind_weight_table(self.kind_weights, self.kind_names, "kind_weights", "in kinds")
        return [x / sum(w) for x in w]

    @property
    def memory_bytes(self) -> int:
        """Peak memory :func:`generate_tile` needs for one tile of this config, bytes."""
        block = math.ceil(self.cells / self.blocks) + 2 * int(
            round(self.blend_m / self.resolution_m / 2)
        )
        return TILE_BYTES_PER_CELL * self.cells**2 + BLOCK_BYTES_PER_CELL * block**2

    def draw_kind(self, rng: np.random.Generator) -> int:
        """Index into ``kind_names`` of one block's terrain type."""
        if not self.kind_weights:  # the uniform draw, kept so unweighted tiles stay identical
            return int(rng.integers(len(self.kind_names)))
        return int(rng.choice(len(self.kind_names), p=self.kind_probabilities))

    def generator_config(self, name: str):
        """The typed config of generator ``name`` with this tile's overrides applied."""
        gen = get_generator(name)
        where = f"generator_overrides.{name}"
        cfg = from_dict(gen.config_cls, self.generator_overrides.get(name, {}), where=where)
        check_generator_config(cfg, where)
        return cfg


@dataclass(frozen=True, eq=False)
class TerrainTile:
    """A generated tile: its elevation map plus where each terrain type lies.

    Attributes:
        elevation: the heights, resolution and origin.
        kind_names: the terrain type names ``kind_map`` indexes into.
        kind_map: (H, W) uint8, index of the dominant terrain type of each cell.
        config: the TileConfig that made it; seed and index: where its randomness came from.
    """

    elevation: ElevationMap
    kind_names: tuple[str, ...]
    kind_map: np.ndarray
    config: TileConfig
    seed: int
    index: int

    def kind_at(self, rows, cols) -> np.ndarray:
        """Terrain type names of cells (rows, cols)."""
        return np.asarray(self.kind_names)[self.kind_map[rows, cols]]


def tile_rng(seed: int, index: int) -> np.random.Generator:
    """The random stream of tile ``index`` under root ``seed``, independent of the tile count."""
    return np.random.default_rng(np.random.SeedSequence(entropy=seed, spawn_key=(index,)))


def _blend_weight(n: int, margin: int) -> np.ndarray:
    """1-D weight over a block extended by ``margin`` cells each side: a trapezoid that rises
    from 0 to 1 over the first ``2 * margin`` cells, so two neighbours' weights sum to 1."""
    if margin == 0:
        return np.ones(n, np.float32)
    ramp = (np.arange(n) + 0.5) / (2 * margin)
    return np.clip(np.minimum(ramp, ramp[::-1]), 0, 1).astype(np.float32)


def generate_tile(cfg: TileConfig, seed: int, index: int = 0) -> TerrainTile:
    """Compose tile ``index`` of the set seeded ``seed``."""
    rng = tile_rng(seed, index)
    n, b, res = cfg.cells, cfg.blocks, cfg.resolution_m
    edges = np.linspace(0, n, b + 1).round().astype(int)
    margin = int(round(cfg.blend_m / res / 2))
    names = cfg.kind_names
    total = np.zeros((n, n), np.float64)
    weight = np.zeros((n, n), np.float64)
    best = np.zeros((n, n), np.float32)
    kind_map = np.zeros((n, n), np.uint8)
    for (r0, r1), (c0, c1), block_rng in _blocks(edges, rng):
        kind = cfg.draw_kind(block_rng)
        shape = (r1 - r0 + 2 * margin, c1 - c0 + 2 * margin)
        gen_cfg = cfg.generator_config(names[kind])
        h = get_generator(names[kind])(gen_cfg, block_rng, shape, res)
        h = h - h.min() + block_rng.uniform(0, cfg.base_jitter_m)
        w = np.outer(_blend_weight(shape[0], margin), _blend_weight(shape[1], margin))
        rows, cols, hr, hc = _clip_window(r0 - margin, c0 - margin, shape, n)
        total[rows, cols] += (w * h)[hr, hc]
        weight[rows, cols] += w[hr, hc]
        wins = w[hr, hc] > best[rows, cols]
        best[rows, cols] = np.where(wins, w[hr, hc], best[rows, cols])
        kind_map[rows, cols] = np.where(wins, kind, kind_map[rows, cols])
    heights = np.clip(total / weight, 0, cfg.max_height_m).astype(np.float32)
    elevation = ElevationMap.from_array(heights, res, origin=(0.0, 0.0))
    return TerrainTile(elevation, names, kind_map, cfg, seed, index)


def _blocks(edges: np.ndarray, rng: np.random.Generator):
    """((r0, r1), (c0, c1), rng) per block, each block with its own child random stream."""
    spans = list(zip(edges[:-1], edges[1:], strict=True))
    streams = rng.spawn(len(spans) ** 2)
    for i, rows in enumerate(spans):
        for j, cols in enumerate(spans):
            yield rows, cols, streams[i * len(spans) + j]


def _clip_window(r0: int, c0: int, shape: tuple[int, int], n: int):
    """Slices into the tile and into the block array for a block placed at (r0, c0)."""
    rs, cs = max(r0, 0), max(c0, 0)
    re, ce = min(r0 + shape[0], n), min(c0 + shape[1], n)
    return slice(rs, re), slice(cs, ce), slice(rs - r0, re - r0), slice(cs - c0, ce - c0)


def save_tile(tile: TerrainTile, path: str | Path) -> None:
    """Write a tile as a self-describing, reproducible ``.npz`` (keys in the README)."""
    cfg = to_dict(tile.config)
    save_npz(
        path,
        {
            "format": np.array(TILE_FORMAT),
            "heights": tile.elevation.heights,
            "resolution": np.float64(tile.elevation.resolution),
            "origin": np.asarray(tile.elevation.origin, np.float64),
            "generator": np.array("tile"),
            "config": np.array(json.dumps(cfg, sort_keys=True)),
            "kind_names": np.array(tile.kind_names),
            "kind_map": tile.kind_map,
            "seed": np.int64(tile.seed),
            "index": np.int64(tile.index),
        },
    )


def load_tile(path: str | Path) -> TerrainTile:
    """Read a tile written by :func:`save_tile`; MtrmapError naming the file if it is damaged."""
    path = Path(path)
    if not path.is_file():
        raise MtrmapError(f"terrain tile {path} does not exist")
    try:
        return _read_tile(path)
    except UNREADABLE_NPZ as err:
        raise MtrmapError(
            f"terrain tile {path} is truncated or damaged ({err}); make it again "
            "(re-run the same mtrmap terrain command) or remove it"
        ) from None


def _read_tile(path: Path) -> TerrainTile:
    with np.load(path, allow_pickle=False) as data:
        if "kind_map" not in data or "config" not in data:
            raise MtrmapError(f"{path} is not an mtrmap terrain tile (no kind_map / config)")
        cfg = from_dict(TileConfig, json.loads(str(data["config"])), where=str(path))
        elevation = ElevationMap.from_array(
            data["heights"], float(data["resolution"]), tuple(data["origin"])
        )
        return TerrainTile(
            elevation,
            tuple(str(k) for k in data["kind_names"]),
            data["kind_map"],
            cfg,
            int(data["seed"]),
            int(data["index"]),
        )
