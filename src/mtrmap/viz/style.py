"""Shared colours: red = hard, green = easy, brown = unknown (docs/design.md §2, paper Fig. 6)."""

import matplotlib

matplotlib.use("Agg")  # figures are written to files; no display on robots or CI machines

from matplotlib.colors import LinearSegmentedColormap  # noqa: E402

UNKNOWN_COLOUR = "#8b5a2b"  # brown
TRAV_CMAP = LinearSegmentedColormap.from_list(
    "mtrmap_trav", ["#c0392b", "#f1c40f", "#27ae60"]
).with_extremes(bad=UNKNOWN_COLOUR)

import numpy as _np  # noqa: E402
from matplotlib import colormaps as _colormaps  # noqa: E402
from matplotlib.colors import ListedColormap as _Listed  # noqa: E402

# matplotlib's "terrain" without its sea-blue bottom: green lowlands to brown to white peaks.
ELEVATION_CMAP = _Listed(_colormaps["terrain"](_np.linspace(0.22, 1.0, 256)), name="mtrmap_elev")
