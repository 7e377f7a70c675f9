"""Plots: hillshaded elevation views and the 8-direction MTrMap figure (paper Fig. 6)."""

from pathlib import Path

import matplotlib.pyplot as plt

from mtrmap.fsutil import atomic_path
from mtrmap.viz.directions import plot_mtrmap
from mtrmap.viz.elevation import plot_elevation

__all__ = ["plot_elevation", "plot_mtrmap", "save_figure"]


def save_figure(fig, path) -> None:
    """Save a matplotlib figure atomically (format from the suffix) and close it."""
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=path.suffix.lstrip(".") or "png", dpi=fig.dpi, bbox_inches="tight")
    plt.close(fig)
