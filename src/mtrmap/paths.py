"""Paths with a direction of travel: the one convention the planner and the follower share.

A path is (N, 3) centre poses (x, y, yaw) with (N,) directions, +1 where the robot drives
forward into a pose and -1 where it backs into it (:class:`mtrmap.plan.hybrid_astar.Plan`).
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np


def direction_runs(directions: np.ndarray) -> Iterator[tuple[slice, int]]:
    """(poses, direction) of each run of one direction along a path of these ``directions``:
    the run's slice of the path, which starts at the cusp pose that ended the run before (so
    consecutive runs share it), and its direction."""
    d = np.asarray(directions)
    cuts = [*(np.flatnonzero(d[1:] != d[:-1]) + 1), len(d)]
    start = 0
    for stop in cuts:
        yield slice(max(start - 1, 0), stop), int(d[start])
        start = stop
