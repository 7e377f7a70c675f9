"""The geometric baseline's thresholds as part of a model (docs/design.md §8).

They are fitted on the training split of the model's own dataset and carried in its
checkpoint's metadata, so ``mtrmap evaluate`` scores the baseline the model shipped with on
any dataset, also one without a training split. ``checkpoint.json`` holds::

    "geometric_baseline": {
        "thresholds": {"pitch_up", "pitch_down", "roll_max" (rad), "step_max_m",
                       "roughness_max_m" (m)},
        "fitted_on": sha256 of the dataset's manifest.json, "split": "train",
        "samples": training patches used, "patch_cells": patch side, "sample_limit",
        "robot": robot name, "fit_version"}

A fit is cached under :func:`mtrmap.fsutil.user_cache_dir`, keyed by everything it depends on,
never in the dataset folder, whose files are checksummed.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from mtrmap.data.dataset import Dataset
from mtrmap.data.patches import split_patches
from mtrmap.errors import MtrmapError
from mtrmap.fsutil import atomic_write_bytes, user_cache_dir
from mtrmap.mapping.geometric import GeometricThresholds, features, fit_thresholds
from mtrmap.models.checkpoint import read_meta, write_meta
from mtrmap.models.unitrat import UniTraTConfig
from mtrmap.robot import PRESET_TOKEN_PATCH, RobotSpec, robot_record_dict, teacher_patch_for
from mtrmap.train.teacher import manifest_sha256

BASELINE_KEY = "geometric_baseline"
FIT_VERSION = 1  # bump when features() or fit_thresholds() change what a fit returns
SAMPLE_LIMIT = 50_000  # training patches a fit uses at most (a fixed random subset)


def split_sizes(ds: Dataset) -> dict[str, int]:
    """{split: samples} of the splits that have any, from the dataset's manifest."""
    return {s: c["samples"] for s, c in ds.manifest["counts"].items() if c["samples"]}


def describe_splits(ds: Dataset) -> str:
    """The dataset's splits for a message, e.g. "test (96 samples)"."""
    sizes = split_sizes(ds)
    text = ", ".join(f"{s} ({n} samples)" for s, n in sizes.items()) or "no samples at all"
    if ds.unsimulated_splits:  # tiles listed, shards not made (mtrmap simulate --only-splits)
        text += f"; listed but not simulated: {', '.join(ds.unsimulated_splits)}"
    return text


def thresholds_of(entry: dict) -> GeometricThresholds:
    """The thresholds of a ``geometric_baseline`` entry."""
    return GeometricThresholds(**entry["thresholds"])


def checkpoint_baseline(checkpoint: Path) -> dict | None:
    """The ``geometric_baseline`` entry of a checkpoint, or None when it carries none."""
    return read_meta(checkpoint).get(BASELINE_KEY)


def default_patch_cells(robot: RobotSpec, resolution_m: float) -> int:
    """The teacher patch the tiny, release and robot presets give ``robot``
    (:func:`mtrmap.workflows.pipeline.with_robot` with their 27 cells and 5-cell tokens), grown
    to hold a larger robot's sweep (37 for MRover at 0.04 m). A teacher of another patch (the
    paper preset's) passes its own ``patch_cells``."""
    needed = teacher_patch_for(robot, resolution_m, PRESET_TOKEN_PATCH)
    return max(UniTraTConfig().patch_cells, needed)


def fit_baseline(
    data: str | Path,
    patch_cells: int = 0,
    limit: int = SAMPLE_LIMIT,
    exclude_kinds: tuple[str, ...] = (),
) -> dict:
    """A ``geometric_baseline`` entry fitted on ``data``'s training split (cached).

    ``patch_cells``: side of the uni-directional patches (0 = the patch the pipeline gives the
    dataset's robot a teacher: the preset's 27, or more for a robot whose sweep needs it,
    :func:`default_patch_cells`);
    ``exclude_kinds``: fitted without the samples whose patch reaches these terrain kinds, as a
    leave-kind-out teacher is trained (:func:`mtrmap.data.patches.near_kinds`).
    Raises MtrmapError when the dataset has no training samples.
    """
    ds = Dataset(data)
    if not split_sizes(ds).get("train"):
        raise MtrmapError(
            f"cannot fit the geometric baseline on {data}: it has no training samples (its "
            f"splits: {describe_splits(ds)}). The thresholds are fitted on a train split: give "
            "a dataset that has one, such as the model's own training data, or leave "
            "--baseline-fit out to use the thresholds that ship with the model"
        )
    robot = ds.robot()
    patch_cells = patch_cells or default_patch_cells(robot, ds.manifest["tiles"][0]["resolution"])
    key = {
        "dataset_sha256": manifest_sha256(ds.root),
        "patch_cells": patch_cells,
        "robot": robot_record_dict(robot),
        "sample_limit": limit,
        "fit_version": FIT_VERSION,
    }
    if exclude_kinds:  # absent otherwise, so the caches of earlier fits stay valid
        key["exclude_kinds"] = sorted(exclude_kinds)
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()
    cache = user_cache_dir() / "geometric_baseline" / f"{digest[:32]}.json"
    if cache.is_file():
        cached = json.loads(cache.read_text())
        if cached.get("key") == key:
            return cached["entry"]
    entry = _fit(ds, robot, patch_cells, limit, tuple(exclude_kinds))
    entry["fitted_on"] = key["dataset_sha256"]
    try:
        atomic_write_bytes(cache, json.dumps({"key": key, "entry": entry}, indent=2).encode())
    except OSError:
        pass  # an unwritable cache only means fitting again next time
    return entry


def _fit(ds: Dataset, robot, patch_cells: int, limit: int, exclude_kinds=()) -> dict:
    patches, trav, _ = split_patches(ds, "train", patch_cells, robot, limit, exclude_kinds)
    known = ~np.isnan(patches).any(axis=(1, 2))  # as evaluation: no value where terrain unknown
    if not known.any():
        raise MtrmapError(
            f"{ds.root} has no labelled training sample on fully known terrain to fit the "
            "geometric baseline on; simulate more samples or use another dataset"
        )
    f = features(patches[known], ds.tile(0)[0].resolution, robot.width_m)
    fitted = fit_thresholds(f, trav[known])
    return {
        "thresholds": {k: float(v) for k, v in vars(fitted).items()},
        "split": "train",
        "samples": int(known.sum()),
        "patch_cells": patch_cells,
        "sample_limit": limit,
        "robot": robot.name,
        "fit_version": FIT_VERSION,
        **({"exclude_kinds": sorted(exclude_kinds)} if exclude_kinds else {}),
    }


def attach_baseline(checkpoint: Path, data: str | Path, patch_cells: int = 0) -> dict:
    """Fit the baseline on the checkpoint's own training data ``data`` and store it in its
    ``checkpoint.json``, unless it carries one already; returns the entry.

    Raises MtrmapError when ``data`` is not the dataset the checkpoint was trained on.
    """
    checkpoint = Path(checkpoint)
    meta = read_meta(checkpoint)
    if BASELINE_KEY in meta:
        return meta[BASELINE_KEY]
    sha = manifest_sha256(Path(data))
    if meta.get("dataset_sha256") not in (None, sha):
        raise MtrmapError(
            f"{checkpoint} was trained on dataset {meta['dataset_sha256'][:12]}, but {data} is "
            f"{sha[:12]}: the baseline shipped with a model is fitted on that model's training "
            "data; pass the dataset it was trained on"
        )
    entry = fit_baseline(data, patch_cells or meta.get("model", {}).get("patch_cells", 0))
    write_meta(checkpoint, {**meta, BASELINE_KEY: entry})
    return entry
