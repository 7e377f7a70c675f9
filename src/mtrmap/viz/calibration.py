"""Reliability diagrams: does P(traversable) mean what it says?"""

from __future__ import annotations

import matplotlib.pyplot as plt

from mtrmap.viz.style import TRAV_CMAP  # noqa: F401  (sets the Agg backend)


def plot_reliability(calibrations: dict[str, dict], title: str = ""):
    """One panel per model: observed traversable rate per bin of P(traversable) (bars, the
    sample count at each bar's foot), the rate against the bin's mean P (dots) and the
    diagonal of perfect calibration.

    ``calibrations`` maps a model name to :func:`mtrmap.train.metrics.calibration`'s result.
    """
    names = list(calibrations)
    fig, axes = plt.subplots(1, len(names), figsize=(4.2 * len(names), 4.2), dpi=110, squeeze=False)
    for ax, name in zip(axes[0], names, strict=True):
        _reliability_panel(ax, name, calibrations[name])
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def _reliability_panel(ax, name: str, cal: dict) -> None:
    filled = [b for b in cal["bins"] if b["count"]]
    centres = [(b["lo"] + b["hi"]) / 2 for b in filled]
    width = filled[0]["hi"] - filled[0]["lo"] if filled else 0.1
    ax.plot([0, 1], [0, 1], ls=":", color="grey", label="calibrated")
    ax.bar(
        centres,
        [b["observed"] for b in filled],
        width=0.9 * width,
        color="#27ae60",
        alpha=0.7,
        label="observed traversable",
    )
    ax.plot([b["mean_p"] for b in filled], [b["observed"] for b in filled], "ko-", ms=3)
    for x, b in zip(centres, filled, strict=True):  # sample count at the foot of each bar
        ax.text(x, 0.01, str(b["count"]), ha="center", va="bottom", fontsize=6, rotation=90)
    ece = cal["ece"]
    ax.set(
        xlim=(0, 1),
        ylim=(0, 1.08),
        xlabel="P(traversable)",
        ylabel="share traversable",
        title=f"{name}: ECE {ece:.3f}" if ece is not None else name,
    )
    ax.legend(loc="upper left", fontsize="small")
