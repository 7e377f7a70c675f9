"""Scoring models on held-out samples (DESIGN §8): ``mtrmap evaluate``.

Every scored model sees the same samples of one split: the teacher and the geometric baseline
through the samples' uni-directional patches, the student through the 45 x 45 crop of each
sample's cell and its output for the sample's heading bin. The baseline's thresholds are fitted
on the same dataset's training split.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from mtrmap.checkpoint import read_meta
from mtrmap.data.dataset import Dataset
from mtrmap.errors import MtrmapError
from mtrmap.fsutil import atomic_write_bytes
from mtrmap.mapping.geometric import GeometricThresholds, features, fit_thresholds
from mtrmap.robot import RobotSpec
from mtrmap.train.metrics import binary_metrics, grouped_accuracy


def score(truth: np.ndarray, pred: np.ndarray, cols: dict) -> dict:
    """Overall metrics plus accuracy per terrain type and per heading bin."""
    m = binary_metrics(truth, pred)
    m["per_terrain"] = grouped_accuracy(truth, pred, cols["kind"])
    m["per_heading"] = grouped_accuracy(truth, pred, cols["direction"])
    return m


def fit_geometric(ds: Dataset, robot: RobotSpec, size: int = 27) -> GeometricThresholds:
    """Thresholds fitted on the training split (cached beside the dataset's manifest)."""
    from mtrmap.data.patches import split_patches

    cache = ds.root / "geometric_baseline.json"
    if cache.is_file():
        return GeometricThresholds.load(cache)
    patches, trav, _ = split_patches(ds, "train", size, robot, limit=50_000)
    fitted = fit_thresholds(features(patches, ds.tile(0)[0].resolution, robot.width_m), trav)
    try:
        fitted.save(cache)
    except OSError:
        pass  # a read-only dataset: fit again next time
    return fitted


def evaluate(
    model_path: str | Path,
    data: str | Path,
    split: str = "test",
    device: str = "cpu",
    json_out: str | Path | None = None,
    precision: str = "fp32",
) -> dict:
    """Metrics of the model at ``model_path`` and of the geometric baseline on ``split``.

    ``precision`` "bf16" scores a student with bf16 convolutions (the fast mapping path).
    """
    from mtrmap.data.patches import split_patches

    ds = Dataset(data)
    robot = ds.robot()
    patches, trav, cols = split_patches(ds, split, 27, robot)
    if len(trav) == 0:
        raise MtrmapError(f"{data} has no valid {split} samples")
    results: dict = {"split": split, "dataset": str(data)}
    predictions = _model_predictions(Path(model_path), ds, patches, cols, device, precision)
    for name, (prob, rate) in predictions.items():
        results[name] = score(trav, prob >= 0.5, cols)
        results[name]["patches_per_s"] = rate
    geo = fit_geometric(ds, robot)
    f = features(patches, ds.tile(0)[0].resolution, robot.width_m)
    results["geometric"] = score(trav, geo.predict(f), cols)
    results["geometric"]["thresholds"] = {k: float(v) for k, v in vars(geo).items()}
    if json_out:
        atomic_write_bytes(Path(json_out), (json.dumps(results, indent=2) + "\n").encode())
    return results


def _model_predictions(path: Path, ds, patches, cols, device, precision="fp32") -> dict:
    """{name: (P(traversable) per sample, patches per second)} for a checkpoint."""
    from mtrmap.models.registry import load_model

    meta = read_meta(path)
    model = load_model(path, device)
    if meta["kind"] == "teacher":
        from mtrmap.models.unitrat import predict_traversable

        start = time.perf_counter()
        prob = predict_traversable(model, patches, device)
        return {"teacher": (prob, len(prob) / (time.perf_counter() - start))}
    if meta["kind"] == "student":
        from mtrmap.mapping.patch_predict import student_predictions

        start = time.perf_counter()
        prob = student_predictions(model, ds, cols, device, precision)
        return {"student": (prob, len(prob) / (time.perf_counter() - start))}
    raise MtrmapError(f"{path} is a {meta['kind']!r} checkpoint, not a teacher or student")


def format_table(results: dict) -> str:
    """A plain-text table of the scored models."""
    lines = [
        f"{'model':<10} {'samples':>8} {'accuracy':>9} {'balanced':>9} "
        f"{'P(trav)':>8} {'R(trav)':>8} {'P(non)':>8} {'R(non)':>8} {'patch/s':>9}"
    ]
    for name in ("teacher", "student", "geometric"):
        if name not in results:
            continue
        m = results[name]
        pc = m["per_class"]
        rate = m.get("patches_per_s")
        lines.append(
            f"{name:<10} {m['n_samples']:>8} {m['accuracy']:>9.2%} {m['balanced_accuracy']:>9.2%} "
            f"{pc['traversable']['precision']:>8.2%} {pc['traversable']['recall']:>8.2%} "
            f"{pc['non_traversable']['precision']:>8.2%} {pc['non_traversable']['recall']:>8.2%} "
            f"{(f'{rate:.0f}' if rate else '-'):>9}"
        )
    first = next(iter(k for k in ("teacher", "student") if k in results), None)
    if first:
        lines.append(f"label balance: {results[first]['traversable_fraction']:.1%} traversable")
        lines.append("accuracy per terrain type:")
        for kind, m in results[first]["per_terrain"].items():
            geo = results["geometric"]["per_terrain"][kind]["accuracy"]
            lines.append(
                f"  {kind:<12} {m['n_samples']:>6}  {first} {m['accuracy']:.1%}  "
                f"geometric {geo:.1%}"
            )
    return "\n".join(lines)
