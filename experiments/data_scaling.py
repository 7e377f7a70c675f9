"""Is the teacher short of data? Its test balanced accuracy, and its margin over the geometric
baseline fitted on the same training tiles, against the number of training tiles.

    python experiments/data_scaling.py --data runs/v04rel/data --out runs/scale
        [--fractions 0.25,0.5,1] [--compute 1,2] [--full RUN/teacher] [--json FILE]

For each fraction f, a view of the dataset keeps a share f of its training tiles (drawn once
with seed 0, so each smaller set is part of every larger one) and all of its validation and
test tiles; the view's folder links to the dataset's tiles and shards and writes only its own
manifest. A teacher is trained on it with the release preset's recipe at **equal compute**:
the preset's epochs divided by f, so that every run takes the same optimiser steps and only
the terrain it learns from differs. The geometric baseline's thresholds are fitted on the
same training tiles (the margin of issue 15 is defined against that baseline). Both are scored
on the full test split at P >= 0.5 (the baseline at its fitted thresholds).

``--compute`` adds runs on the whole dataset at multiples of that compute (the preset's epochs
times c), to tell a teacher short of data from one short of training.

``--full`` reuses a teacher already trained with the release recipe on the whole dataset for
f = 1 (the shipped teacher's run) instead of training it again. Runs resume (a finished one is
only scored again). The line through (log2 training samples, margin) is printed with the
training samples it would need for a +5 point margin: an extrapolation from a few points, a
guide to the simulation budget, not a promise.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from mtrmap.config import from_dict  # noqa: E402
from mtrmap.data.dataset import Dataset  # noqa: E402
from mtrmap.evaluation.baseline import fit_baseline  # noqa: E402
from mtrmap.evaluation.evaluate import geometric_outputs, load_split, teacher_outputs  # noqa: E402
from mtrmap.fsutil import atomic_write_bytes  # noqa: E402
from mtrmap.hardware import machine_summary  # noqa: E402
from mtrmap.presets import stage  # noqa: E402
from mtrmap.train.metrics import calibration, scores_at  # noqa: E402
from mtrmap.train.teacher import TeacherConfig, train_teacher  # noqa: E402

MARGIN_AIM = 0.05  # issue 15: the student beats the fitted baseline by >= 5 points


def tile_subset(src: Path, dst: Path, fraction: float, seed: int = 0) -> Path:
    """A dataset view in ``dst`` with a share ``fraction`` of ``src``'s training tiles (a
    prefix of one seeded permutation) and every val and test tile. The dropped training tiles
    keep their index (samples refer to tiles by it) but get split ``unused`` and no shards."""
    manifest = json.loads((src / "manifest.json").read_text())
    train = [t["index"] for t in manifest["tiles"] if t["split"] == "train"]
    order = np.random.default_rng(seed).permutation(train)
    keep = set(order[: max(1, round(fraction * len(train)))].tolist())
    for t in manifest["tiles"]:
        if t["split"] == "train" and t["index"] not in keep:
            t["split"] = "unused"
    manifest["shards"] = [
        s for s in manifest["shards"] if s["split"] != "train" or s["tile_index"] in keep
    ]
    counts = {"traversable": 0, "non_traversable": 0, "invalid": 0, "samples": 0}
    for s in manifest["shards"]:
        if s["split"] == "train":
            counts["samples"] += s["samples"]
            for k in ("traversable", "non_traversable", "invalid"):
                counts[k] += s["counts"][k]
    manifest["counts"]["train"] = counts
    manifest["subset_of"] = {"dataset": str(src), "train_tiles": sorted(keep), "seed": seed}
    dst.mkdir(parents=True, exist_ok=True)
    for folder in ("tiles", "shards"):
        if not (dst / folder).exists():
            (dst / folder).symlink_to((src / folder).resolve(), target_is_directory=True)
    atomic_write_bytes(dst / "manifest.json", (json.dumps(manifest, indent=1) + "\n").encode())
    return dst


def train_at_compute(data: Path, out: Path, fraction: float, compute: float = 1.0) -> Path:
    """The release recipe's teacher on ``data`` for the preset's epochs x ``compute`` /
    ``fraction`` (trained, or resumed to the end); its best checkpoint."""
    cfg = from_dict(TeacherConfig, stage("release", "teacher"), where="release preset")
    epochs = max(1, round(cfg.train.epochs * compute / fraction))
    train_teacher(data, out, replace(cfg, train=replace(cfg.train, epochs=epochs)))
    return out / "best"


def score(teacher: Path, view: Path, test, robot) -> dict:
    """Teacher and baseline (fitted on ``view``'s train split) on the test samples."""
    p = teacher_outputs(teacher, test, robot, "cpu")[0]
    geometric = geometric_outputs(fit_baseline(view), test, robot)
    t, g = scores_at(test.traversable, p), scores_at(test.traversable, geometric)
    return {
        "teacher_accuracy": t["accuracy"],
        "teacher_balanced": t["balanced_accuracy"],
        "teacher_false_go": t["false_traversable_rate"],
        "teacher_ece": calibration(test.traversable, p)["ece"],
        "geometric_balanced": g["balanced_accuracy"],
        "margin": t["balanced_accuracy"] - g["balanced_accuracy"],
    }


def extrapolate(rows: list[dict]) -> tuple[float, float]:
    """(margin gained per doubling of the training samples, training samples at which the
    least-squares line through (log2 samples, margin) reaches the aim; inf if it never does)."""
    x = np.log2([r["train_samples"] for r in rows])
    y = np.array([r["margin"] for r in rows])
    slope, intercept = np.polyfit(x, y, 1)
    need = 2 ** ((MARGIN_AIM - intercept) / slope) if slope > 0 else float("inf")
    return float(slope), float(need)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, required=True, help="the full dataset")
    parser.add_argument("--out", type=Path, required=True, help="folder for the views and runs")
    parser.add_argument("--fractions", default="0.25,0.5,1", help="shares of the training tiles")
    parser.add_argument(
        "--compute", default="1", help="multiples of the preset's compute, on the whole data"
    )
    parser.add_argument("--full", type=Path, help="a release-recipe teacher run on all of --data")
    parser.add_argument("--json", type=Path, help="write the rows here")
    args = parser.parse_args()
    fractions = sorted(float(f) for f in args.fractions.split(","))
    if not fractions or fractions[0] <= 0 or fractions[-1] > 1:
        parser.error(f"--fractions must lie in (0, 1], got {args.fractions}")
    computes = sorted(float(c) for c in args.compute.split(","))
    if not computes or computes[0] <= 0:
        parser.error(f"--compute must be positive multiples, got {args.compute}")
    runs = [(f, 1.0) for f in fractions] + [(1.0, c) for c in computes if c != 1]
    print(machine_summary(), flush=True)
    full = Dataset(args.data)
    test, robot = load_split(full, "test"), full.robot()
    rows = []
    for f, c in runs:
        view = args.data if f == 1 else tile_subset(args.data, args.out / f"f{f:g}" / "data", f)
        name = f"f{f:g}" if c == 1 else f"f{f:g}_x{c:g}"
        if f == 1 and c == 1 and args.full:
            teacher = args.full / "best"
        else:
            teacher = train_at_compute(view, args.out / name / "teacher", f, c)
        ds = Dataset(view)
        row = {
            "fraction": f,
            "compute": c,
            "train_tiles": sum(t.split == "train" for t in ds.tiles),
            "train_samples": ds.manifest["counts"]["train"]["samples"],
            "teacher": str(teacher),
            **score(teacher, view, test, robot),
        }
        rows.append(row)
        print(
            f"f {f:4g}, compute x{c:g}: {row['train_tiles']:3d} tiles, "
            f"{row['train_samples']:7d} samples: "
            f"teacher {100 * row['teacher_balanced']:.2f} % balanced "
            f"({100 * row['teacher_accuracy']:.2f} % acc, ECE {row['teacher_ece']:.3f}, "
            f"false go {100 * row['teacher_false_go']:.1f} %), baseline "
            f"{100 * row['geometric_balanced']:.2f} %, margin {100 * row['margin']:+.2f}",
            flush=True,
        )
    same_compute = [r for r in rows if r["compute"] == 1]
    if len(same_compute) >= 2:
        slope, need = extrapolate(same_compute)
        print(
            f"margin per doubling of the training samples: {100 * slope:+.2f} points; the line "
            f"reaches +{100 * MARGIN_AIM:.0f} at ~{need:,.0f} training samples (extrapolated)"
        )
    if args.json:
        atomic_write_bytes(args.json, (json.dumps(rows, indent=2) + "\n").encode())


if __name__ == "__main__":
    main()
