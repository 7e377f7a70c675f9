"""The geometric baseline: slope, step and roughness thresholds over the robot's footprint.

The classic hand-crafted approach (as in ETH's traversability_estimation filters), computed on
the same uni-directional patches the teacher sees, with thresholds fitted on the training split
to maximise balanced accuracy. It gives every accuracy figure a non-learned reference.

Features per patch (heading frame, u forward, v left), over the cells the body sweeps:
``pitch`` = signed slope along the heading (rad, uphill > 0) and ``roll`` = |slope| across it,
from a least-squares plane; ``step`` = the largest height difference between neighbouring cells
(m); ``roughness`` = the standard deviation of the residual from the plane (m).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

FEATURES = ("pitch", "roll", "step", "roughness")


def footprint_mask(size: int, resolution: float, width_m: float) -> np.ndarray:
    """(size, size) bool: patch rows within half the robot width of the centre line."""
    v = (np.arange(size) - (size - 1) / 2) * resolution
    return np.broadcast_to((np.abs(v) <= width_m / 2 + 1e-9)[:, None], (size, size))


def features(patches: np.ndarray, resolution: float, width_m: float) -> dict[str, np.ndarray]:
    """The four features of N uni-directional patches (N, size, size) in metres."""
    n, size, _ = patches.shape
    mask = footprint_mask(size, resolution, width_m)
    idx = (np.arange(size) - (size - 1) / 2) * resolution
    u = np.broadcast_to(idx[None, :], (size, size))[mask]
    v = np.broadcast_to(idx[:, None], (size, size))[mask]
    design = np.stack([np.ones_like(u), u, v], axis=1)  # (M, 3)
    z = patches[:, mask].astype(np.float64)  # (N, M)
    z = np.nan_to_num(z - np.nanmean(z, axis=1, keepdims=True))
    coef, *_ = np.linalg.lstsq(design, z.T, rcond=None)  # (3, N)
    residual = z - (design @ coef).T
    rows = np.nonzero(mask[:, 0])[0]
    sub = patches[:, rows[0] : rows[-1] + 1, :]
    step = np.maximum(
        np.nanmax(np.abs(np.diff(sub, axis=2)), axis=(1, 2)),
        np.nanmax(np.abs(np.diff(sub, axis=1)), axis=(1, 2)),
    )
    return {
        "pitch": np.arctan(coef[1]),
        "roll": np.abs(np.arctan(coef[2])),
        "step": step,
        "roughness": residual.std(axis=1),
    }


@dataclass(frozen=True)
class GeometricThresholds:
    """A patch is traversable iff -pitch_down < pitch < pitch_up, roll < roll_max,
    step < step_max_m and roughness < roughness_max_m (radians and metres)."""

    pitch_up: float = np.radians(30)
    pitch_down: float = np.radians(30)
    roll_max: float = np.radians(30)
    step_max_m: float = 0.1
    roughness_max_m: float = 0.05

    def predict(self, f: dict[str, np.ndarray]) -> np.ndarray:
        """(N,) bool: traversable."""
        return (
            (f["pitch"] < self.pitch_up)
            & (f["pitch"] > -self.pitch_down)
            & (f["roll"] < self.roll_max)
            & (f["step"] < self.step_max_m)
            & (f["roughness"] < self.roughness_max_m)
        )

    def save(self, path: Path) -> None:
        path.write_text(json.dumps({k: float(v) for k, v in asdict(self).items()}, indent=2))

    @classmethod
    def load(cls, path: Path) -> GeometricThresholds:
        return cls(**json.loads(path.read_text()))


def balanced_accuracy(truth: np.ndarray, pred: np.ndarray) -> float:
    """Mean of the recalls of the two classes (truth, pred: bool traversable)."""
    recalls = [(pred[truth == c] == c).mean() for c in (True, False) if (truth == c).any()]
    return float(np.mean(recalls))


def fit_thresholds(
    f: dict[str, np.ndarray], traversable: np.ndarray, rounds: int = 3
) -> GeometricThresholds:
    """Coordinate ascent over quantile grids of each feature, maximising balanced accuracy."""
    names = ("pitch_up", "pitch_down", "roll_max", "step_max_m", "roughness_max_m")
    source = {
        "pitch_up": f["pitch"],
        "pitch_down": -f["pitch"],
        "roll_max": f["roll"],
        "step_max_m": f["step"],
        "roughness_max_m": f["roughness"],
    }
    current = {n: float(np.nanmax(source[n])) + 1e-6 for n in names}
    for _ in range(rounds):
        for name in names:
            grid = np.unique(np.nanquantile(source[name], np.linspace(0.02, 1.0, 50))) + 1e-9
            scores = []
            for value in grid:
                trial = GeometricThresholds(**{**current, name: float(value)})
                scores.append(balanced_accuracy(traversable, trial.predict(f)))
            current[name] = float(grid[int(np.argmax(scores))])
    return GeometricThresholds(**current)
