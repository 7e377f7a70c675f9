"""Temperature scaling of the student (Guo et al. 2017): one scalar T, fitted on the validation
split, so that P(traversable) means what it says.

The student's P for heading k is sigmoid(d_k) with d_k the difference of its two logits; the
calibrated P is sigmoid(d_k / T). T keeps every decision at P = 0.5 (and so accuracy) as it is;
it only moves confidence. It is fitted by minimising the negative log-likelihood of the
validation labels, stored in the checkpoint (``temperature``) and applied by
:class:`~mtrmap.mapping.mtrmapper.MTrMapper` for every backend.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.optimize import minimize_scalar

from mtrmap.data.dataset import Dataset
from mtrmap.models.checkpoint import read_meta, write_meta
from mtrmap.train.metrics import calibration, scores_at

TEMPERATURE_KEY = "temperature"
BOUNDS = (0.2, 10.0)


def _logit(prob: np.ndarray) -> np.ndarray:
    """(N,) float64 logits of float32 probabilities, clipped where float32 saturates."""
    p = np.clip(np.asarray(prob, np.float64), 1e-7, 1 - 1e-7)
    return np.log(p / (1 - p))


def fit_temperature(truth: np.ndarray, prob: np.ndarray) -> float:
    """The T in :data:`BOUNDS` that minimises the NLL of ``truth`` (N,) bool under
    sigmoid(logit(prob) / T); ``prob`` (N,) uncalibrated P (finite)."""
    d = _logit(prob)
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
    from mtrmap.evaluation.baseline import split_sizes
    from mtrmap.evaluation.evaluate import load_split, student_outputs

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
    write_meta(student, {**meta, TEMPERATURE_KEY: entry})
    return entry


def apply_temperature(prob: np.ndarray, t: float) -> np.ndarray:
    """sigmoid(logit(prob) / t) (numpy), for probabilities computed at T = 1."""
    p = np.clip(np.asarray(prob, np.float64), 1e-12, 1 - 1e-12)
    return (1 / (1 + np.exp(-np.log(p / (1 - p)) / t))).astype(np.float32)


# --- the unseen penalty -------------------------------------------------------------------
#
# On a lidar map a mask-input student is right as often as on the clean terrain where it
# says "not traversable", but falsely traversable more often (shadows and gaps hide what would
# stop the robot); its probabilities stay calibrated on average, so temperature scaling does
# not move the decision. A robot should not be exposed to more false "go" because its map has
# gaps. The penalty b takes b * (1 - observed) logits off a partly seen cell (observed: the
# share of its footprint that was seen, data/observed.py). It is the larger of two values
# fitted on the validation lidar maps:
#
# - the safety b: the smallest b with which they are falsely traversable no more often than the
#   same model on the clean tiles, counted both at the same samples and over the whole split,
#   whichever is lower. The samples a lidar sees well, near its trajectories, can be harder or
#   easier than the split (on v0.4's validation split the clean map says "go" at 20.0 % of the
#   seen non-traversable samples and at 17.8 % of all; on its test split at 12.5 % of all), and
#   a robot is promised no more false "go" than on complete maps;
# - the balanced b: the b at which the lidar maps' decisions have their best balanced accuracy.
#   Decisions on partly seen cells are their own operating point; where the best one is more
#   conservative than the safety b, keeping the safety b would give away both safety and
#   balanced accuracy. A safety b fitted exactly on ten validation tiles also undershoots on
#   other tiles more often than not (README "The unseen penalty").
#
# Complete maps do not change away from their edge.

UNSEEN_KEY = "unseen_penalty"
UNSEEN_LIDARS = ("vlp16", "os1-32")


def fit_unseen_penalty(
    truth: np.ndarray, prob: np.ndarray, observed: np.ndarray, target: float
) -> float:
    """The smallest b >= 0 with which the false-traversable rate of ``prob`` (N,) P at b = 0,
    after P -> sigmoid(logit P - b (1 - observed)), is at most ``target``; ``truth`` (N,) bool,
    ``observed`` (N,) share in [0, 1]. Exact: a non-traversable sample stays falsely traversable
    while b <= logit(P) / (1 - observed)."""
    non = ~np.asarray(truth, bool)
    z, u = _logit(prob)[non], (1 - np.asarray(observed, np.float64))[non]
    if not len(z):
        return 0.0
    allowed = int(np.floor(target * len(z) + 1e-9))  # false "go" the target allows
    stuck = int(((u <= 0) & (z >= 0)).sum())  # fully seen: no penalty moves these
    movable = np.sort(z[(u > 0) & (z >= 0)] / u[(u > 0) & (z >= 0)])[::-1]
    keep = max(allowed - stuck, 0)  # movable samples that may stay falsely traversable
    if keep >= len(movable):
        return 0.0
    return float(np.nextafter(movable[keep], np.inf))  # just above the (keep+1)-th largest


def most_balanced_penalty(truth: np.ndarray, prob: np.ndarray, observed: np.ndarray) -> float:
    """The smallest b >= 0 at which "P >= 0.5" after P -> sigmoid(logit P - b (1 - observed))
    has the highest balanced accuracy on ``truth`` (N,) bool (``prob``, ``observed`` as in
    :func:`fit_unseen_penalty`). A sample with logit z >= 0 and unseen share u > 0 stays "go"
    while b <= z / u, so balanced accuracy only changes just past those values: the count over
    them is exact. The chosen b is then checked as the mapper computes it, in float32, and
    moved up by a relative 1e-6 while rounding keeps the sample that switches there on the
    wrong side (as :func:`choose_unseen_penalty` does for the safety b)."""
    y = np.asarray(truth, bool)
    z, u = _logit(prob), 1 - np.asarray(observed, np.float64)
    if y.all() or not y.any():
        return 0.0
    movable = (z >= 0) & (u > 0)
    fixed = (z >= 0) & (u <= 0)  # "go" at every b
    candidates = np.concatenate([[0.0], np.nextafter(np.sort(z[movable] / u[movable]), np.inf)])

    def go_rate(cls: bool) -> np.ndarray:  # share of class ``cls`` called "go" at each candidate
        k = np.sort(z[movable & (y == cls)] / u[movable & (y == cls)])
        go = fixed[y == cls].sum() + len(k) - np.searchsorted(k, candidates, side="left")
        return go / (y == cls).sum()

    balanced = (go_rate(True) + 1 - go_rate(False)) / 2
    i = int(np.argmax(balanced))
    if i == 0:
        return 0.0
    best = balanced[i]
    return _raised(
        float(candidates[i]),
        lambda b: balanced_after(y, prob, observed, b) >= best - 1e-12,
        1e-6,
        1e-12,
    )


def _raised(b: float, holds, rel: float, step: float) -> float:
    """``b``, raised by ``b * rel + step`` at a time (at most 100 times) until ``holds(b)``: a
    b fitted exactly in float64 checked as the mapper applies it, in float32."""
    for _ in range(100):
        if holds(b):
            break
        b = b * (1 + rel) + step
    return b


def balanced_after(truth: np.ndarray, prob: np.ndarray, observed: np.ndarray, b: float) -> float:
    """Balanced accuracy of "P >= 0.5" after the penalty b, computed as the mapper does."""
    return scores_at(truth, penalised(prob, observed, b))["balanced_accuracy"]


def choose_unseen_penalty(
    truth: np.ndarray, prob: np.ndarray, observed: np.ndarray, target: float
) -> tuple[float, float, float]:
    """(b, safety b, balanced b): the penalty the mapper applies, the larger of the smallest b
    whose false-traversable rate is at most ``target`` (:func:`fit_unseen_penalty`, checked as
    the mapper computes, in float32) and :func:`most_balanced_penalty`."""
    safe = fit_unseen_penalty(truth, prob, observed, target)
    if safe > 0:
        safe = _raised(safe, lambda b: _false_rate(truth, prob, observed, b) <= target, 1e-4, 1e-6)
    balanced = most_balanced_penalty(truth, prob, observed)
    return max(safe, balanced), safe, balanced


def attach_unseen_penalty(
    student: Path,
    data: Path,
    split: str = "val",
    lidars: tuple[str, ...] = UNSEEN_LIDARS,
    refit: bool = False,
    note: str | None = None,
) -> dict:
    """Fit the unseen penalty of a mask-input student on lidar maps of ``split``'s tiles
    (:mod:`mtrmap.evaluation.sensor_eval`'s scans, every lidar of ``lidars``) and store it in
    its ``checkpoint.json`` (unless it carries one and not ``refit``; ``note``, e.g. why it was
    refitted, is stored with it and printed on the model card); empty for clean-map students
    and datasets without that split."""
    from mtrmap.evaluation.baseline import split_sizes
    from mtrmap.mapping.mtrmapper import MTrMapper

    student = Path(student)
    meta = read_meta(student)
    if not meta.get("model", {}).get("mask_input") or (UNSEEN_KEY in meta and not refit):
        return meta.get(UNSEEN_KEY, {})
    ds = Dataset(data)
    if not split_sizes(ds).get(split):
        return {}
    mapper = MTrMapper.from_checkpoint(student, unseen_penalty=0.0)
    seen, samples, clean_all = split_decisions(mapper, ds, split, lidars)
    truth, prob, observed = seen["truth"], seen["prob"], seen["observed"]
    target, same, whole = unseen_target(truth, seen["clean"], samples.traversable, clean_all)
    b, safe, balanced = choose_unseen_penalty(truth, prob, observed, target)
    entry = {
        "value": b,
        "rule": "the larger of the safety and the balanced penalty",
        "safety_value": safe,
        "balanced_value": balanced,
        "fitted_on": f"{split} split of {data}, lidar maps ({', '.join(lidars)})",
        "samples": int(len(truth)),
        "clean_false_traversable_rate": target,
        "clean_false_traversable_rate_same_samples": same,
        "clean_false_traversable_rate_split": whole,
        "false_traversable_rate_before": float((prob[~truth] >= 0.5).mean()),
        "false_traversable_rate_after": _false_rate(truth, prob, observed, b),
        "balanced_accuracy_before": balanced_after(truth, prob, observed, 0.0),
        "balanced_accuracy_after": balanced_after(truth, prob, observed, b),
    }
    if note:
        entry["note"] = note
    write_meta(student, {**meta, UNSEEN_KEY: entry})
    return entry


def split_decisions(
    mapper, ds: Dataset, split: str, lidars: tuple[str, ...] = UNSEEN_LIDARS, scan_seed: int = 0
) -> tuple[dict[str, np.ndarray], object, np.ndarray]:
    """(:func:`lidar_decisions` of ``split``'s scans, the split's samples
    (:func:`~mtrmap.evaluation.evaluate.load_split`) and ``mapper``'s P (N,) on their clean
    tiles)."""
    from mtrmap.evaluation.evaluate import load_split, mapped_outputs

    samples = load_split(ds, split)
    clean = mapped_outputs(mapper, samples)
    seen = lidar_decisions(mapper, samples, clean, lidars, ds.robot(), scan_seed)
    return seen, samples, clean


def lidar_decisions(
    mapper, samples, clean: np.ndarray, lidars: tuple[str, ...], robot, scan_seed: int = 0
) -> dict[str, np.ndarray]:
    """Every observed sample of :mod:`mtrmap.evaluation.sensor_eval`'s scans of ``samples``'
    tiles (each lidar of ``lidars``, scans seeded by ``scan_seed``) where both maps give a value:
    (n,) arrays ``truth``, ``prob`` (``mapper``'s P on the lidar map, as it maps it),
    ``clean`` (its P on the clean tile, from ``clean`` (N,)), ``observed`` (footprint share
    seen), ``tile`` and ``lidar`` (index into ``lidars``)."""
    from mtrmap.evaluation.sensor_eval import SensorEvalConfig, lidar_samples
    from mtrmap.sensing.lidar import lidar_preset

    cfg = SensorEvalConfig(seed=scan_seed)
    parts = {k: [] for k in ("truth", "prob", "clean", "observed", "tile", "lidar")}
    for i, lidar in enumerate(lidars):
        for scan in lidar_samples(samples, lidar_preset(lidar), cfg, robot, f"{lidar} scans"):
            d, r, c = scan.where
            prob = mapper.map(scan.heights).mtrmap.trav[d, r, c]
            seen = (scan.observed >= cfg.observed_threshold) & np.isfinite(prob)
            seen &= np.isfinite(clean[scan.sel])
            n = int(seen.sum())
            for key, value in (
                ("truth", samples.traversable[scan.sel][seen]),
                ("prob", prob[seen]),
                ("clean", clean[scan.sel][seen]),
                ("observed", scan.observed[seen]),
                ("tile", np.full(n, scan.tile)),
                ("lidar", np.full(n, i)),
            ):
                parts[key].append(value)
    return {k: np.concatenate(v) for k, v in parts.items()}


def unseen_target(
    truth_seen: np.ndarray, clean_seen: np.ndarray, truth: np.ndarray, clean: np.ndarray
) -> tuple[float, float, float]:
    """(target, rate at the same samples, rate over the split): the false-traversable rate the
    lidar maps may have, the lower of the clean-map model's rate at the samples the lidar saw
    (``truth_seen``, ``clean_seen`` (n,)) and over the whole split (``truth``, ``clean`` (N,),
    P NaN where the map had no value)."""
    same = float((clean_seen[~truth_seen] >= 0.5).mean()) if (~truth_seen).any() else 0.0
    non = ~np.asarray(truth, bool) & np.isfinite(clean)
    whole = float((clean[non] >= 0.5).mean()) if non.any() else same
    return min(same, whole), same, whole


def penalised(prob, observed, b) -> np.ndarray:
    """(N,) P after the penalty b, in float32 as the mapper applies it."""
    from mtrmap.mapping.mtrmapper import penalise_unseen

    p = np.asarray(prob, np.float32)[None, None].copy()
    penalise_unseen(p, np.asarray(observed, np.float32)[None, None], b)
    return p[0, 0]


def _false_rate(truth, prob, observed, b) -> float:
    p = penalised(prob, observed, b)
    return float((p[~truth] >= 0.5).mean()) if (~truth).any() else float("nan")
