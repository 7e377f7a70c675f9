"""How should the unseen penalty be fitted? The safety b alone against the larger of the
safety and the balanced b, fitted on the validation lidar maps and scored on the test tiles'.

    python experiments/unseen_penalty.py --model src/mtrmap/pretrained/student
        --clean-student V02 --data runs/v04/data [--test-scan-seeds 0 1] [--resamples 300]

The penalty takes b (1 - observed) logits off a partly seen cell (``evaluation/calibrate.py``).
Both rules are fitted on the ``val`` split's scans (VLP-16 and OS1-32, 3 trajectories per tile,
the scans ``attach_unseen_penalty`` uses) and scored on the ``test`` split's: false-traversable
rate and balanced accuracy of the observed samples, per lidar, beside the model's own rate on
the clean test tiles and the clean-map student's (the sensor-map aim: no higher than the
latter). Then the fit's own uncertainty: the validation tiles are resampled with replacement
(``--resamples`` times), both rules refitted on each resample and scored on the same test scans;
the share of resamples meeting the aim on both lidars is printed. The test scans can be drawn
with several seeds (``--test-scan-seeds``): other trajectories over the same tiles; every scan
set is scored with the same resampled fits. Also printed: the validation balanced accuracy
along b, and what each b does to the edge band of a complete map (flat ground).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from mtrmap.data import Dataset
from mtrmap.evaluation.calibrate import (
    UNSEEN_LIDARS,
    balanced_after,
    choose_unseen_penalty,
    penalised,
    split_decisions,
    unseen_target,
)
from mtrmap.evaluation.evaluate import mapped_outputs
from mtrmap.grid import ElevationMap
from mtrmap.hardware import machine_summary
from mtrmap.mapping.mtrmapper import MTrMapper
from mtrmap.train.metrics import scores_at

RULES = ("safety b", "max(safety, balanced) b")


def fit(seen: dict, truth_all: np.ndarray, clean_all: np.ndarray) -> dict:
    """{rule: b} of both rules on the lidar samples ``seen`` and the split's clean samples."""
    target = unseen_target(seen["truth"], seen["clean"], truth_all, clean_all)[0]
    b, safe, _ = choose_unseen_penalty(seen["truth"], seen["prob"], seen["observed"], target)
    return dict(zip(RULES, (safe, b), strict=True))


def pick(arrays: dict, tiles: np.ndarray) -> dict:
    """``arrays`` (n,) restricted to ``tiles``, a tile drawn k times counted k times."""
    idx = np.concatenate([np.nonzero(arrays["tile"] == t)[0] for t in tiles])
    return {k: v[idx] for k, v in arrays.items()}


def score(seen: dict, b: float) -> list[dict]:
    """scores_at of the penalised P per lidar of ``seen``."""
    out = []
    for i in range(len(UNSEEN_LIDARS)):
        m = seen["lidar"] == i
        out.append(scores_at(seen["truth"][m], penalised(seen["prob"][m], seen["observed"][m], b)))
    return out


def spread(x: np.ndarray) -> str:
    return f"{np.median(x):.3f} [{np.percentile(x, 5):.3f}, {np.percentile(x, 95):.3f}]"


def edge_band(model: Path, penalties: dict) -> None:
    """What the penalty does to a complete map's edge band: flat ground, 8 m square."""
    emap = ElevationMap(resolution=0.04, heights=np.zeros((200, 200), np.float32))
    print("complete flat map, edge band (footprint partly off the map):")
    for name, b in penalties.items():
        m = MTrMapper.from_checkpoint(model, unseen_penalty=b).map(emap).mtrmap
        band = (m.observed < 1) & np.isfinite(m.trav)
        half = band & (np.abs(m.observed - 0.52) < 0.02)
        print(
            f"  {name:26s} b = {b:4.2f}: where ~48 % is off P median {np.median(m.trav[half]):.3f}"
            f", lowest {m.trav[half].min():.3f}; P < 0.5 on {(m.trav[band] < 0.5).mean():.1%}"
            " of the band"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", type=Path, required=True, help="mask-input student")
    ap.add_argument("--clean-student", type=Path, required=True, help="clean-map student")
    ap.add_argument("--data", type=Path, required=True, help="dataset with val and test splits")
    ap.add_argument("--test-scan-seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--resamples", type=int, default=300)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    print(machine_summary(), flush=True)
    ds = Dataset(args.data)
    mapper = MTrMapper.from_checkpoint(args.model, unseen_penalty=0.0)
    val, val_samples, val_clean = split_decisions(mapper, ds, "val")
    rules = fit(val, val_samples.traversable, val_clean)
    whole = {"truth": val_samples.traversable, "clean": val_clean}
    whole["tile"] = val_samples.cols["tile_index"]
    print(
        f"fitted on val ({len(val['truth'])} lidar samples): "
        + ", ".join(f"{k} = {v:.2f}" for k, v in rules.items())
    )
    curve = {
        b: balanced_after(val["truth"], val["prob"], val["observed"], b)
        for b in sorted({0.0, 1.0, 2.0, 3.0, 4.0, *rules.values()})
    }
    print(
        "  val balanced accuracy at b: " + ", ".join(f"{b:.2f}: {v:.2%}" for b, v in curve.items())
    )
    edge_band(args.model, {"no penalty": 0.0, **rules})
    # the fit's own uncertainty: the validation tiles resampled once, both rules refitted on
    # each resample, every test scan set scored with the same fits
    rng = np.random.default_rng(0)
    tiles = np.unique(val["tile"])
    fits = []
    for _ in range(args.resamples):
        ts = rng.choice(tiles, len(tiles))
        part = pick(whole, ts)
        fits.append(fit(pick(val, ts), part["truth"], part["clean"]))
    report = {"fitted": rules, "val_balanced": curve, "test": {}}
    test_aim = None
    for seed in args.test_scan_seeds:
        seen, samples, clean = split_decisions(mapper, ds, "test", scan_seed=seed)
        if test_aim is None:
            clean2 = mapped_outputs(MTrMapper.from_checkpoint(args.clean_student), samples)
            test_aim = scores_at(samples.traversable, clean2)["false_traversable_rate"]
            report["aim"] = test_aim
        own = scores_at(samples.traversable, clean)
        print(
            f"test scans, seed {seed}: {len(seen['truth'])} observed samples; clean tiles: "
            f"this model {own['false_traversable_rate']:.2%} false trav (balanced "
            f"{own['balanced_accuracy']:.2%}), the clean-map student {test_aim:.2%} (the aim)"
        )
        entry = report["test"][seed] = {"own_clean": own}
        for name, b in {"no penalty": 0.0, **rules}.items():
            got = score(seen, b)
            entry[name] = {"b": b, "scores": dict(zip(UNSEEN_LIDARS, got, strict=True))}
            print(
                f"  {name:26s} b = {b:4.2f}: "
                + "; ".join(
                    f"{lidar} false trav {s['false_traversable_rate']:.2%}, balanced "
                    f"{s['balanced_accuracy']:.2%}"
                    for lidar, s in zip(UNSEEN_LIDARS, got, strict=True)
                )
            )
        print(
            f"  {args.resamples} resamples of the {len(tiles)} validation tiles "
            "(the same fits for every scan set):"
        )
        for name in RULES:
            rows = []
            for f in fits:
                got = score(seen, f[name])
                rows.append(
                    [
                        f[name],
                        *(g["false_traversable_rate"] for g in got),
                        *(g["balanced_accuracy"] for g in got),
                    ]
                )
            d = np.array(rows)
            k = len(UNSEEN_LIDARS)
            met = float(np.mean((d[:, 1 : 1 + k] <= test_aim).all(axis=1)))
            print(
                f"    {name:26s} b {spread(d[:, 0])}; test false trav "
                + ", ".join(
                    f"{lidar} {spread(d[:, 1 + i])}" for i, lidar in enumerate(UNSEEN_LIDARS)
                )
                + "; balanced "
                + ", ".join(
                    f"{lidar} {spread(d[:, 1 + k + i])}" for i, lidar in enumerate(UNSEEN_LIDARS)
                )
                + f"; meets the aim on both: {met:.0%}"
            )
            entry[f"resampled {name}"] = {"met": met, "draws": d.tolist()}
    print("(median [5 %, 95 %])")
    if args.json:
        args.json.write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
