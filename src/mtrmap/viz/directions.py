"""The 8-direction MTrMap figure: one panel per heading, laid out around the elevation view.

Each panel sits where its heading points (east panel right of centre, north panel on top), with
an arrow showing the heading; red = non-traversable, green = traversable, brown = unknown.
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from mtrmap.grid import COMPASS, HEADINGS_RAD, NUM_DIRECTIONS, ElevationMap, MTrMap
from mtrmap.viz.elevation import draw_elevation
from mtrmap.viz.style import TRAV_CMAP

# (row, col) of each direction's panel in a 3 x 3 grid, centre = elevation.
_PANEL = {0: (1, 2), 1: (0, 2), 2: (0, 1), 3: (0, 0), 4: (1, 0), 5: (2, 0), 6: (2, 1), 7: (2, 2)}


def _arrow(ax, k: int) -> None:
    """An arrow in the panel's corner pointing along heading k."""
    dx, dy = np.cos(HEADINGS_RAD[k]), np.sin(HEADINGS_RAD[k])
    ax.annotate(
        "",
        xy=(0.12 + 0.08 * dx, 0.88 + 0.08 * dy),
        xytext=(0.12 - 0.08 * dx, 0.88 - 0.08 * dy),
        xycoords="axes fraction",
        arrowprops=dict(arrowstyle="-|>", color="black", lw=2),
    )


def draw_direction(ax, mtr: MTrMap, k: int):
    """Draw heading k's P(traversable) into ``ax`` (map-frame metres, unknown brown); returns
    the image for a colour bar."""
    return ax.imshow(
        np.ma.masked_invalid(mtr.trav[k]),
        origin="lower",
        extent=mtr.extent,
        cmap=TRAV_CMAP,
        vmin=0,
        vmax=1,
        interpolation="nearest",
    )


def plot_mtrmap(mtr: MTrMap, elevation: ElevationMap | None = None, title: str | None = None):
    """The paper's Fig. 6 view of an MTrMap; the centre panel shows ``elevation`` if given."""
    width, height = mtr.size_m
    panel = 3.2
    fig, axes = plt.subplots(
        3,
        3,
        figsize=(3 * panel + 1.2, 3 * panel * height / max(width, 1e-9)),
        dpi=110,
        constrained_layout=True,
    )
    image = None
    for k in range(NUM_DIRECTIONS):
        ax = axes[_PANEL[k]]
        image = draw_direction(ax, mtr, k)
        ax.set_title(f"k={k} {COMPASS[k]} ({np.degrees(HEADINGS_RAD[k]):.0f}°)", fontsize="small")
        ax.tick_params(labelsize="x-small")
        _arrow(ax, k)
    centre = axes[1, 1]
    if elevation is not None:
        draw_elevation(centre, elevation, colorbar=False)
        centre.set_title("elevation", fontsize="small")
        centre.tick_params(labelsize="x-small")
        centre.xaxis.label.set_size("x-small")
        centre.yaxis.label.set_size("x-small")
    else:
        centre.axis("off")
    fig.colorbar(image, ax=axes, shrink=0.6, label="P(traversable)  (brown: unknown)")
    if title:
        fig.suptitle(title, fontsize="medium")
    return fig
