"""Hillshaded elevation view of an :class:`~mtrmap.grid.ElevationMap`."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import LightSource, Normalize, to_rgb
from matplotlib.patches import Patch

from mtrmap.grid import ElevationMap
from mtrmap.viz.style import ELEVATION_CMAP, UNKNOWN_COLOUR


def hillshade_rgb(emap: ElevationMap, azimuth_deg: float = 315, altitude_deg: float = 45):
    """(H, W, 3) RGB of the terrain colour map shaded by a light from the north-west.

    Row 0 is the map's south edge, so draw with ``origin="lower"``; unknown cells are brown.
    """
    h = emap.heights
    valid = emap.valid
    filled = np.where(valid, h, np.nanmean(h) if valid.any() else 0.0)
    lo, hi = (np.nanmin(h), np.nanmax(h)) if valid.any() else (0.0, 1.0)
    norm = Normalize(lo, hi if hi > lo else lo + 1e-3)
    # LightSource assumes row 0 at the top; flip so the light really comes from the north-west.
    light = LightSource(azdeg=azimuth_deg, altdeg=altitude_deg)
    rgb = light.shade(
        filled[::-1],
        cmap=ELEVATION_CMAP,
        norm=norm,
        blend_mode="soft",
        vert_exag=1.0,
        dx=emap.resolution,
        dy=emap.resolution,
    )[::-1, :, :3]
    rgb[~valid] = matplotlib_rgb(UNKNOWN_COLOUR)
    return rgb, norm


def matplotlib_rgb(colour: str) -> np.ndarray:
    return np.asarray(to_rgb(colour))


def draw_elevation(ax, emap: ElevationMap, colorbar: bool = True):
    """Draw the hillshaded view into ``ax`` (axes in map-frame metres)."""
    rgb, norm = hillshade_rgb(emap)
    ax.imshow(rgb, origin="lower", extent=emap.extent, interpolation="nearest")
    ax.set_xlabel("x (m, east)")
    ax.set_ylabel("y (m, north)")
    ax.set_aspect("equal")
    if colorbar:
        mappable = plt.cm.ScalarMappable(norm=norm, cmap=ELEVATION_CMAP)
        ax.figure.colorbar(mappable, ax=ax, label="height (m)", shrink=0.8)
    if not emap.valid.all():
        ax.legend(
            handles=[Patch(color=UNKNOWN_COLOUR, label="unknown")],
            loc="upper right",
            fontsize="small",
        )


def plot_elevation(emap: ElevationMap, title: str | None = None):
    """A figure with the hillshaded elevation map and a height colour bar."""
    width, height = emap.size_m
    aspect = height / max(width, 1e-9)
    fig, ax = plt.subplots(figsize=(7, max(3.0, min(7 * aspect, 12))), dpi=120)
    draw_elevation(ax, emap)
    ax.set_title(title or emap.describe(), fontsize="small")
    return fig
