"""Band-limited fractal noise and block coordinates, the building blocks of the generators."""

from __future__ import annotations

import numpy as np


def fractal_noise(
    rng: np.random.Generator,
    shape: tuple[int, int],
    resolution: float,
    beta: float = 2.0,
    min_wavelength_m: float = 0.2,
    max_wavelength_m: float = 10.0,
) -> np.ndarray:
    """Zero-mean, unit-std noise with a power spectrum ~ 1/f**beta between two wavelengths.

    Spectral synthesis on an FFT grid padded by half a wavelength band, so the result does not
    wrap visibly. Shape (rows, cols), float32, dimensionless.
    """
    rows, cols = shape
    pad = int(min(max_wavelength_m / resolution, 2 * max(rows, cols)) // 2)
    big = (rows + pad, cols + pad)
    fy = np.fft.fftfreq(big[0], d=resolution)[:, None]
    fx = np.fft.rfftfreq(big[1], d=resolution)[None, :]
    f = np.hypot(fx, fy)
    band = (f >= 1.0 / max_wavelength_m) & (f <= 1.0 / min_wavelength_m)
    amplitude = np.where(band, np.maximum(f, 1e-9) ** (-beta / 2), 0.0)
    phase = rng.uniform(0, 2 * np.pi, size=amplitude.shape)
    spectrum = amplitude * np.exp(1j * phase)
    field = np.fft.irfft2(spectrum, s=big)[:rows, :cols]
    std = field.std()
    return (field / std if std > 0 else field).astype(np.float32)


def axis_coords(
    shape: tuple[int, int], resolution: float, angle_rad: float
) -> tuple[np.ndarray, np.ndarray]:
    """(s, t) in metres of every cell centre, s along heading ``angle_rad``, t to its left.

    The origin is the block centre, so features placed at s = 0 sit in the middle.
    """
    rows, cols = shape
    y = (np.arange(rows) - (rows - 1) / 2) * resolution
    x = (np.arange(cols) - (cols - 1) / 2) * resolution
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    along = x[None, :] * c + y[:, None] * s
    across = -x[None, :] * s + y[:, None] * c
    return along.astype(np.float32), across.astype(np.float32)


def uniform(rng: np.random.Generator, bounds: tuple[float, float]) -> float:
    """A float drawn uniformly from ``bounds`` (lo, hi)."""
    lo, hi = bounds
    return float(rng.uniform(lo, hi)) if hi > lo else float(lo)


def integer(rng: np.random.Generator, bounds: tuple[int, int]) -> int:
    """An int drawn uniformly from the inclusive ``bounds`` (lo, hi)."""
    lo, hi = bounds
    return int(rng.integers(lo, hi + 1))


def smoothstep(x: np.ndarray) -> np.ndarray:
    """3x^2 - 2x^3 on [0, 1], clamped: a soft edge profile."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)
