"""The terrain types of docs/design.md §4, one config dataclass and one function each.

Each config field is a (lo, hi) range the generator draws its parameters from, so one config
describes a family of terrains; the units are in the field names. Features are laid along a
random axis (``orientation``) so every heading meets every feature.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mtrmap.terrain.noise import axis_coords, fractal_noise, integer, smoothstep, uniform
from mtrmap.terrain.registry import register

Range = tuple[float, float]
IntRange = tuple[int, int]
Shape = tuple[int, int]


def _random_axis(rng: np.random.Generator, shape: Shape, res: float):
    """(s, t) block coordinates along a uniformly random heading."""
    return axis_coords(shape, res, rng.uniform(0, 2 * np.pi))


def _texture(rng: np.random.Generator, shape: Shape, res: float, amplitude_m: float) -> np.ndarray:
    """Small-scale surface noise (std ``amplitude_m``), so no surface is perfectly planar."""
    if amplitude_m <= 0:
        return np.zeros(shape, np.float32)
    return amplitude_m * fractal_noise(rng, shape, res, beta=2.0, max_wavelength_m=2.0)


@dataclass(frozen=True)
class FlatConfig:
    """Nearly flat ground with gentle undulation."""

    undulation_m: Range = (0.0, 0.03)


@register("flat", FlatConfig)
def flat(cfg: FlatConfig, rng, shape: Shape, res: float) -> np.ndarray:
    """Nearly flat ground: a reference every robot can cross."""
    amp = uniform(rng, cfg.undulation_m)
    field = amp * fractal_noise(rng, shape, res, beta=3.0, min_wavelength_m=1.0)
    return field - field.min()


@dataclass(frozen=True)
class StairsConfig:
    """A flight of stairs; ``up_down_probability`` makes it climb then descend (a stepped hill)."""

    riser_m: Range = (0.04, 0.25)
    tread_m: Range = (0.25, 0.7)
    steps: IntRange = (3, 8)
    up_down_probability: float = 0.5
    texture_m: float = 0.003


@register("stairs", StairsConfig)
def stairs(cfg: StairsConfig, rng, shape: Shape, res: float) -> np.ndarray:
    """Stairs up (and optionally down again) with given riser and tread."""
    s, _ = _random_axis(rng, shape, res)
    riser, tread, n = uniform(rng, cfg.riser_m), uniform(rng, cfg.tread_m), integer(rng, cfg.steps)
    start = -n * tread / 2
    level = np.clip(np.floor((s - start) / tread) + 1, 0, n)
    if rng.random() < cfg.up_down_probability:
        level = np.minimum(level, np.clip(np.floor((-s - start) / tread) + 1, 0, n))
    return riser * level + _texture(rng, shape, res, cfg.texture_m)


@dataclass(frozen=True)
class RampConfig:
    """A raised platform reached by ramps of angle ``slope_deg`` from both sides."""

    slope_deg: Range = (5.0, 45.0)
    height_m: Range = (0.2, 1.5)
    plateau_m: Range = (0.5, 3.0)
    texture_m: float = 0.005


@register("ramp", RampConfig)
def ramp(cfg: RampConfig, rng, shape: Shape, res: float) -> np.ndarray:
    """Ramps up to a plateau and down again, slope angle up to 45 deg."""
    s, _ = _random_axis(rng, shape, res)
    slope = np.tan(np.radians(uniform(rng, cfg.slope_deg)))
    height, plateau = uniform(rng, cfg.height_m), uniform(rng, cfg.plateau_m)
    run = height / slope
    h = np.clip(slope * (plateau / 2 + run - np.abs(s)), 0, height)
    return h + _texture(rng, shape, res, cfg.texture_m)


@dataclass(frozen=True)
class PotholesConfig:
    """Flat ground with round holes; ``sharp_probability`` gives vertical walls, else bowls."""

    count: IntRange = (4, 20)
    radius_m: Range = (0.1, 0.8)
    depth_m: Range = (0.05, 0.4)
    sharp_probability: float = 0.5
    texture_m: float = 0.01


@register("potholes", PotholesConfig)
def potholes(cfg: PotholesConfig, rng, shape: Shape, res: float) -> np.ndarray:
    """Potholes of random radius and depth, sharp-edged or bowl-shaped."""
    rows, cols = shape
    y, x = np.mgrid[0:rows, 0:cols].astype(np.float32) * res
    depth_max = cfg.depth_m[1]
    h = np.full(shape, depth_max, np.float32)
    for _ in range(integer(rng, cfg.count)):
        cx, cy = rng.uniform(0, cols * res), rng.uniform(0, rows * res)
        radius, depth = uniform(rng, cfg.radius_m), uniform(rng, cfg.depth_m)
        r = np.hypot(x - cx, y - cy) / radius
        if rng.random() < cfg.sharp_probability:
            profile = (r < 1).astype(np.float32)
        else:
            profile = np.clip(1 - r * r, 0, 1)
        h = np.minimum(h, depth_max - depth * profile)
    return h + _texture(rng, shape, res, cfg.texture_m)


@dataclass(frozen=True)
class RuggedConfig:
    """Multi-scale noise: ``beta`` sets how rough (lower = rougher), amplitude the std."""

    amplitude_m: Range = (0.03, 0.25)
    beta: Range = (1.6, 2.6)
    min_wavelength_m: Range = (0.08, 0.3)
    max_wavelength_m: Range = (2.0, 8.0)


@register("rugged", RuggedConfig)
def rugged(cfg: RuggedConfig, rng, shape: Shape, res: float) -> np.ndarray:
    """Rugged ground from multi-scale (fractal) noise."""
    field = fractal_noise(
        rng,
        shape,
        res,
        beta=uniform(rng, cfg.beta),
        min_wavelength_m=uniform(rng, cfg.min_wavelength_m),
        max_wavelength_m=uniform(rng, cfg.max_wavelength_m),
    )
    h = uniform(rng, cfg.amplitude_m) * field
    return h - h.min()


@dataclass(frozen=True)
class DunesConfig:
    """Desert dunes: asymmetric ridges (gentle windward face, steep lee face) with wander."""

    wavelength_m: Range = (3.0, 8.0)
    amplitude_m: Range = (0.2, 1.0)
    windward_fraction: Range = (0.65, 0.85)
    wander_m: Range = (0.3, 1.5)
    texture_m: float = 0.01


@register("dunes", DunesConfig)
def dunes(cfg: DunesConfig, rng, shape: Shape, res: float) -> np.ndarray:
    """Desert dunes with a sharp lee crest, like wind-blown sand."""
    s, _ = _random_axis(rng, shape, res)
    wavelength = uniform(rng, cfg.wavelength_m)
    wander = uniform(rng, cfg.wander_m) * fractal_noise(rng, shape, res, 3.0, 2.0, 4 * wavelength)
    phase = np.mod((s + wander) / wavelength, 1.0)
    a = uniform(rng, cfg.windward_fraction)
    profile = np.where(phase < a, phase / a, (1 - phase) / (1 - a))
    h = uniform(rng, cfg.amplitude_m) * smoothstep(profile)
    return h + _texture(rng, shape, res, cfg.texture_m) + cfg.texture_m * 3


@dataclass(frozen=True)
class MountainConfig:
    """Large-scale relief: smooth fractal hills, optionally ridged (sharp crests)."""

    relief_m: Range = (0.6, 2.0)
    beta: Range = (2.6, 3.4)
    max_wavelength_m: Range = (6.0, 20.0)
    ridged_probability: float = 0.4


@register("mountain", MountainConfig)
def mountain(cfg: MountainConfig, rng, shape: Shape, res: float) -> np.ndarray:
    """Mountain relief: hills, valleys and, when ridged, sharp crests."""
    field = fractal_noise(
        rng, shape, res, uniform(rng, cfg.beta), 0.1, uniform(rng, cfg.max_wavelength_m)
    )
    if rng.random() < cfg.ridged_probability:
        field = -np.abs(field)
    field = (field - field.min()) / max(float(np.ptp(field)), 1e-6)
    return uniform(rng, cfg.relief_m) * field


@dataclass(frozen=True)
class SteepSlopeConfig:
    """A planar incline from flat ground up to a plateau: climb one way, descend the other."""

    slope_deg: Range = (10.0, 40.0)
    height_m: Range = (0.8, 2.0)
    texture_m: float = 0.005


@register("steep_slope", SteepSlopeConfig)
def steep_slope(cfg: SteepSlopeConfig, rng, shape: Shape, res: float) -> np.ndarray:
    """A long, steep, planar slope between two levels."""
    s, _ = _random_axis(rng, shape, res)
    slope = np.tan(np.radians(uniform(rng, cfg.slope_deg)))
    height = uniform(rng, cfg.height_m)
    h = np.clip(slope * s + height / 2, 0, height)
    return h + _texture(rng, shape, res, cfg.texture_m)


@dataclass(frozen=True)
class NarrowPathConfig:
    """Parallel paths: raised with vertical sides, ridges with sloped sides, or trenches.

    Each of the ``count`` paths has its own ``width_m`` (so one block holds paths the robot fits
    on beside ones it does not); their centre lines are ``spacing_m`` apart. ``curve_m`` is the
    amplitude of a gentle sideways wander shared by all centre lines. Several paths per block
    matter for learning: the cells where a robot fits lengthwise only are a thin band along each
    path's centre line, the rarest pattern in a uniformly sampled tile.
    """

    width_m: Range = (0.4, 1.2)
    height_m: Range = (0.15, 1.0)
    side_slope_deg: Range = (50.0, 75.0)
    count: IntRange = (1, 3)
    spacing_m: Range = (1.6, 3.0)
    curve_m: Range = (0.0, 1.0)
    curve_wavelength_m: Range = (5.0, 12.0)
    modes: tuple[str, ...] = ("path", "ridge", "trench")
    texture_m: float = 0.005


@register("narrow_path", NarrowPathConfig)
def narrow_path(cfg: NarrowPathConfig, rng, shape: Shape, res: float) -> np.ndarray:
    """Narrow raised paths, ridges or trenches, passable only along their axis."""
    s, t = _random_axis(rng, shape, res)
    height = uniform(rng, cfg.height_m)
    wavelength = uniform(rng, cfg.curve_wavelength_m)
    wander = uniform(rng, cfg.curve_m) * np.sin(2 * np.pi * s / wavelength + rng.uniform(0, 6.3))
    mode = cfg.modes[int(rng.integers(len(cfg.modes)))]
    side = np.tan(np.radians(uniform(rng, cfg.side_slope_deg)))
    count, spacing = integer(rng, cfg.count), uniform(rng, cfg.spacing_m)
    profile = np.zeros(shape, np.float32)
    for i in range(count):
        width = uniform(rng, cfg.width_m)
        off_axis = np.abs(t - wander - (i - (count - 1) / 2) * spacing) - width / 2  # metres
        if mode == "ridge":
            one = np.clip(1 - np.maximum(off_axis, 0) * side / height, 0, 1)
        else:
            one = (off_axis <= 0).astype(np.float32)
        profile = np.maximum(profile, one)
    h = height * (1 - profile) if mode == "trench" else height * profile
    return h + _texture(rng, shape, res, cfg.texture_m)


@dataclass(frozen=True)
class StepConfig:
    """A single straight step between two levels: a wall one way, a cliff the other."""

    height_m: Range = (0.05, 1.5)
    offset_m: Range = (-1.0, 1.0)
    texture_m: float = 0.005


@register("step", StepConfig)
def step(cfg: StepConfig, rng, shape: Shape, res: float) -> np.ndarray:
    """A large step or cliff along a random straight edge."""
    s, _ = _random_axis(rng, shape, res)
    h = uniform(rng, cfg.height_m) * (s > uniform(rng, cfg.offset_m)).astype(np.float32)
    return h + _texture(rng, shape, res, cfg.texture_m)


# The terrain types above, in registry order: v0.1's mix, which presets and tests name to keep
# their seeds making the same tiles now that more kinds are registered (terrain/structures.py).
KINDS = (
    "flat",
    "stairs",
    "ramp",
    "potholes",
    "rugged",
    "dunes",
    "mountain",
    "steep_slope",
    "narrow_path",
    "step",
)
