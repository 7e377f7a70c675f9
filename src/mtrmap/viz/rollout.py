"""A rollout at a glance: pose, tilt and progress over time (look before changing a threshold)."""

from __future__ import annotations

import math

import matplotlib.pyplot as plt
import numpy as np

from mtrmap.labels import LabelThresholds
from mtrmap.viz.style import ELEVATION_CMAP  # noqa: F401  (sets the Agg backend)


def plot_rollout(trajectory: list[tuple], outcome, label: int, title: str = "", thresholds=None):
    """Figure of one rollout: top view of the base path, roll/pitch, progress and lateral.

    ``trajectory`` rows are (t, x, y, z, roll, pitch, progress, lateral); t < 0 is settling.
    """
    th = thresholds or LabelThresholds()
    t, x, y, z, roll, pitch, progress, lateral = np.asarray(trajectory, float).T
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6), dpi=110, constrained_layout=True)
    axes[0].plot(x, y, "k-")
    axes[0].plot(x[0], y[0], "go", label="placed")
    axes[0].plot(x[-1], y[-1], "rs", label="end")
    axes[0].set(xlabel="x (m)", ylabel="y (m)", title="base path (top view)", aspect="equal")
    axes[0].legend(fontsize="small")
    axes[1].plot(t, np.degrees(roll), label="|roll|")
    axes[1].plot(t, np.degrees(pitch), label="|pitch|")
    axes[1].axhline(th.roll_deg, color="r", ls=":", label="limit")
    axes[1].axvline(0, color="grey", lw=0.8)
    axes[1].set(xlabel="t (s, 0 = drive command)", ylabel="deg", title="tilt")
    axes[1].legend(fontsize="small")
    drive = t >= 0
    axes[2].plot(t[drive], 100 * progress[drive], label="progress (cm)")
    axes[2].plot(t[drive], 100 * lateral[drive], label="lateral (cm)")
    if not math.isnan(outcome.pass_time_s):
        axes[2].axvline(outcome.pass_time_s, color="g", ls=":", label="passed far end")
    axes[2].axvline(th.time_s, color="r", ls=":", label="time limit")
    axes[2].set(xlabel="t (s)", ylabel="cm", title="front-end centre")
    axes[2].legend(fontsize="small")
    verdict = {1: "traversable", 0: "non-traversable", -1: "invalid"}[label]
    fig.suptitle(
        f"{title}  →  {verdict}  (settle moved {100 * outcome.settle_displacement_m:.1f} cm)",
        fontsize="medium",
    )
    return fig
