"""Re-simulate some shards of a finished dataset from scratch and compare their checksums.

    python benchmarks/verify_shards.py DATASET [--shards 6]

Proves on a real dataset (e.g. one that was killed and resumed) that every shard is exactly
what an uninterrupted, independent run produces.
"""

from __future__ import annotations

import argparse
import dataclasses
import shutil
import tempfile
from pathlib import Path

import numpy as np

from mtrmap.data.dataset import Dataset, sha256_file
from mtrmap.sim.batch import prepare
from mtrmap.sim.shard import run_shard


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("dataset")
    parser.add_argument("--shards", type=int, default=6)
    args = parser.parse_args()
    ds = Dataset(args.dataset)
    root = Path(args.dataset)
    expected = {s["file"]: s["sha256"] for s in ds.manifest["shards"]}
    with tempfile.TemporaryDirectory() as tmp:
        fresh = Path(tmp) / "fresh"
        fresh.mkdir()
        shutil.copy(root / "plan.json", fresh / "plan.json")
        from mtrmap.sim.batch import read_plan

        cfg = read_plan(root)
        jobs = prepare(fresh, root / "tiles", cfg)
        pick = np.random.default_rng(1).choice(
            len(jobs), min(args.shards, len(jobs)), replace=False
        )
        same = 0
        for i in sorted(pick):
            job = dataclasses.replace(jobs[i], root=fresh)
            run_shard(job)
            ok = sha256_file(job.path) == expected[job.file]
            same += ok
            print(f"{job.file}: {'identical' if ok else 'DIFFERENT'}")
    print(f"{same} / {len(pick)} re-simulated shards identical to {args.dataset}")


if __name__ == "__main__":
    main()
