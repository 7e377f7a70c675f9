"""How should the unseen penalty be fitted? The safety b alone against the larger of the
safety and the balanced b, fitted on the validation lidar maps and scored on the test tiles'.

    python benchmarks/unseen_penalty.py --model src/mtrmap/pretrained/student
        --clean-student V02 --data runs/v04/data [--test-scan-seeds 0 1] [--resamples 300]

The penalty takes b (1 - observed) logits off a partly seen cell (``workflows/calibrate.py``).
Both rules are fitted on the ``val`` split's scans (VLP-16 and OS1-32, 3 trajectories per tile,
the scans ``attach_unseen_penalty`` uses) and scored on the ``test`` split's: false-traversable
rate and balanced accuracy of the observed samples, per lidar, beside the model's own rate on
the clean test tiles and the clean-map student's (the sensor-map aim: no higher than the
latter). Then the fit's own uncertainty: the validation tiles are resampled with replacement
(``--resamples`` times), both rules refitted on each resample and scored on the same test scans;
the share of resamples meeting the aim on both lidars is printed. The test scans can be drawn
with several seeds (``--test-scan-seeds``): other trajectories over the same tiles.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from machine import machine_summary

from mtrmap.data import Dataset
from mtrmap.mapping.mtrmapper import MTrMapper
from mtrmap.train.metrics import scores_at
from mtrmap.workflows.calibrate import (
    UNSEEN_LIDARS,
    choose_unseen_penalty,
    lidar_decisions,
    penalised,
    unseen_target,
)
from mtrmap.workflows.evaluate import load_split, mapped_outputs


def decisions(mapper, ds: Dataset, split: str, seed: int) -> tuple[dict, dict]:
    """(lidar samples, the split's clean samples) of :func:`lidar_decisions` for ``split``."""
    samples = load_split(ds, split)
    clean = mapped_outputs(mapper, samples)
    whole = {"truth": samples.traversable, "clean": clean, "tile": samples.cols["tile_index"]}
    return lidar_decisions(mapper, samples, clean, UNSEEN_LIDARS, ds.robot(), seed), whole


def fit(seen: dict, whole: dict) -> dict:
    """{rule: b} of both rules on the lidar samples ``seen`` and clean samples ``whole``."""
    target = unseen_target(seen["truth"], seen["clean"], whole["truth"], whole["clean"])[0]
    b, safe, _ = choose_unseen_penalty(seen["truth"], seen["prob"], seen["observed"], target)
    return {"safety b": safe, "max(safety, balanced) b": b}


def resample(arrays: dict, tiles: np.ndarray) -> dict:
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
    test = load_split(ds, "test")
    clean2 = mapped_outputs(MTrMapper.from_checkpoint(args.clean_student), test)
    aim = scores_at(test.traversable, clean2)["false_traversable_rate"]
    val_seen, val_whole = decisions(mapper, ds, "val", 0)
    rules = fit(val_seen, val_whole)
    report = {"fitted": rules, "aim": aim, "test": {}}
    print(
        f"fitted on val ({len(val_seen['truth'])} lidar samples): "
        + ", ".join(f"{k} = {v:.2f}" for k, v in rules.items())
    )
    for seed in args.test_scan_seeds:
        seen, whole = decisions(mapper, ds, "test", seed)
        own = scores_at(whole["truth"], whole["clean"])["false_traversable_rate"]
        print(
            f"test scans, seed {seed}: {len(seen['truth'])} observed samples; clean tiles: "
            f"this model {own:.2%} false trav, the clean-map student {aim:.2%} (the aim)"
        )
        rows = {"no penalty": 0.0, **rules}
        report["test"][seed] = {"own_clean_false_traversable_rate": own}
        for name, b in rows.items():
            got = score(seen, b)
            report["test"][seed][name] = {
                "b": b,
                "scores": dict(zip(UNSEEN_LIDARS, got, strict=True)),
            }
            print(
                f"  {name:26s} b = {b:4.2f}: "
                + "; ".join(
                    f"{lidar} false trav {s['false_traversable_rate']:.2%}, balanced "
                    f"{s['balanced_accuracy']:.2%}"
                    for lidar, s in zip(UNSEEN_LIDARS, got, strict=True)
                )
            )
        rng = np.random.default_rng(seed)
        tiles = np.unique(val_seen["tile"])
        draws = {name: [] for name in rules}
        for _ in range(args.resamples):
            ts = rng.choice(tiles, len(tiles))
            for name, b in fit(resample(val_seen, ts), resample(val_whole, ts)).items():
                draws[name].append([b, *(s["false_traversable_rate"] for s in score(seen, b))])
        print(f"  {args.resamples} resamples of the {len(tiles)} validation tiles:")
        for name, d in draws.items():
            d = np.array(d)
            met = float(np.mean((d[:, 1:] <= aim).all(axis=1)))
            print(
                f"    {name:26s} b {spread(d[:, 0])}; test false trav "
                + ", ".join(
                    f"{lidar} {spread(d[:, i + 1])}" for i, lidar in enumerate(UNSEEN_LIDARS)
                )
                + f"; meets the aim on both: {met:.0%}"
            )
            report["test"][seed][f"resampled {name}"] = {"met": met, "draws": d.tolist()}
    print("(median [5 %, 95 %])")
    if args.json:
        args.json.write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
