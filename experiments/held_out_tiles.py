"""Models from different datasets, scored on the test tiles that none of them trained on.

    python experiments/held_out_tiles.py --data runs/v04rel/data --not-trained-on runs/v03/data
        --model V03 --model src/mtrmap/pretrained/student

Datasets made with the same terrain config and seed share their first tiles (tile i depends
only on (config, seed, i)) but not their splits, so a test tile of one can be a training tile
of another. This scores every ``--model`` (students, mapped like ``mtrmap map``) and the
geometric baseline of the last on the ``--split`` samples of ``--data`` whose tile is, byte
for byte, no training tile of any ``--not-trained-on`` dataset; also on the whole split, for
comparison. False "go" is the share of the simulation's non-traversable samples called
traversable.
"""

from __future__ import annotations

import argparse
import hashlib
from pathlib import Path

import numpy as np

from mtrmap.data import Dataset
from mtrmap.evaluation.evaluate import (
    geometric_outputs,
    load_split,
    resolve_baseline,
    student_outputs,
)
from mtrmap.hardware import machine_summary
from mtrmap.train.metrics import binary_metrics


def training_tile_hashes(data: Path) -> set[str]:
    """SHA-256 of every tile file of ``data`` that holds training samples."""
    ds = Dataset(data)
    s = ds.samples("train")
    return {_sha(ds.tiles[int(t)].path) for t in np.unique(s["tile_index"])}


def _sha(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def row(name: str, truth: np.ndarray, p: np.ndarray) -> str:
    known = np.isfinite(p)
    m = binary_metrics(truth[known], p[known] >= 0.5)
    return (
        f"{name:40s} {known.sum():8d} {100 * m['accuracy']:8.2f} "
        f"{100 * m['balanced_accuracy']:9.2f} {100 * m['false_traversable_rate']:9.2f}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, required=True, help="dataset whose split is scored")
    ap.add_argument("--split", default="test")
    ap.add_argument("--not-trained-on", type=Path, action="append", default=[], metavar="DATA")
    ap.add_argument("--model", type=Path, action="append", required=True, help="student folder")
    args = ap.parse_args()
    ds = Dataset(args.data)
    samples = load_split(ds, args.split)
    seen = set().union(*(training_tile_hashes(d) for d in args.not_trained_on))
    tiles = np.unique(samples.cols["tile_index"])
    held = [int(t) for t in tiles if _sha(ds.tiles[int(t)].path) not in seen]
    keep = np.isin(samples.cols["tile_index"], held)
    print(machine_summary())
    print(
        f"{args.data} {args.split}: tiles {tiles.tolist()}; trained on by "
        f"{[str(d) for d in args.not_trained_on]}: {sorted(set(tiles.tolist()) - set(held))}; "
        f"scored on {held}, {keep.sum()} of {len(keep)} samples"
    )
    outputs = {str(m): student_outputs(m, samples, "cpu", "fp32")[0] for m in args.model}
    baseline, source = resolve_baseline({"student": args.model[-1]}, None)
    if baseline is not None:
        outputs["geometric baseline"] = geometric_outputs(baseline, samples, ds.robot())
        print(f"geometric baseline: {source}")
    header = f"{'model':40s} {'samples':>8s} {'acc %':>8s} {'bal. %':>9s} {'false go':>9s}"
    truth = samples.traversable
    for title, sel in (("held-out tiles", keep), (f"whole {args.split} split", slice(None))):
        print(f"\n{title}\n{header}")
        for name, p in outputs.items():
            print(row(name[-40:], truth[sel], p[sel]))


if __name__ == "__main__":
    main()
