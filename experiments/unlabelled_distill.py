"""Distillation on unlabelled terrain (issue 42): does a student that also learns its teacher
on tiles nobody simulated come closer to the teacher on terrain it never saw?

    python experiments/unlabelled_distill.py --data runs/i42/base/data --out runs/i42/sweep \
        --folds blocks,patterns --ratios 0,1,3 [--epochs 4] [--distil-epochs 30] \
        [--distil-crops 200] [--equal-steps] [--width 16] [--json FILE]

For every fold of ``--folds`` (a family held out, experiments/leave_kind_out.py's families) and
for the reference (all kinds): a teacher with the release recipe for ``--epochs`` epochs
without the family, then one student per ratio of ``--ratios``, each distilled from that
teacher with the release student recipe (``--distil-crops`` crops per tile) plus ``ratio``
unlabelled tiles per training tile (``StudentConfig.unlabelled``: every kind but the held-out
family, new streams, 1-4 blocks a side). ``--equal-steps`` gives a student of ratio r
``--distil-epochs`` / (1 + r) epochs, so every student takes the same optimiser steps and the
comparison is of data, not of compute. ``--width W`` trains the students at another width (the
capacity check; multiply-adds per cell printed beside it).

Scored, per fold, on the held-out family's val + test samples (per kind; students at a
temperature fitted on the validation samples whose receptive field shows no held-out cell):
balanced accuracy, the false-"go" rate (untraversable samples given P >= 0.5) and ECE; and the
reference's models on the test split (in distribution). Folds resume: a finished run is only
scored again.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from leave_kind_out import (  # noqa: E402
    FAMILIES,
    REFERENCE,
    calibrated,
    held_out_samples,
    per_kind,
    train_fold,
)

from mtrmap.config import from_dict  # noqa: E402
from mtrmap.data.dataset import Dataset  # noqa: E402
from mtrmap.evaluation.baseline import fit_baseline  # noqa: E402
from mtrmap.evaluation.evaluate import geometric_outputs, load_split, teacher_outputs  # noqa: E402
from mtrmap.hardware import machine_summary  # noqa: E402
from mtrmap.models.multitcnn import MultiTCNNConfig, macs_per_cell  # noqa: E402
from mtrmap.presets import stage  # noqa: E402
from mtrmap.train.distill import StudentConfig, distill  # noqa: E402
from mtrmap.train.metrics import binary_metrics, calibration  # noqa: E402
from mtrmap.train.unlabelled import UnlabelledConfig  # noqa: E402


def student_recipe(args, ratio: float, exclude: tuple[str, ...]) -> StudentConfig:
    """The release student recipe with this experiment's crops, epochs, width and ratio."""
    base = from_dict(StudentConfig, stage("release", "student"), where="release preset")
    epochs = args.distil_epochs
    if args.equal_steps:  # (1 + r) times the crops an epoch: as many steps in all
        epochs = max(1, int(round(epochs / (1 + ratio))))
    model = replace(base.model, width=args.width) if args.width else base.model
    train = replace(base.train, epochs=epochs, precision=args.precision or base.train.precision)
    return replace(
        base,
        model=model,
        train=train,
        crops_per_tile=args.distil_crops or base.crops_per_tile,
        exclude_kinds=exclude,
        unlabelled=UnlabelledConfig(ratio=ratio, seed=args.unlabelled_seed),
    )


def share(link: Path, target: Path) -> None:
    """Make ``link`` a symbolic link to the folder ``target`` (both made if missing)."""
    target.mkdir(parents=True, exist_ok=True)
    link.parent.mkdir(parents=True, exist_ok=True)
    if not link.exists():
        link.symlink_to(target.resolve(), target_is_directory=True)


def scores(truth: np.ndarray, p: np.ndarray) -> dict:
    """Balanced accuracy, accuracy, false-"go" rate and ECE of (N,) P on samples with a value."""
    known = np.isfinite(p)
    m = binary_metrics(truth[known], p[known] >= 0.5)
    return {
        "balanced_accuracy": m["balanced_accuracy"],
        "accuracy": m["accuracy"],
        "false_go_rate": m["false_traversable_rate"],
        "ece": calibration(truth[known], p[known])["ece"],
        "coverage": float(known.mean()),
        "samples": int(known.sum()),
    }


def run(args, ds: Dataset, fold: str, ratios: list[float]) -> dict:
    """Teacher, students and baseline of one fold (REFERENCE: all kinds), scored."""
    kinds = FAMILIES.get(fold, ())
    folder = args.out / fold
    teacher = train_fold(args, folder / "teacher", kinds)
    students = {}
    for r in ratios:
        tag = f"_{args.precision}" if args.precision else ""
        out = folder / f"student_w{args.width or 16}_r{r:g}{'_eq' if args.equal_steps else ''}{tag}"
        # the dataset's lidar views (every run's), its soft labels (the fold teacher's) and a
        # ratio's unlabelled terrain are the same for every student: computed once, linked
        share(out / "lidar_views", args.out / "lidar_views")
        share(out / "soft_labels", folder / "soft_labels")
        if r:  # a ratio's unlabelled tiles, views and labels: the same for every width
            share(out / "unlabelled", folder / f"unlabelled_r{r:g}")
        distill(args.data, teacher, out, student_recipe(args, r, kinds))
        students[f"student_r{r:g}"] = out / "best"
    robot = ds.robot()
    result = {}
    sets = {"held_out": held_out_samples(ds, kinds)} if kinds else {}
    if not kinds:
        sets["test"] = load_split(ds, "test")
    for name, samples in sets.items():
        outputs = {
            "teacher": teacher_outputs(teacher, samples, robot, "cpu")[0],
            "geometric": geometric_outputs(
                fit_baseline(args.data, exclude_kinds=kinds), samples, robot
            ),
        }
        temperatures = {}
        for s, path in students.items():
            outputs[s], temperatures[s] = calibrated(path, ds, kinds, samples)
        truth = samples.traversable
        result[name] = {
            "pooled": {m: scores(truth, p) for m, p in outputs.items()},
            "per_kind": {m: per_kind(p, samples) for m, p in outputs.items()} if kinds else {},
            "mean_over_kinds": {
                m: float(np.mean([k["balanced_accuracy"] for k in per_kind(p, samples).values()]))
                for m, p in outputs.items()
            },
            "temperatures": temperatures,
        }
    return result


def format_rows(results: dict) -> str:
    lines = [
        f"{'fold':<10} {'set':<9} {'model':<14} {'bal. acc':>8} {'kind mean':>9} "
        f"{'false go':>8} {'ECE':>6} {'samples':>8}"
    ]
    for fold, sets in results.items():
        for name, r in sets.items():
            for m, s in r["pooled"].items():
                lines.append(
                    f"{fold:<10} {name:<9} {m:<14} {s['balanced_accuracy']:>8.1%} "
                    f"{r['mean_over_kinds'][m]:>9.1%} {s['false_go_rate']:>8.1%} "
                    f"{s['ece']:>6.3f} {s['samples']:>8}"
                )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, required=True, help="a dataset with all kinds")
    parser.add_argument("--out", type=Path, required=True, help="folder for the runs")
    parser.add_argument("--folds", default="blocks", help="families held out, comma-separated")
    parser.add_argument("--reference", action="store_true", help="also the all-kinds fold")
    parser.add_argument("--ratios", default="0,1", help="unlabelled tiles per training tile")
    parser.add_argument("--epochs", type=int, default=4, help="teacher epochs")
    parser.add_argument("--distil-epochs", type=int, default=30, help="student epochs")
    parser.add_argument("--distil-crops", type=int, default=200, help="crops per tile")
    parser.add_argument("--equal-steps", action="store_true", help="epochs / (1 + ratio)")
    parser.add_argument("--width", type=int, default=0, help="student width (0 = preset's)")
    parser.add_argument(
        "--precision", choices=("fp32", "bf16", "auto"), help="students' (preset's)"
    )
    parser.add_argument("--unlabelled-seed", type=int, default=0, help="unlabelled tiles' seed")
    parser.add_argument("--json", type=Path, help="write the results here")
    # train_fold reads these leave_kind_out options: the release teacher as it is
    parser.set_defaults(token_patch=0, patch_cells=0, height_channel=None)
    args = parser.parse_args()
    folds = [f for f in args.folds.split(",") if f]
    unknown = sorted(set(folds) - set(FAMILIES))
    if unknown:
        parser.error(f"unknown folds {unknown}; families: {', '.join(FAMILIES)}")
    try:
        ratios = [float(r) for r in args.ratios.split(",")]
    except ValueError:
        parser.error(f"--ratios wants numbers >= 0 separated by commas, got {args.ratios!r}")
    if any(r < 0 for r in ratios):
        parser.error(f"--ratios must be >= 0, got {args.ratios}")
    ds = Dataset(args.data)
    width = args.width or MultiTCNNConfig().width
    cfg = student_recipe(args, 0, ()).model
    print(machine_summary(), flush=True)
    print(f"students: width {width}, {macs_per_cell(cfg):,} multiply-adds per cell", flush=True)
    results = {}
    for fold in folds + ([REFERENCE] if args.reference else []):
        print(f"fold {fold}: holding out {', '.join(FAMILIES.get(fold, ())) or 'nothing'}")
        results[fold] = run(args, ds, fold, ratios)
        print(format_rows({fold: results[fold]}), flush=True)
        if args.json:  # after every fold: a cut run keeps what it measured
            record = {
                "machine": machine_summary(),
                "settings": {
                    k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()
                },
                "macs_per_cell": macs_per_cell(cfg),
                "results": results,
            }
            args.json.write_text(json.dumps(record, indent=1) + "\n")
    print(format_rows(results))


if __name__ == "__main__":
    main()
