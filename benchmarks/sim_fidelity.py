"""Fidelity check: do labels change when the physics timestep is halved?

    python benchmarks/sim_fidelity.py [--samples 3000] [--tiles 12] [--workers 0]

Simulates the same fixed samples (seed 0 tiles and plan) at the default timestep and at half
of it, and prints label agreement overall and per terrain type, plus the label balance per
terrain type. Target (issue): >= 97 % agreement.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
from pathlib import Path

from machine import machine_summary

from mtrmap.data import Dataset
from mtrmap.sim.batch import SimulateConfig, simulate_dataset
from mtrmap.sim.config import PhysicsConfig, SimConfig
from mtrmap.sim.plan import PlanConfig
from mtrmap.terrain.batch import write_tiles
from mtrmap.terrain.tile import TileConfig


def simulate(tiles: Path, out: Path, physics: PhysicsConfig, samples: int, workers: int):
    cfg = SimulateConfig(
        sim=SimConfig(physics=physics), plan=PlanConfig(samples=samples, force_split="train")
    )
    simulate_dataset(tiles, out, cfg, workers=workers)
    return Dataset(out).samples()


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--samples", type=int, default=3000)
    parser.add_argument("--tiles", type=int, default=12)
    parser.add_argument("--workers", type=int, default=0)
    args = parser.parse_args()
    base = PhysicsConfig()
    half = dataclasses.replace(base, timestep_s=base.timestep_s / 2)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        write_tiles(tmp / "tiles", TileConfig(), args.tiles, seed=0, workers=args.workers)
        a = simulate(tmp / "tiles", tmp / "a", base, args.samples, args.workers)
        b = simulate(tmp / "tiles", tmp / "b", half, args.samples, args.workers)
    ok = (a["label"] >= 0) & (b["label"] >= 0)
    agree = a["label"][ok] == b["label"][ok]
    print(
        f"timestep {base.timestep_s * 1000:g} ms vs {half.timestep_s * 1000:g} ms on "
        f"{ok.sum()} samples ({args.tiles} tiles): label agreement {agree.mean():.1%}"
    )
    print(f"{'terrain':<12} {'samples':>7} {'agree':>7} {'traversable':>11}")
    kinds = a["kind"][ok]
    for kind in sorted(set(kinds)):
        sel = kinds == kind
        trav = (a["label"][ok][sel] == 1).mean()
        print(f"{kind:<12} {sel.sum():>7} {agree[sel].mean():>7.1%} {trav:>11.1%}")
    print(f"invalid: {(a['label'] < 0).sum()} / {(b['label'] < 0).sum()}; on {machine_summary()}")


if __name__ == "__main__":
    main()
