"""Leave-kind-out generalisation: the teacher and the geometric baseline on terrain kinds they
never saw, beside the same recipe trained on every kind.

    python experiments/leave_kind_out.py --data runs/v03/data --out runs/lko [--epochs 4]
        [--folds stairs,blocks] [--student src/mtrmap/pretrained/student] [--json FILE]
        [--token-patch 3 --patch-cells 29] [--distil-epochs 30 --distil-crops 200 [--views DIR]]

The 29 terrain kinds are held out by family (:data:`FAMILIES`, 7 folds). For each fold:

- a teacher is trained with the release preset's recipe for ``--epochs`` epochs, without every
  training and validation sample whose uni-directional patch reaches a cell of the family's
  kinds (``TeacherConfig.exclude_kinds``; its patches never show the held-out terrain);
- the geometric baseline's thresholds are fitted on the same training samples;
- both are scored on the held-out kinds' val + test samples, per kind.

A reference teacher is trained the same way on all kinds (same epochs), and with ``--student``
a student trained on all kinds (the shipped one) is scored on the same samples. Leaving out a
family is stricter than leaving out one kind: a held-out stair kind cannot borrow from the
other stairs. Folds run one after the other and resume (a finished fold is only scored again);
each takes ~5 min at 4 epochs on 2 cores. ``--token-patch 3 --patch-cells 29`` trains the
intermediate tokenisation (a 27-cell encoding in 9 x 9 tokens of 3 x 3 cells: 81 tokens).

With ``--distil-epochs N`` every fold's teacher is also distilled into a student with the
release preset's student recipe for N epochs (``StudentConfig.exclude_kinds``: no crop, nor
the teacher patches of its supervised cells, shows the family; validation without it), and the
reference teacher into a student on all kinds the same way; both are scored by their MTrMap of
each tile, at a temperature fitted (as the release pipeline does) on the validation samples
whose receptive field shows none of the family. ``--views`` reuses the lidar views of a run on
the same dataset (the release recipe's privileged distillation reads them) instead of
simulating them again. The folds' students are distilled before the all-kinds one, so a cut run
has the held-out students first; ``--held-out-only`` leaves the all-kinds student out.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from mtrmap.config import from_dict  # noqa: E402
from mtrmap.data.dataset import Dataset  # noqa: E402
from mtrmap.data.patches import near_kinds  # noqa: E402
from mtrmap.evaluation.baseline import fit_baseline  # noqa: E402
from mtrmap.evaluation.calibrate import apply_temperature, fit_temperature  # noqa: E402
from mtrmap.evaluation.evaluate import (  # noqa: E402
    SplitSamples,
    geometric_outputs,
    load_split,
    mapped_outputs,
    teacher_outputs,
)
from mtrmap.hardware import machine_summary  # noqa: E402
from mtrmap.mapping.mtrmapper import MTrMapper  # noqa: E402
from mtrmap.presets import stage  # noqa: E402
from mtrmap.train.distill import StudentConfig, distill, receptive_reach_m  # noqa: E402
from mtrmap.train.metrics import binary_metrics, calibration  # noqa: E402
from mtrmap.train.teacher import TeacherConfig, train_teacher  # noqa: E402

# Families of kinds that share what decides traversability; each is held out as a whole.
FAMILIES = {
    "relief": ("flat", "dunes", "mountain", "rugged", "ramp", "steep_slope"),
    "stairs": ("step", "stairs", "open_stairs", "irregular_stairs", "rough_stairs", "pyramid"),
    "obstacles": ("rocks", "boxes", "logs", "rubble", "pallets"),
    "blocks": ("block_grid", "pillars", "stepping_stones"),
    "gaps": ("narrow_path", "beams", "planks"),
    "patterns": ("curbs", "crossings", "rings", "potholes"),
    "combined": ("tilted_plates", "structure_on_slope"),
}
REFERENCE = "all_kinds"


def held_out_samples(ds: Dataset, kinds: tuple[str, ...]) -> SplitSamples:
    """The val + test samples (labelled) whose own cell is of one of ``kinds``."""
    parts = [ds.samples(split) for split in ("val", "test")]
    cols = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    keep = (cols["label"] >= 0) & np.isin(cols["kind"], kinds)
    cols = {k: v[keep] for k, v in cols.items()}
    tiles = {t: ds.tile(t)[0] for t in np.unique(cols["tile_index"]).tolist()}
    return SplitSamples(cols, cols["label"] == 1, tiles, 0)


def per_kind(prob: np.ndarray, samples: SplitSamples) -> dict[str, dict]:
    """{kind: balanced accuracy, accuracy, samples} at P >= 0.5, on samples with a value."""
    out = {}
    for kind in sorted(set(samples.cols["kind"].tolist())):
        sel = (samples.cols["kind"] == kind) & np.isfinite(prob)
        m = binary_metrics(samples.traversable[sel], prob[sel] >= 0.5)
        out[kind] = {
            "balanced_accuracy": m["balanced_accuracy"],
            "accuracy": m["accuracy"],
            "samples": int(sel.sum()),
        }
    return out


def train_fold(args, out: Path, exclude: tuple[str, ...]) -> Path:
    """The fold's teacher (trained, or resumed to the end), best checkpoint path: the release
    recipe for ``args.epochs`` epochs, with ``args.token_patch`` and ``args.patch_cells``
    (0 = the release preset's)."""
    base = from_dict(TeacherConfig, stage("release", "teacher"), where="release preset")
    changes = {"token_patch": args.token_patch, "patch_cells": args.patch_cells}
    model = replace(base.model, **{k: v for k, v in changes.items() if v})  # both at once
    if args.height_channel is not None:
        model = replace(model, height_channel=bool(args.height_channel))
    train = replace(base.train, epochs=args.epochs)
    train_teacher(args.data, out, replace(base, model=model, train=train, exclude_kinds=exclude))
    return out / "best"


def distil_fold(args, teacher: Path, out: Path, exclude: tuple[str, ...]) -> Path:
    """The fold's student distilled from ``teacher`` (or resumed to the end), best checkpoint
    path: the release recipe for ``args.distil_epochs`` epochs (``args.distil_crops`` crops per
    tile, 0 = the preset's), without ``exclude``."""
    base = from_dict(StudentConfig, stage("release", "student"), where="release preset")
    train = replace(base.train, epochs=args.distil_epochs)
    if args.distil_crops:
        base = replace(base, crops_per_tile=args.distil_crops)
    if args.views and not (out / "lidar_views").exists():
        out.mkdir(parents=True, exist_ok=True)
        (out / "lidar_views").symlink_to(args.views.resolve(), target_is_directory=True)
    distill(args.data, teacher, out, replace(base, train=train, exclude_kinds=exclude))
    return out / "best"


def student_probabilities(student: Path, samples: SplitSamples) -> np.ndarray:
    """(N,) P(traversable) of the samples, read from the student's MTrMap of each tile."""
    return mapped_outputs(MTrMapper.from_checkpoint(student, backend="torch"), samples)


def calibrated(student: Path, ds: Dataset, kinds: tuple[str, ...], samples: SplitSamples):
    """((N,) P of ``samples`` at the temperature fitted, as the release pipeline does, on the
    validation samples whose receptive field shows none of ``kinds``; that T)."""
    val = load_split(ds, "val")
    keep = ~near_kinds(ds, val.cols, kinds, receptive_reach_m(ds.tile(0)[0].resolution))
    val = SplitSamples(
        {k: v[keep] for k, v in val.cols.items()}, val.traversable[keep], val.tiles, 0
    )
    p = student_probabilities(student, val)
    known = np.isfinite(p)
    t = fit_temperature(val.traversable[known], p[known])
    return apply_temperature(student_probabilities(student, samples), t), t


def run_fold(
    args, ds: Dataset, fold: str, held_out: tuple, reference: tuple, student: dict
) -> tuple[dict, dict, np.ndarray]:
    """({model: per-kind scores}, {model: (N,) P or class}, (N,) labels) of one fold;
    ``held_out``: (teacher, student or None) trained without its kinds; ``reference``: the
    same trained on all kinds; ``student``: {kind column, P} of the given all-kinds student on
    every val + test sample, or {}."""
    kinds = FAMILIES[fold]
    print(f"fold {fold}: holding out {', '.join(kinds)}", flush=True)
    (teacher, held_out_student), (ref_teacher, ref_student) = held_out, reference
    samples = held_out_samples(ds, kinds)
    robot = ds.robot()
    outputs = {
        "teacher_held_out": teacher_outputs(teacher, samples, robot, "cpu")[0],
        "geometric_held_out": geometric_outputs(
            fit_baseline(args.data, exclude_kinds=kinds), samples, robot
        ),
        "teacher_all_kinds": teacher_outputs(ref_teacher, samples, robot, "cpu")[0],
        "geometric_all_kinds": geometric_outputs(fit_baseline(args.data), samples, robot),
    }
    if held_out_student is not None:
        outputs["student_held_out"], t = calibrated(held_out_student, ds, kinds, samples)
        print(f"  student temperature: held out {t:.2f}", flush=True)
    if ref_student is not None:
        outputs["student_recipe_all"], t_all = calibrated(ref_student, ds, (), samples)
        print(f"  student temperature: all kinds {t_all:.2f}", flush=True)
    if student:  # the same rows, in the same order, as held_out_samples keeps
        outputs["student_all_kinds"] = student["p"][np.isin(student["kind"], kinds)]
    scores = {name: per_kind(prob, samples) for name, prob in outputs.items()}
    return scores, outputs, samples.traversable


def mean_over_kinds(results: dict, model: str) -> float:
    values = [k["balanced_accuracy"] for fold in results.values() for k in fold[model].values()]
    return float(np.mean(values))


def pooled_ece(runs: dict, models: list[str]) -> dict[str, float]:
    """Expected calibration error of each model over the held-out samples of all folds."""
    truth = np.concatenate([t for _, _, t in runs.values()])
    out = {}
    for m in models:
        prob = np.concatenate([outputs[m] for _, outputs, _ in runs.values()])
        known = np.isfinite(prob)
        out[m] = calibration(truth[known], prob[known])["ece"]
    return out


def format_table(results: dict, models: list[str]) -> str:
    head = f"{'fold':<10} {'kind':<19} {'samples':>7}" + "".join(f" {m:>19}" for m in models)
    lines = [head, "-" * len(head)]
    for fold, res in results.items():
        for kind, first in res[models[0]].items():
            row = f"{fold:<10} {kind:<19} {first['samples']:>7}"
            row += "".join(f" {res[m][kind]['balanced_accuracy']:>19.1%}" for m in models)
            lines.append(row)
    lines.append("-" * len(head))
    means = "".join(f" {mean_over_kinds(results, m):>19.1%}" for m in models)
    lines.append(f"{'mean over kinds (balanced accuracy)':<38}{means}")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, required=True, help="a dataset with all kinds")
    parser.add_argument("--out", type=Path, required=True, help="folder for the fold runs")
    parser.add_argument("--epochs", type=int, default=4, help="teacher epochs per fold")
    parser.add_argument("--folds", default="", help="comma-separated families (default all)")
    parser.add_argument(
        "--token-patch", type=int, default=0, help="teacher token side (cells; 0 = preset's 5)"
    )
    parser.add_argument(
        "--patch-cells", type=int, default=0, help="teacher patch side (cells; 0 = preset's 27)"
    )
    parser.add_argument(
        "--height-channel",
        type=int,
        choices=(0, 1),
        help="teacher reads heights beside the differences (default: the preset's; 0 = v0.3's)",
    )
    parser.add_argument("--student", type=Path, help="a student trained on all kinds, to score")
    parser.add_argument(
        "--distil-epochs",
        type=int,
        default=0,
        help="also distil a student per fold for this many epochs (0 = teachers only)",
    )
    parser.add_argument(
        "--distil-crops",
        type=int,
        default=0,
        help="crops per training tile of those students (0 = the preset's 500)",
    )
    parser.add_argument(
        "--views", type=Path, help="lidar views of a run on --data to reuse (RUN/lidar_views)"
    )
    parser.add_argument(
        "--held-out-only",
        action="store_true",
        help="with --distil-epochs: no student on all kinds (only the folds' students)",
    )
    parser.add_argument("--json", type=Path, help="write the per-kind results here")
    args = parser.parse_args()
    folds = [f for f in args.folds.split(",") if f] or list(FAMILIES)
    unknown = sorted(set(folds) - set(FAMILIES))
    if unknown:
        parser.error(f"unknown folds {unknown}; families: {', '.join(FAMILIES)}")
    ds = Dataset(args.data)
    print(machine_summary(), flush=True)
    print(f"reference: a teacher on all kinds, {args.epochs} epochs", flush=True)
    tokens, cells = args.token_patch or "preset", args.patch_cells or "preset"
    heights = "preset" if args.height_channel is None else bool(args.height_channel)
    print(f"teacher: token patch {tokens}, patch cells {cells}, heights {heights}", flush=True)
    reference = train_fold(args, args.out / REFERENCE / "teacher", ())
    ref_student, teachers, students = None, {}, {}
    if args.distil_epochs:
        crops = args.distil_crops or "the preset's"
        print(f"students: release recipe, {args.distil_epochs} epochs, {crops} crops", flush=True)
        for f in folds:  # the held-out students first: a cut run has the ones that matter most
            teachers[f] = train_fold(args, args.out / f / "teacher", FAMILIES[f])
            students[f] = distil_fold(args, teachers[f], args.out / f / "student", FAMILIES[f])
        if not args.held_out_only:
            ref_student = distil_fold(args, reference, args.out / REFERENCE / "student", ())
    student = {}
    if args.student:  # every tile mapped once, for all folds
        every = held_out_samples(ds, tuple(k for f in FAMILIES.values() for k in f))
        student = {"kind": every.cols["kind"], "p": student_probabilities(args.student, every)}
    runs = {}
    for f in folds:  # each run is trained once: resuming a finished one reloads its data
        teacher = teachers.get(f) or train_fold(args, args.out / f / "teacher", FAMILIES[f])
        held_out = (teacher, students.get(f))
        runs[f] = run_fold(args, ds, f, held_out, (reference, ref_student), student)
    results = {f: scores for f, (scores, _, _) in runs.items()}
    models = list(next(iter(results.values())))
    print(format_table(results, models))
    ece = pooled_ece(runs, [m for m in models if not m.startswith("geometric")])
    print("ECE over all held-out samples: " + ", ".join(f"{m} {e:.3f}" for m, e in ece.items()))
    if args.json:
        summary = {m: mean_over_kinds(results, m) for m in models}
        record = {
            "epochs": args.epochs,
            "token_patch": args.token_patch,
            "patch_cells": args.patch_cells,
            "height_channel": args.height_channel,
            "distil_epochs": args.distil_epochs,
            "distil_crops": args.distil_crops,
            "mean_over_kinds": summary,
            "ece_over_held_out_samples": ece,
            "folds": results,
        }
        args.json.write_text(json.dumps(record, indent=2))


if __name__ == "__main__":
    main()
