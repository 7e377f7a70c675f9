"""Probe terrains: purpose-built terrains for physical sanity checks and climbing limits.

Each returns an :class:`ElevationMap` whose centre cell (``centre_cell``) is the target, so
``Rollout.run(*map.cell_to_world(*centre_cell(map)), heading)`` simulates the case.
"""

from __future__ import annotations

import math

import numpy as np

from mtrmap.grid import ElevationMap

RES = 0.04
SIZE = 161  # cells per side: odd, so one cell sits exactly at the centre


def _coords(size: int = SIZE, res: float = RES) -> tuple[np.ndarray, np.ndarray]:
    """(x, y) of every cell centre relative to the centre cell, metres."""
    idx = (np.arange(size) - size // 2) * res
    return np.meshgrid(idx, idx)


def centre_cell(emap: ElevationMap) -> tuple[int, int]:
    return emap.shape[0] // 2, emap.shape[1] // 2


def _map(h: np.ndarray, res: float = RES) -> ElevationMap:
    return ElevationMap.from_array(h.astype(np.float32), res)


def flat() -> ElevationMap:
    return _map(np.zeros((SIZE, SIZE)))


def along(heading_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """(s, t): coordinates along ``heading_rad`` and to its left, from the centre cell."""
    x, y = _coords()
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    return x * c + y * s, -x * s + y * c


def wall(heading_rad: float, height_m: float = 0.5, thickness_m: float = 0.2) -> ElevationMap:
    """A wall across ``heading_rad`` whose near face passes through the centre cell."""
    s, _ = along(heading_rad)
    return _map(height_m * ((s >= -1e-9) & (s < thickness_m)))


def slope(angle_deg: float, rising_heading_rad: float = 0.0) -> ElevationMap:
    """A plane tilted ``angle_deg``, rising along ``rising_heading_rad``."""
    s, _ = along(rising_heading_rad)
    h = math.tan(math.radians(angle_deg)) * s
    return _map(h - h.min())


def step(height_m: float, offset_m: float = 0.0, rising_heading_rad: float = 0.0) -> ElevationMap:
    """A straight step up along ``rising_heading_rad``; its edge is ``offset_m`` past the centre."""
    s, _ = along(rising_heading_rad)
    return _map(height_m * (s >= offset_m - 1e-9))


def narrow_path(
    width_cells: int = 17, height_m: float = 0.3, axis_rad: float = 0.0
) -> ElevationMap:
    """A raised path ``width_cells`` wide (centred on the centre cell) along ``axis_rad``."""
    _, t = along(axis_rad)
    return _map(height_m * (np.abs(t) <= (width_cells // 2) * RES + 1e-9))
