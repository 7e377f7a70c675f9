"""Paths with a direction of travel: the one convention the planner and the follower share.

A path is (N, 3) centre poses (x, y, yaw) with (N,) directions, +1 where the robot drives
forward into a pose, -1 where it backs into it and 0 (:data:`TURN`) where it turns on the spot
into it, from the pose before at the same (x, y) (a skid robot;
:class:`mtrmap.plan.hybrid_astar.Plan`). A path file (x, y, yaw) has no directions; its turns on
the spot are its consecutive rows at one (x, y) (:func:`with_spot_turns`).
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

FORWARD, TURN, BACKWARD = 1, 0, -1
SAME_PLACE_M = 1e-3  # consecutive poses closer than this are at one place
TURNED_RAD = 0.01  # and a yaw that differs by more than this there is a turn on the spot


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


def with_spot_turns(poses: np.ndarray, directions: np.ndarray | None = None) -> np.ndarray:
    """(N,) int8 directions of ``poses`` ((N, 3) x, y, yaw): ``directions`` (default all
    forward) with :data:`TURN` where a pose is at its predecessor's (x, y) and another yaw."""
    poses = np.asarray(poses, np.float64)
    out = np.ones(len(poses), np.int8) if directions is None else np.array(directions, np.int8)
    step = np.hypot(*np.diff(poses[:, :2], axis=0).T)
    turn = np.abs(np.angle(np.exp(1j * np.diff(poses[:, 2])))) > TURNED_RAD
    out[1:][(step < SAME_PLACE_M) & turn] = TURN
    return out
