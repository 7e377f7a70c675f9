"""Scoring models on held-out samples (docs/design.md §8): ``mtrmap evaluate``.

Each sample of one split is scored by every model on the same terrain:

- the student through its MTrMap of the sample's whole tile, made exactly as ``mtrmap map``
  makes it (same hole filling, same unknown policy), read at the sample's cell and heading bin;
- the teacher through the sample's uni-directional patch;
- the geometric baseline through the same patch, with the thresholds that ship with the model
  (its checkpoint's, else its teacher's) or refitted on another dataset's train split.

A model gives no value where the terrain that decides it is unknown: the student where its
map is unknown (the policy of :meth:`mtrmap.mapping.mtrmapper.MTrMapper.map`), the teacher and
the baseline where the patch has an unknown cell. Coverage is the share of samples a model gives
a value; every model is scored on the samples all of them cover, so their numbers compare.
Models that give a probability also get their calibration: the expected calibration error over
10 bins of P(traversable) and the reliability table.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mtrmap.data.dataset import Dataset
from mtrmap.data.patches import sample_uni_patches
from mtrmap.errors import MtrmapError
from mtrmap.evaluation.baseline import (
    checkpoint_baseline,
    describe_splits,
    fit_baseline,
    split_sizes,
    thresholds_of,
)
from mtrmap.fsutil import atomic_write_bytes
from mtrmap.grid import ElevationMap
from mtrmap.mapping.geometric import features
from mtrmap.mapping.mtrmapper import MTrMapper, fill_small_holes
from mtrmap.models.checkpoint import read_meta
from mtrmap.models.registry import load_model
from mtrmap.models.unitrat import predict_traversable
from mtrmap.robot import RobotSpec
from mtrmap.train.distill import teacher_sha256
from mtrmap.train.metrics import binary_metrics, calibration, grouped_accuracy
from mtrmap.viz import save_figure
from mtrmap.viz.calibration import plot_reliability

MODELS = ("teacher", "student", "geometric")


@dataclass(frozen=True)
class SplitSamples:
    """The labelled samples of one split and the terrain the models see.

    cols: the sample table's columns, (N,) each; traversable: (N,) bool labels;
    tiles: {tile index: the tile's elevation map after hole filling}.
    """

    cols: dict[str, np.ndarray]
    traversable: np.ndarray
    tiles: dict[int, ElevationMap]
    fill_holes_cells: int


def load_split(ds: Dataset, split: str, fill_holes_cells: int = 0) -> SplitSamples:
    """The labelled samples of ``split``; a split without any is a clear error."""
    if not split_sizes(ds).get(split):
        raise MtrmapError(
            f"{ds.root} has no samples in split {split!r}; its splits: {describe_splits(ds)}. "
            "Pass --split with one of them"
        )
    s = ds.samples(split)
    keep = s["label"] >= 0
    if not keep.any():
        raise MtrmapError(
            f"all {keep.size} {split!r} samples of {ds.root} are invalid (no label): nothing "
            "to score; `mtrmap info` shows why"
        )
    cols = {k: v[keep] for k, v in s.items()}
    tiles = {}
    for t in np.unique(cols["tile_index"]).tolist():
        emap = ds.tile(t)[0]
        tiles[t] = emap.replace(heights=fill_small_holes(emap.heights, fill_holes_cells)[0])
    return SplitSamples(cols, cols["label"] == 1, tiles, fill_holes_cells)


def score(truth: np.ndarray, pred: np.ndarray, cols: dict) -> dict:
    """Overall metrics plus accuracy per terrain type and per heading bin."""
    m = binary_metrics(truth, pred)
    m["per_terrain"] = grouped_accuracy(truth, pred, cols["kind"])
    m["per_heading"] = grouped_accuracy(truth, pred, cols["direction"])
    return m


def evaluate(
    model_path: str | Path,
    data: str | Path,
    split: str = "test",
    device: str = "cpu",
    json_out: str | Path | None = None,
    precision: str = "fp32",
    teacher: str | Path | None = None,
    baseline_fit: str | Path | None = None,
    fill_holes_cells: int = 0,
    plot: str | Path | None = None,
) -> dict:
    """Coverage, metrics and calibration of a student and/or teacher and the geometric
    baseline on ``split`` of dataset ``data``, all scored on the samples every model covers.

    Args:
        model_path: a student (scored with ``teacher``, or the teacher beside it when that is
            the one it was distilled from) or a teacher checkpoint.
        precision: "bf16" scores the student with bf16 convolutions (the fast mapping path).
        baseline_fit: refit the baseline on this dataset's train split instead of using the
            thresholds the checkpoints carry.
        fill_holes_cells: as ``mtrmap map --fill-holes``: unknown regions up to this many cells
            are filled before any model sees the terrain.
        plot: write a reliability diagram of the models with a probability here (PNG).
    """
    ds = Dataset(data)
    samples = load_split(ds, split, fill_holes_cells)
    models = model_roles(Path(model_path), Path(teacher) if teacher else None)
    baseline, baseline_source = resolve_baseline(models, baseline_fit)
    robot = ds.robot()
    outputs, rates = {}, {}
    if "teacher" in models:
        outputs["teacher"], rates["patches_per_s"] = teacher_outputs(
            models["teacher"], samples, robot, device
        )
    if "student" in models:
        outputs["student"], rates["map_cells_per_s"] = student_outputs(
            models["student"], samples, device, precision
        )
    if baseline is not None:
        outputs["geometric"] = geometric_outputs(baseline, samples, robot)
    results = score_outputs(outputs, samples)
    results.update(split=split, dataset=str(data), models={k: str(v) for k, v in models.items()})
    for name, key in (("teacher", "patches_per_s"), ("student", "map_cells_per_s")):
        if name in results:
            results[name][key] = rates[key]
    if baseline is not None:
        results["geometric"]["thresholds"] = baseline["thresholds"]
        results["geometric"]["fit"] = {k: v for k, v in baseline.items() if k != "thresholds"}
    results["geometric_source"] = baseline_source
    if json_out:
        atomic_write_bytes(Path(json_out), (json.dumps(results, indent=2) + "\n").encode())
    if plot:
        save_reliability_plot(results, Path(plot), f"{data}, {split} split")
    return results


def model_roles(model: Path, teacher: Path | None) -> dict[str, Path]:
    """{"student": ..., "teacher": ...}: the checkpoints to score."""
    kind = read_meta(model).get("kind")
    if kind == "teacher":
        if teacher is not None:
            raise MtrmapError(
                f"{model} is a teacher; --teacher names the teacher of a student --model"
            )
        return {"teacher": model}
    if kind != "student":
        raise MtrmapError(f"{model} is a {kind!r} checkpoint, not a teacher or student")
    if teacher is not None and read_meta(teacher).get("kind") != "teacher":
        raise MtrmapError(f"--teacher {teacher} is not a teacher checkpoint")
    teacher = teacher or teacher_beside(model)
    return {"student": model, **({"teacher": teacher} if teacher else {})}


def teacher_beside(student: Path) -> Path | None:
    """The teacher the student was distilled from, where it sits beside it (the shipped
    model's ``pretrained/teacher``, a pipeline run's ``RUN/teacher/best``); else None."""
    want = read_meta(student).get("teacher_sha256")
    for path in (student.parent / "teacher", student.parent.parent / "teacher" / "best"):
        if (path / "checkpoint.json").is_file() and teacher_sha256(path) == want:
            return path
    return None


def resolve_baseline(models: dict[str, Path], baseline_fit) -> tuple[dict | None, str]:
    """The baseline entry to score, and where it came from (or why there is none)."""
    if baseline_fit:
        cells = read_meta(models["teacher"])["model"]["patch_cells"] if "teacher" in models else 0
        return fit_baseline(baseline_fit, cells), f"refitted on the train split of {baseline_fit}"
    for name in ("student", "teacher"):
        if name in models and (entry := checkpoint_baseline(models[name])) is not None:
            return entry, f"shipped with the {name} {models[name]}"
    paths = [str(p) for p in models.values()]
    where = (
        f"neither {paths[0]} nor {paths[1]} carries"
        if len(paths) == 2
        else f"{paths[0]} carries no"
    )
    return None, (
        f"none: {where} geometric baseline thresholds; pass --baseline-fit DATA (a dataset "
        "with a train split, ideally the model's training data) to fit them"
    )


def teacher_outputs(path: Path, samples: SplitSamples, robot: RobotSpec, device):
    """((N,) P(traversable), NaN where the patch has an unknown cell; patches per second)."""
    model = load_model(path, device)
    patches = sample_patches(samples, read_meta(path)["model"]["patch_cells"], robot)
    known = ~np.isnan(patches).any(axis=(1, 2))
    prob = np.full(len(patches), np.nan, np.float32)
    start = time.perf_counter()
    prob[known] = predict_traversable(model, patches[known], device)
    return prob, int(known.sum()) / max(time.perf_counter() - start, 1e-9)


def student_outputs(path: Path, samples: SplitSamples, device, precision: str):
    """((N,) P(traversable) read from each tile's MTrMap, NaN where the map is unknown;
    map cells per second)."""
    mapper = MTrMapper.from_checkpoint(path, device, precision=precision)
    start = time.perf_counter()
    prob = mapped_outputs(mapper, samples)
    cells = sum(emap.heights.size for emap in samples.tiles.values())
    return prob, cells / max(time.perf_counter() - start, 1e-9)


def mapped_outputs(mapper: MTrMapper, samples: SplitSamples) -> np.ndarray:
    """(N,) P(traversable) of the samples read from ``mapper``'s MTrMap of each tile (holes
    already filled as requested, like `mtrmap map`), NaN where the map is unknown."""
    cols = samples.cols
    prob = np.full(len(samples.traversable), np.nan, np.float32)
    for t, emap in samples.tiles.items():
        sel = cols["tile_index"] == t
        trav = mapper(emap).trav
        prob[sel] = trav[cols["direction"][sel].astype(int), cols["row"][sel], cols["col"][sel]]
    return prob


def geometric_outputs(baseline: dict, samples: SplitSamples, robot: RobotSpec) -> np.ndarray:
    """(N,) 1.0 traversable / 0.0 not, NaN where the patch has an unknown cell."""
    patches = sample_patches(samples, baseline["patch_cells"], robot)
    known = ~np.isnan(patches).any(axis=(1, 2))
    res = next(iter(samples.tiles.values())).resolution
    out = np.full(len(patches), np.nan, np.float32)
    out[known] = thresholds_of(baseline).predict(features(patches[known], res, robot.width_m))
    return out


def sample_patches(samples: SplitSamples, size: int, robot: RobotSpec) -> np.ndarray:
    """(N, size, size) uni-directional patches of the samples (NaN where unknown)."""
    return sample_uni_patches(samples.cols, samples.tiles.__getitem__, size, robot)


def score_outputs(outputs: dict[str, np.ndarray], samples: SplitSamples) -> dict:
    """Coverage of each model, and its metrics on the samples every model covers."""
    n = len(samples.traversable)
    covered = np.logical_and.reduce([np.isfinite(p) for p in outputs.values()])
    results: dict = {
        "samples_total": n,
        "samples_scored": int(covered.sum()),
        "fill_holes_cells": samples.fill_holes_cells,
    }
    if not covered.any():
        shares = ", ".join(f"{k} {np.isfinite(p).mean():.1%}" for k, p in outputs.items())
        raise MtrmapError(
            f"no sample has a value from every model (coverage: {shares}): the terrain around "
            "the samples is unknown; fill small holes first (--fill-holes CELLS, as for "
            "mtrmap map) or evaluate on better-observed terrain"
        )
    truth = samples.traversable[covered]
    cols = {k: v[covered] for k, v in samples.cols.items()}
    for name, p in outputs.items():
        results[name] = score(truth, p[covered] >= 0.5, cols)
        results[name]["coverage"] = float(np.isfinite(p).mean())
        results[name]["samples_covered"] = int(np.isfinite(p).sum())
        if name != "geometric":  # the baseline gives a class, not a probability
            results[name]["calibration"] = calibration(truth, p[covered])
    return results


def save_reliability_plot(results: dict, path: Path, title: str) -> None:
    cals = {k: results[k]["calibration"] for k in MODELS if "calibration" in results.get(k, {})}
    save_figure(plot_reliability(cals, title), path)


def format_table(results: dict) -> str:
    """A plain-text table of the scored models: coverage, metrics on the samples every model
    covers, calibration, and accuracy per terrain type."""
    lines = [
        f"{'model':<10} {'coverage':>9} {'accuracy':>9} {'balanced':>9} "
        f"{'P(trav)':>8} {'R(trav)':>8} {'P(non)':>8} {'R(non)':>8} {'ECE':>6}",
        *(_table_row(name, results[name]) for name in MODELS if name in results),
    ]
    filled = results["fill_holes_cells"]
    lines.append(
        f"scored on the {results['samples_scored']} of {results['samples_total']} "
        f"{results['split']} samples that every model covers"
        + (f" (holes of up to {filled} cells filled)" if filled else "")
    )
    lines.append(f"geometric baseline: {results['geometric_source']}")
    first = next(iter(k for k in ("teacher", "student") if k in results), None)
    if first:
        lines.append(f"label balance: {results[first]['traversable_fraction']:.1%} traversable")
        lines.append("accuracy per terrain type:")
        for kind, m in results[first]["per_terrain"].items():
            geo = results.get("geometric", {}).get("per_terrain", {}).get(kind)
            lines.append(
                f"  {kind:<12} {m['n_samples']:>6}  {first} {m['accuracy']:.1%}"
                + (f"  geometric {geo['accuracy']:.1%}" if geo else "")
            )
    return "\n".join(lines)


def _table_row(name: str, m: dict) -> str:
    pc, ece = m["per_class"], m.get("calibration", {}).get("ece")
    return (
        f"{name:<10} {m['coverage']:>9.1%} {m['accuracy']:>9.2%} {m['balanced_accuracy']:>9.2%} "
        f"{pc['traversable']['precision']:>8.2%} {pc['traversable']['recall']:>8.2%} "
        f"{pc['non_traversable']['precision']:>8.2%} {pc['non_traversable']['recall']:>8.2%} "
        f"{(f'{ece:.3f}' if ece is not None else '-'):>6}"
    )
