"""Procedural terrain: one registered, typed, seeded generator per terrain type, and a tile
composer that mixes them into 21 m x 21 m tiles (docs/design.md §4).

Every generator is a pure function ``(config, rng, shape, resolution) -> heights``; the same
config and seed give the same heights, bit for bit.
"""

from mtrmap.terrain import generators as _generators  # noqa: F401  (registers the generators)
from mtrmap.terrain import structures as _structures  # noqa: F401  (registers the structures)
from mtrmap.terrain.registry import (
    GENERATORS,
    TerrainGenerator,
    check_kind_names,
    generate,
    get_generator,
)
from mtrmap.terrain.tile import TerrainTile, TileConfig, generate_tile, load_tile, save_tile

__all__ = [
    "GENERATORS",
    "TerrainGenerator",
    "TerrainTile",
    "TileConfig",
    "check_kind_names",
    "generate",
    "generate_tile",
    "get_generator",
    "load_tile",
    "save_tile",
]
