"""A navigation at a glance, and one frame per cycle (``mtrmap navigate --plot / --frames``)."""

from __future__ import annotations

import math

import matplotlib.pyplot as plt

from mtrmap.grid import HEADINGS_RAD, ElevationMap
from mtrmap.viz.directions import draw_direction
from mtrmap.viz.elevation import draw_elevation


def plot_navigation(terrain: ElevationMap, result, start, goal, title: str = ""):
    """Left: the terrain with the plans over time (faded: older is lighter), the driven track,
    start, goal and where the run ended. Right: what the robot had observed at the end (its
    fused map; brown = never seen), with the track. ``result``: a NavigationResult."""
    fig, (ax_t, ax_o) = plt.subplots(1, 2, figsize=(14, 6.2), dpi=110)
    draw_elevation(ax_t, terrain, colorbar=False)
    draw_elevation(ax_o, result.observed, colorbar=False)
    n = len(result.plans)
    for i, poses in enumerate(result.plans):
        alpha = 0.25 + 0.6 * (i + 1) / max(n, 1)
        ax_t.plot(poses[:, 0], poses[:, 1], "-", color="tab:blue", lw=1.0, alpha=alpha)
    track = result.track
    colour = "tab:green" if result.success else "tab:red"
    for ax in (ax_t, ax_o):
        if track is not None and len(track):
            ax.plot(track[:, 1], track[:, 2], "-", color="white", lw=3.0)
            ax.plot(track[:, 1], track[:, 2], "-", color=colour, lw=1.6, label="driven")
        ax.plot(start[0], start[1], "o", color="black", ms=7, label="start")
        ax.plot(goal[0], goal[1], "*", color="black", ms=13, label="goal")
        marker = "s" if result.success else "X"
        ax.plot(result.final_x, result.final_y, marker, color=colour, ms=9, label="end")
    ax_t.plot([], [], "-", color="tab:blue", label=f"plans ({n}, older lighter)")
    ax_t.legend(fontsize="small", loc="lower right")
    ax_t.set_title("terrain (never shown to the robot), plans and track", fontsize="small")
    ax_o.set_title(
        f"the robot's fused map at the end ({100 * result.observed_fraction:.0f} % observed)",
        fontsize="small",
    )
    verdict = "success" if result.success else "failure"
    fig.suptitle(
        f"{title + ': ' if title else ''}{verdict} ({result.reason}): {result.detail}; "
        f"{result.distance_m:.1f} m in {result.time_s:.1f} s, {result.replans} plans",
        fontsize="medium",
    )
    fig.tight_layout()
    return fig


def plot_cycle(cycle, goal) -> plt.Figure:
    """One cycle: the fused window the robot mapped, its MTrMap at the heading nearest the
    robot's, and the plan it follows from here (``cycle``: a navigation Cycle)."""
    x, y, yaw = cycle.pose
    fused = cycle.fused
    k = int(round((yaw % (2 * math.pi)) / (math.pi / 4))) % len(HEADINGS_RAD)
    fig, (ax_e, ax_m) = plt.subplots(1, 2, figsize=(12, 5.6), dpi=90)
    draw_elevation(ax_e, fused, colorbar=False)
    image = draw_direction(ax_m, cycle.window, k)
    fig.colorbar(image, ax=ax_m, label=f"P(traversable), heading {45 * k} deg", shrink=0.8)
    for ax in (ax_e, ax_m):
        if cycle.path is not None:
            ax.plot(cycle.path[:, 0], cycle.path[:, 1], "-", color="tab:blue", lw=1.6)
        ax.plot(x, y, "o", color="black", ms=6)
        ax.arrow(x, y, 0.6 * math.cos(yaw), 0.6 * math.sin(yaw), width=0.05, color="black")
        ax.plot(goal[0], goal[1], "*", color="black", ms=12)
        ax.set_xlim(fused.extent[0], fused.extent[1])
        ax.set_ylim(fused.extent[2], fused.extent[3])
    ax_e.set_title(f"fused map, cycle {cycle.index}, t = {cycle.time_s:.1f} s", fontsize="small")
    ms = {k_: round(1000 * v) for k_, v in cycle.compute_s.items()}
    ax_m.set_title(
        f"MTrMap window{' (new plan)' if cycle.replanned else ''}; compute ms {ms}",
        fontsize="small",
    )
    fig.tight_layout()
    return fig
