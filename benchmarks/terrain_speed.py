"""How long ``mtrmap terrain`` takes for the paper's 299 tiles (21 m x 21 m at 4 cm).

    python benchmarks/terrain_speed.py [--count 299] [--workers 0]

Writes into a temporary folder and prints tiles/s with the machine it ran on.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from mtrmap.hardware import machine_summary
from mtrmap.terrain.batch import write_tiles
from mtrmap.terrain.tile import TileConfig


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--count", type=int, default=299)
    parser.add_argument("--workers", type=int, default=0, help="0 = all cores")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        write_tiles(Path(tmp), TileConfig(), args.count, seed=0, workers=args.workers)
        seconds = time.perf_counter() - start
    print(
        f"{args.count} tiles (21 m x 21 m, 4 cm) in {seconds:.1f} s "
        f"({args.count / seconds:.1f} tiles/s, workers={args.workers or 'all'}) "
        f"on {machine_summary()}"
    )


if __name__ == "__main__":
    main()
