"""mtrmap: multi-directional traversability maps for ground robots.

The pipeline, in the order of the package tree::

    terrain -> sim -> labels -> data -> models -> train -> mapping

with ``io`` (elevation-map formats) and ``viz`` (plots) at the edges. Conventions (frames, the
8 headings, units) live in :mod:`mtrmap.grid`.
"""

from mtrmap.errors import MtrmapError
from mtrmap.grid import DIRECTION_NAMES, HEADINGS_RAD, NUM_DIRECTIONS, ElevationMap, MTrMap

__version__ = "0.1.0"

__all__ = [
    "DIRECTION_NAMES",
    "HEADINGS_RAD",
    "NUM_DIRECTIONS",
    "ElevationMap",
    "MTrMap",
    "MtrmapError",
    "__version__",
]
