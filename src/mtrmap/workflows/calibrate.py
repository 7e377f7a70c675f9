"""Temperature scaling of the student (Guo et al. 2017): one scalar T, fitted on the validation
split, so that P(traversable) means what it says.

The student's P for heading k is sigmoid(d_k) with d_k the difference of its two logits; the
calibrated P is sigmoid(d_k / T). T keeps every decision at P = 0.5 (and so accuracy) as it is;
it only moves confidence. It is fitted by minimising the negative log-likelihood of the
validation labels, stored in the checkpoint (``temperature``) and applied by
:class:`~mtrmap.mapping.mtrmapper.MTrMapper` for every backend.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from scipy.optimize import minimize_scalar

from mtrmap.checkpoint import META, read_meta
from mtrmap.data.dataset import Dataset
from mtrmap.fsutil import atomic_write_bytes
from mtrmap.train.metrics import calibration

TEMPERATURE_KEY = "temperature"
BOUNDS = (0.2, 10.0)


def fit_temperature(truth: np.ndarray, prob: np.ndarray) -> float:
    """The T in :data:`BOUNDS` that minimises the NLL of ``truth`` (N,) bool under
    sigmoid(logit(prob) / T); ``prob`` (N,) uncalibrated P (finite)."""
    p = np.clip(np.asarray(prob, np.float64), 1e-7, 1 - 1e-7)
    d = np.log(p / (1 - p))
    y = np.asarray(truth, bool)

    def nll(t: float) -> float:
        z = d / t
        # -log sigmoid(z) = softplus(-z), stable for either sign
        return float(np.mean(np.where(y, np.logaddexp(0, -z), np.logaddexp(0, z))))

    return float(minimize_scalar(nll, bounds=BOUNDS, method="bounded").x)


def attach_temperature(student: Path, data: Path, split: str = "val") -> dict:
    """Fit T on ``split`` of the student's dataset and store it in its ``checkpoint.json``
    (unless it carries one already); returns the entry with the ECE before and after (empty
    when the dataset has no such split)."""
    from mtrmap.workflows.baseline import split_sizes
    from mtrmap.workflows.evaluate import load_split, student_outputs

    student = Path(student)
    meta = read_meta(student)
    if TEMPERATURE_KEY in meta:
        return meta[TEMPERATURE_KEY]
    ds = Dataset(data)
    if not split_sizes(ds).get(split):
        print(f"no {split} samples in {data}: the student keeps temperature 1 (uncalibrated)")
        return {}
    samples = load_split(ds, split)
    prob, _ = student_outputs(student, samples, "cpu", "fp32")
    known = np.isfinite(prob)
    truth, prob = samples.traversable[known], prob[known]
    t = fit_temperature(truth, prob)
    calibrated = apply_temperature(prob, t)
    entry = {
        "value": t,
        "fitted_on": f"{split} split of {data}",
        "samples": int(known.sum()),
        "ece_before": calibration(truth, prob)["ece"],
        "ece_after": calibration(truth, calibrated)["ece"],
    }
    text = json.dumps({**meta, TEMPERATURE_KEY: entry}, indent=2) + "\n"
    atomic_write_bytes(student / META, text.encode())
    return entry


def apply_temperature(prob: np.ndarray, t: float) -> np.ndarray:
    """sigmoid(logit(prob) / t) (numpy), for probabilities computed at T = 1."""
    p = np.clip(np.asarray(prob, np.float64), 1e-12, 1 - 1e-12)
    return (1 / (1 + np.exp(-np.log(p / (1 - p)) / t))).astype(np.float32)
