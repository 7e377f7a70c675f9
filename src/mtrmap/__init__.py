"""mtrmap: multi-directional traversability maps for ground robots.

The public API, enough to map and plan on your own elevation maps::

    from mtrmap import MTrMapper, load_elevation, plan_path
    emap = load_elevation("map.bag")              # npz, PNG, GeoTIFF, grid_map bags, R files
    mtr = MTrMapper.from_pretrained()(emap)       # 8 directional maps, P(traversable)

- :class:`ElevationMap`, :class:`MTrMap`: the data model (frames, the 8 headings, units:
  docs/design.md §2); :class:`MtrmapError`: every error meant for a user.
- :func:`load_elevation`, :func:`save_elevation`: every map format.
- :class:`MTrMapper`: a whole map in one pass of the shipped (or any) student;
  :class:`RollingMTrMapper`: a robot-centred window that recomputes only what changed.
- :func:`plan_path`, :class:`DirectionalCostmap`, :class:`PlannerConfig`: the direction-aware
  Hybrid A*.

Each name is imported on first use, so ``import mtrmap`` stays light and the runtime install
(numpy, SciPy, ONNX Runtime; no PyTorch, no MuJoCo) imports all of them. The package tree
follows the pipeline: terrain -> sim -> labels -> data -> models -> train -> mapping -> plan,
with sensing, evaluation and workflows above the stages they use and io / viz at the edges
(docs/design.md §11).
"""

from importlib import import_module

from mtrmap.errors import MtrmapError
from mtrmap.grid import DIRECTION_NAMES, HEADINGS_RAD, NUM_DIRECTIONS, ElevationMap, MTrMap

__version__ = "0.5.0"  # the shipped model's release (v0.5); pyproject.toml says the same

_LAZY = {
    "MTrMapper": "mtrmap.mapping.mtrmapper",
    "RollingMTrMapper": "mtrmap.mapping.rolling",
    "load_elevation": "mtrmap.io",
    "save_elevation": "mtrmap.io",
    "plan_path": "mtrmap.plan.hybrid_astar",
    "DirectionalCostmap": "mtrmap.plan.costmap",
    "PlannerConfig": "mtrmap.plan.hybrid_astar",
}

__all__ = [
    "DIRECTION_NAMES",
    "HEADINGS_RAD",
    "NUM_DIRECTIONS",
    "ElevationMap",
    "MTrMap",
    "MtrmapError",
    "__version__",
    *_LAZY,
]


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(import_module(_LAZY[name]), name)
        globals()[name] = value  # imported once
        return value
    raise AttributeError(f"module 'mtrmap' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
