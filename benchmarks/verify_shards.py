"""Re-simulate some shards of a finished dataset from scratch and compare their checksums:
``mtrmap info DATASET --resimulate N`` (:mod:`mtrmap.sim.verify`), kept here for the
benchmark record.

    python benchmarks/verify_shards.py DATASET [--shards 6]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from mtrmap.hardware import machine_summary
from mtrmap.sim.verify import resimulate_shards


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("dataset")
    parser.add_argument("--shards", type=int, default=6)
    args = parser.parse_args()
    checks = resimulate_shards(Path(args.dataset), args.shards)
    for c in checks:
        print(f"{c.file}: {'identical' if c.identical else 'DIFFERENT'} ({c.labels_differ} labels)")
    same = sum(c.identical for c in checks)
    print(f"{same} / {len(checks)} re-simulated shards identical to {args.dataset}")
    print(f"machine: {machine_summary()}")


if __name__ == "__main__":
    main()
