"""At which P should "traversable" start, for balanced accuracy? Fitted on validation, scored
on test, beside the geometric baseline.

    python experiments/decision_threshold.py --data runs/v04rel/data
        --model src/mtrmap/pretrained/student [--teacher RUN/teacher/best]

The learned models are trained for calibrated probabilities and scored at P >= 0.5, which
maximises accuracy; the geometric baseline's thresholds are fitted to maximise balanced
accuracy (the margin's metric). With 68 % of the samples traversable, a calibrated model's
balanced-accuracy optimum lies above 0.5 (at the class prior for a perfectly calibrated
model). This fits that operating point tau on the ``val`` split (grid of 0.01) and scores
``test`` at 0.5 and at tau: accuracy, balanced accuracy, false "go" (share of the
simulation's non-traversable samples called traversable). The probabilities, and so the
calibration, do not change.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from mtrmap.data import Dataset
from mtrmap.evaluation.evaluate import (
    geometric_outputs,
    load_split,
    model_roles,
    resolve_baseline,
    student_outputs,
    teacher_outputs,
)
from mtrmap.hardware import machine_summary
from mtrmap.train.metrics import balanced_threshold, scores_at


def outputs(models: dict, ds: Dataset, split: str) -> tuple[np.ndarray, dict]:
    """(truth (N,), {name: (N,) P or class}) of every model on ``split``."""
    samples = load_split(ds, split)
    out = {}
    if "teacher" in models:
        out["teacher"] = teacher_outputs(models["teacher"], samples, ds.robot(), "cpu")[0]
    out["student"] = student_outputs(models["student"], samples, "cpu", "fp32")[0]
    baseline, _ = resolve_baseline(models, None)
    out["geometric"] = geometric_outputs(baseline, samples, ds.robot())
    return samples.traversable, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, required=True, help="dataset with val and test splits")
    ap.add_argument("--model", type=Path, required=True, help="student folder")
    ap.add_argument("--teacher", type=Path, help="teacher checkpoint (default: none)")
    args = ap.parse_args()
    print(machine_summary(), flush=True)
    ds = Dataset(args.data)
    models = model_roles(args.model, args.teacher)
    (val_truth, val), (truth, test) = outputs(models, ds, "val"), outputs(models, ds, "test")
    base = scores_at(truth, test["geometric"], 0.5)
    print(
        f"{'model':10} {'tau':>5} {'val bal':>8} {'accuracy':>9} {'balanced':>9} "
        f"{'false go':>9} {'margin':>7}"
    )
    for name, p in test.items():
        taus = (0.5,) if name == "geometric" else (0.5, balanced_threshold(val_truth, val[name]))
        for tau in taus:
            s, v = scores_at(truth, p, tau), scores_at(val_truth, val[name], tau)
            print(
                f"{name:10} {tau:5.2f} {100 * v['balanced_accuracy']:8.2f} "
                f"{100 * s['accuracy']:9.2f} "
                f"{100 * s['balanced_accuracy']:9.2f} {100 * s['false_traversable_rate']:9.2f} "
                f"{100 * (s['balanced_accuracy'] - base['balanced_accuracy']):+7.2f}"
            )
    print("(test split; tau fitted on val; margin: balanced accuracy over the geometric baseline)")


if __name__ == "__main__":
    main()
