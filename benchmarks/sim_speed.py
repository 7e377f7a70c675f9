"""Simulation speed: samples per CPU-second per core, real-time factor, projected dataset time.

    python benchmarks/sim_speed.py [--samples 1000] [--tiles 4]

Runs one worker process on paper-size tiles (seed 0) so wall time is CPU time of one core,
then projects the paper's 1.57 M samples onto all cores of this machine.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from mtrmap.data import Dataset
from mtrmap.hardware import machine_summary
from mtrmap.sim.batch import SimulateConfig, simulate_dataset
from mtrmap.sim.sampling import PlanConfig
from mtrmap.terrain.batch import write_tiles
from mtrmap.terrain.tile import TileConfig

PAPER_SAMPLES = 1_098_000 + 236_000 + 236_000


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--samples", type=int, default=1000)
    parser.add_argument("--tiles", type=int, default=4)
    args = parser.parse_args()
    cfg = SimulateConfig(plan=PlanConfig(samples=args.samples, force_split="train"))
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        write_tiles(tmp / "tiles", TileConfig(), args.tiles, seed=0, workers=1)
        cpu0, wall0 = time.process_time(), time.perf_counter()
        simulate_dataset(tmp / "tiles", tmp / "data", cfg, workers=1)
        cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
        s = Dataset(tmp / "data").samples()
    simulated = float((s["settle_time_s"] + s["drive_time_s"]).sum())
    rate = len(s["label"]) / cpu
    cores = os.cpu_count() or 1
    hours = PAPER_SAMPLES / (rate * cores) / 3600
    print(
        f"{len(s['label'])} samples on {args.tiles} tiles: {rate:.1f} samples per CPU-second "
        f"(one core), real-time factor {simulated / wall:.0f}x, {(s['label'] == 1).mean():.0%} "
        f"traversable"
    )
    print(f"projected: paper's {PAPER_SAMPLES:,} samples in {hours:.1f} h on {cores} cores")
    print(f"machine: {machine_summary()}")


if __name__ == "__main__":
    main()
