"""The terrain generator registry.

A generator is registered with its config dataclass::

    @register("stairs", StairsConfig)
    def stairs(cfg: StairsConfig, rng: np.random.Generator, shape, resolution) -> np.ndarray: ...

It returns (rows, cols) float32 heights in metres, >= 0, drawn only from ``rng``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from mtrmap.errors import MtrmapError

GeneratorFn = Callable[[Any, np.random.Generator, tuple[int, int], float], np.ndarray]


@dataclass(frozen=True)
class TerrainGenerator:
    """A registered terrain type: its name, config class and generating function."""

    name: str
    config_cls: type
    fn: GeneratorFn
    doc: str

    def __call__(self, cfg, rng, shape, resolution) -> np.ndarray:
        heights = self.fn(cfg, rng, tuple(shape), float(resolution))
        return np.asarray(heights, dtype=np.float32)


GENERATORS: dict[str, TerrainGenerator] = {}


def register(name: str, config_cls: type) -> Callable[[GeneratorFn], GeneratorFn]:
    """Decorator that adds a generator to :data:`GENERATORS` under ``name``."""

    def decorate(fn: GeneratorFn) -> GeneratorFn:
        if name in GENERATORS:
            raise ValueError(f"terrain generator {name!r} registered twice")
        doc = (fn.__doc__ or "").strip().splitlines()[0] if fn.__doc__ else ""
        GENERATORS[name] = TerrainGenerator(name, config_cls, fn, doc)
        return fn

    return decorate


def check_generator_config(cfg: Any, where: str) -> None:
    """Refuse values no generator can draw from: a (lo, hi) range with lo > hi, a non-finite
    number, a probability outside [0, 1]."""
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        values = value if isinstance(value, tuple) else (value,)
        if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
            continue
        name = f"{where}.{f.name}"
        if not all(math.isfinite(v) for v in values):
            raise MtrmapError(f"{name} must be finite, got {value!r}")
        if isinstance(value, tuple) and (len(value) != 2 or value[0] > value[1]):
            raise MtrmapError(f"{name} must be a range (lo, hi) with lo <= hi, got {value!r}")
        if f.name.endswith("probability") and not 0 <= value <= 1:
            raise MtrmapError(f"{name} must be in [0, 1], got {value!r}")


def get_generator(name: str) -> TerrainGenerator:
    """The generator registered as ``name``; a clear error lists the known ones."""
    if name not in GENERATORS:
        raise MtrmapError(f"unknown terrain kind {name!r}; known kinds: {', '.join(GENERATORS)}")
    return GENERATORS[name]


def check_kind_names(kinds: tuple[str, ...], where: str) -> None:
    """Refuse names that are not registered terrain kinds (the error lists the known ones)."""
    unknown = [k for k in kinds if k not in GENERATORS]
    if unknown:
        raise MtrmapError(
            f"{where}: unknown terrain kind(s) {', '.join(map(repr, unknown))}; known kinds: "
            f"{', '.join(GENERATORS)}"
        )


def generate(
    name: str,
    rng: np.random.Generator,
    shape: tuple[int, int],
    resolution: float,
    cfg: Any = None,
) -> np.ndarray:
    """Heights (m) of one block of terrain type ``name`` (default config unless given)."""
    gen = get_generator(name)
    return gen(cfg if cfg is not None else gen.config_cls(), rng, shape, resolution)
