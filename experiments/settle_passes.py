"""Traversable labels the robot earned while it was held: passes during the settle.

    python experiments/settle_passes.py --data runs/v04rel/data --split test
        [--teacher T] [--student S] [--within-s 0.1]

The label rules (docs/design.md §5) time the pass from the drive command. At 0.2 m/s the circle's
5.7 cm take at least 0.28 s, so a sample whose front-end centre is past the circle's far end
within ``--within-s`` of the command was carried there during the hold: placed just above the
highest ground under its tyres and chassis, it dropped and rolled or slid forward. The rules
call that traversable (it moved less than 50 cm and tilted less than 45 deg). Prints, per
terrain type, how many traversable labels pass so and how far the robot moved while held;
given models, the accuracy and balanced accuracy of each model and of the geometric baseline
(fitted on the training split, from the model's checkpoint) with and without those samples.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from mtrmap.data import Dataset
from mtrmap.evaluation.evaluate import (
    geometric_outputs,
    load_split,
    resolve_baseline,
    student_outputs,
    teacher_outputs,
)
from mtrmap.hardware import machine_summary
from mtrmap.train.metrics import binary_metrics


def settle_passes(cols: dict, traversable: np.ndarray, within_s: float) -> np.ndarray:
    """(N,) True for traversable samples that passed within ``within_s`` of the drive command."""
    pass_time = np.nan_to_num(cols["pass_time_s"].astype(float), nan=np.inf)
    return traversable & (pass_time <= within_s)


def per_kind_table(cols: dict, traversable: np.ndarray, early: np.ndarray) -> list[str]:
    lines = [
        f"{'kind':20s} {'traversable':>11s} {'passed held':>11s} {'share':>6s} "
        f"{'moved held (median, m)':>22s}"
    ]
    kinds = cols["kind"].astype(str)
    for kind in [*sorted(set(kinds)), None]:
        sel = np.ones(len(kinds), bool) if kind is None else kinds == kind
        n, e = int((sel & traversable).sum()), int((sel & early).sum())
        moved = np.median(cols["settle_displacement_m"][sel & early]) if e else float("nan")
        lines.append(
            f"{kind or 'all':20s} {n:11d} {e:11d} {100 * e / max(n, 1):5.1f}% {moved:22.3f}"
        )
    return lines


def model_scores(outputs: dict[str, np.ndarray], traversable, early) -> list[str]:
    lines = [f"{'model':10s} {'all: acc / bal':>18s} {'without them: acc / bal':>25s}"]
    for name, p in outputs.items():
        row = []
        for keep in (np.ones(len(p), bool), ~early):
            keep = keep & np.isfinite(p)
            m = binary_metrics(traversable[keep], p[keep] >= 0.5)
            row.append(f"{100 * m['accuracy']:.2f} / {100 * m['balanced_accuracy']:.2f} %")
        lines.append(f"{name:10s} {row[0]:>18s} {row[1]:>25s}")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, required=True, help="dataset folder")
    ap.add_argument("--split", default="test")
    ap.add_argument("--within-s", type=float, default=0.1, help="pass time that counts as held")
    ap.add_argument("--teacher", type=Path, help="teacher checkpoint folder to score")
    ap.add_argument("--student", type=Path, help="student checkpoint folder to score")
    args = ap.parse_args()
    ds = Dataset(args.data)
    samples = load_split(ds, args.split)
    early = settle_passes(samples.cols, samples.traversable, args.within_s)
    print(machine_summary())
    print(f"{args.data} {args.split}: {len(early)} labelled samples, pass within {args.within_s} s")
    print("\n".join(per_kind_table(samples.cols, samples.traversable, early)))
    outputs, roles = {}, {}
    if args.teacher:
        outputs["teacher"] = teacher_outputs(args.teacher, samples, ds.robot(), "cpu")[0]
        roles["teacher"] = args.teacher
    if args.student:
        outputs["student"] = student_outputs(args.student, samples, "cpu", "fp32")[0]
        roles["student"] = args.student
    if roles:
        baseline, source = resolve_baseline(roles, None)
        if baseline is not None:
            outputs["geometric"] = geometric_outputs(baseline, samples, ds.robot())
        print(f"\nscores (geometric baseline: {source})")
        print("\n".join(model_scores(outputs, samples.traversable, early)))


if __name__ == "__main__":
    main()
