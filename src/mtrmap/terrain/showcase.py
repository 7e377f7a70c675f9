"""A purpose-built scene with the paper's showcase features (Fig. 5, 6).

Four features on flat ground, each in its own 6 m x 6 m quadrant of a 12 m x 12 m map:

- ``steep_slope`` (north-west): a 32 deg incline rising toward +y, 1.5 m high: steeper than
  the simulated robot climbs (26 deg), gentler than it can descend (41 deg).
- ``narrow_path`` (north-east): a 0.7 m wide path raised 0.4 m, running along x.
- ``large_step`` (south-west): a 0.35 m step up toward +x.
- ``rough_ground`` (south-east): fractal noise, 6 cm std.

Used by ``mtrmap demo`` and by behaviour tests; deterministic (fixed seed for the noise).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mtrmap.grid import ElevationMap
from mtrmap.terrain.noise import fractal_noise

SLOPE_DEG, SLOPE_M = 32.0, 1.5


@dataclass(frozen=True)
class Feature:
    """A named feature and the map-frame box (x0, x1, y0, y1) in metres that holds it."""

    name: str
    box: tuple[float, float, float, float]
    description: str


def showcase_scene(
    resolution: float = 0.04, side_m: float = 12.0
) -> tuple[ElevationMap, list[Feature]]:
    """The showcase elevation map (origin at (0, 0)) and the features it contains."""
    n = int(round(side_m / resolution))
    y, x = (np.mgrid[0:n, 0:n] + 0.5) * resolution
    half = side_m / 2
    h = np.zeros((n, n), np.float64)
    nw = (x < half) & (y >= half)
    slope_y0 = half + 1.5
    h = np.where(nw, np.clip(np.tan(np.radians(SLOPE_DEG)) * (y - slope_y0), 0, SLOPE_M), h)
    ne = (x >= half) & (y >= half)
    path = ne & (np.abs(y - 1.5 * half) < 0.35) & (x > half + 0.5) & (x < side_m - 0.5)
    h = np.where(path, 0.4, h)
    sw = (x < half) & (y < half)
    h = np.where(sw & (x > half / 2), 0.35, h)
    se = (x >= half) & (y < half)
    noise = fractal_noise(np.random.default_rng(7), (n, n), resolution, 2.0, 0.1, 3.0)
    h = np.where(se, 0.06 * (noise - noise[se].min()), h)
    h = h - min(h.min(), 0.0)
    top = slope_y0 + SLOPE_M / np.tan(np.radians(SLOPE_DEG))
    features = [  # boxes hold the cells where each feature decides traversability
        Feature(
            "steep_slope",
            (1.0, half - 1.0, slope_y0 + 0.4, top - 0.4),
            f"{SLOPE_DEG:.0f}° slope rising to the north",
        ),
        Feature(
            "narrow_path",
            (half + 1.5, side_m - 1.5, 1.5 * half - 0.1, 1.5 * half + 0.1),
            "0.7 m wide path, 0.4 m high, along x",
        ),
        Feature(
            "large_step",
            (half / 2 - 0.06, half / 2 - 0.001, 1.0, half - 1.0),
            "0.35 m step up toward the east (the cells at its foot)",
        ),
        Feature(
            "rough_ground", (half + 1.0, side_m - 1.0, 1.0, half - 1.0), "rough ground, 6 cm std"
        ),
    ]
    return ElevationMap.from_array(h.astype(np.float32), resolution), features
