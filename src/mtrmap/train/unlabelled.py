"""Terrain nobody simulated, labelled by the teacher alone (docs/design.md §7, step 2).

UMTraDistill's targets are the teacher's soft labels, and the teacher labels any elevation map:
distillation needs no rollout. :class:`UnlabelledConfig` adds ``ratio`` times as many tiles
as the dataset has training tiles, made only for the student:

- every registered terrain kind (less the held-out ones of leave-kind-out), or ``kinds``;
- a random stream of their own (``seed`` through its own spawn key, so they are never the
  dataset's tiles, whatever seed made those);
- blocks of other sizes: a tile is 1 to 4 blocks a side (``blocks``), where the dataset's are 3
  (a 21 m tile: blocks of 21, 10.5, 7 and 5.25 m), cross-faded as the dataset's are;
- their own lidar views, when the recipe trains on lidar maps.

They enter the student's training crops only. They have no samples, so no validation,
evaluation or calibration ever reads them. Layout, inside the student's run folder::

    unlabelled/tiles/blocks_B/tile_NNNNN.npz   the terrain (mtrmap terrain's format), per B
    unlabelled/lidar_views/                    their lidar views (keyed like the dataset's)
    unlabelled/soft_labels/                    the teacher's soft labels, chunked and keyed

Each part is resumable: a tile, view or chunk already there and intact is kept.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mtrmap.config import require, to_dict
from mtrmap.data.dataset import TileRecord
from mtrmap.errors import MtrmapError
from mtrmap.fsutil import keyed_cache
from mtrmap.grid import ElevationMap
from mtrmap.terrain.batch import write_tiles
from mtrmap.terrain.registry import GENERATORS, check_kind_names
from mtrmap.terrain.tile import TileConfig, load_tile

STREAM = 0x0E11AB  # spawn key of the unlabelled tiles and their crops: no dataset tile uses it
FOLDER = "unlabelled"


@dataclass(frozen=True)
class UnlabelledConfig:
    """Tiles never simulated that the student learns its teacher on (0 = none, the paper).

    Attributes:
        ratio: unlabelled tiles per training tile of the dataset (1 = as many again; the count
            is rounded, at least one tile when ratio > 0).
        seed: root of their random stream (through its own spawn key: any value gives tiles
            the dataset never held).
        blocks: block counts a side to draw the tiles' layouts from, tiles spread evenly over
            them (the dataset's tiles have ``terrain.tile.blocks``, 3 in every preset).
        kinds: terrain kinds to draw blocks from; empty = every registered kind, less
            ``student.exclude_kinds``.
        kind_weights: relative weight of a kind for a block (unlisted kinds weigh 1).
        generator_overrides: per-kind generator settings, as ``terrain.tile``'s.
    """

    ratio: float = 0.0
    seed: int = 0
    blocks: tuple[int, ...] = (1, 2, 3, 4)
    kinds: tuple[str, ...] = ()
    kind_weights: dict = field(default_factory=dict)
    generator_overrides: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        require(self, ratio="[0, inf)", seed="[0, inf)")
        check_kind_names(self.kinds, "student.unlabelled.kinds")
        check_kind_names(tuple(self.kind_weights), "student.unlabelled.kind_weights")
        check_kind_names(tuple(self.generator_overrides), "student.unlabelled.generator_overrides")
        if not self.blocks or any(int(b) != b or b < 1 for b in self.blocks):
            raise MtrmapError(
                f"student.unlabelled.blocks must be whole block counts >= 1, got {self.blocks}"
            )
        self.tile_configs(21.0, 0.04)  # a bad weight or generator override fails now, not later

    @property
    def enabled(self) -> bool:
        return self.ratio > 0

    def count(self, training_tiles: int) -> int:
        """Unlabelled tiles for a dataset of ``training_tiles`` training tiles."""
        return max(1, int(round(self.ratio * training_tiles))) if self.enabled else 0

    def kind_names(self, exclude: tuple[str, ...] = ()) -> tuple[str, ...]:
        """The kinds the tiles draw from; refuses a held-out kind named in ``kinds``."""
        shown = sorted(set(self.kinds) & set(exclude))
        if shown:
            raise MtrmapError(
                f"student.unlabelled.kinds names {shown}, which student.exclude_kinds holds out: "
                "the student would see the terrain it is scored on; drop them from either list"
            )
        names = tuple(k for k in (self.kinds or tuple(GENERATORS)) if k not in exclude)
        if not names:
            raise MtrmapError("student.unlabelled: every kind is held out; no terrain is left")
        return names

    def tile_configs(
        self, size_m: float, resolution_m: float, exclude: tuple[str, ...] = ()
    ) -> dict[int, TileConfig]:
        """{blocks a side: the TileConfig of those tiles} (the size and cell of the dataset's)."""
        names = self.kind_names(exclude)
        return {
            int(b): TileConfig(
                size_m=size_m,
                resolution_m=resolution_m,
                blocks=int(b),
                kinds=names,
                kind_weights={k: w for k, w in self.kind_weights.items() if k in names},
                generator_overrides={
                    k: v for k, v in self.generator_overrides.items() if k in names
                },
            )
            for b in self.blocks
        }


def group_seed(seed: int, blocks: int) -> int:
    """The ``mtrmap terrain`` seed of the tiles of ``blocks`` blocks a side."""
    return int(np.random.SeedSequence(seed, spawn_key=(STREAM, blocks)).generate_state(1)[0])


class UnlabelledTiles:
    """The unlabelled tiles of a run folder, read as a :class:`~mtrmap.data.Dataset`'s are:
    ``tiles`` (every one a training tile), ``tile(index)`` -> (elevation, kind_map, names)."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        paths = sorted((self.root / "tiles").glob("blocks_*/tile_*.npz"))
        if not paths:
            raise MtrmapError(f"{self.root} holds no unlabelled tiles")
        self.tiles = [
            TileRecord(i, f"{p.parent.name}/{p.stem}", "train", p) for i, p in enumerate(paths)
        ]
        self._cache: dict[int, tuple[ElevationMap, np.ndarray, tuple[str, ...]]] = {}

    def tile(self, index: int) -> tuple[ElevationMap, np.ndarray, tuple[str, ...]]:
        if index not in self._cache:
            tile = load_tile(self.tiles[index].path)
            self._cache[index] = (tile.elevation, tile.kind_map, tile.kind_names)
        return self._cache[index]


def make_unlabelled_tiles(
    root: Path,
    cfg: UnlabelledConfig,
    training_tiles: int,
    size_m: float,
    resolution_m: float,
    exclude: tuple[str, ...] = (),
    workers: int = 0,
) -> UnlabelledTiles:
    """Write (or complete) the unlabelled tiles of a dataset with ``training_tiles`` training
    tiles of ``size_m`` at ``resolution_m`` into ``root``/tiles; tiles spread evenly over
    ``cfg.blocks``. A larger ratio keeps the tiles a smaller one made and adds to them."""
    count = cfg.count(training_tiles)
    groups = cfg.tile_configs(size_m, resolution_m, exclude)
    keyed_cache(root, cache_key(cfg, training_tiles, size_m, resolution_m),
                "unlabelled tiles of another config")  # fmt: skip
    for (blocks, tile_cfg), n in zip(
        groups.items(), np.array_split(np.arange(count), len(groups)), strict=True
    ):
        if n.size:
            folder = Path(root) / "tiles" / f"blocks_{blocks}"
            write_tiles(folder, tile_cfg, n.size, group_seed(cfg.seed, blocks), workers)
    tiles = UnlabelledTiles(root)
    if len(tiles.tiles) != count:
        raise MtrmapError(f"{root} holds {len(tiles.tiles)} unlabelled tiles, not {count}")
    return tiles


def cache_key(cfg: UnlabelledConfig, training_tiles: int, size_m: float, res: float) -> dict:
    """What the unlabelled tiles are a function of (their caches are keyed by it)."""
    return {
        "unlabelled": to_dict(cfg),
        "count": cfg.count(training_tiles),
        "size_m": size_m,
        "resolution_m": res,
    }
