"""Fidelity check: do labels change when the physics timestep is made smaller?

    python benchmarks/sim_fidelity.py [--samples 3000] [--tiles 12] [--divisor 4] [--workers 0]
    python benchmarks/sim_fidelity.py --per-kind [--samples 120] [--divisor 4] [--step-ms 8]
        [--kinds stepping_stones,rings]

Simulates the same fixed samples (seed 0 tiles and plan) at the default timestep and at
``1 / divisor`` of it, and prints label agreement overall and per terrain type, the label
balance per terrain type and what each step costs. Target (issue): >= 97 % agreement with a
quarter of the step on every kind.

``--per-kind`` writes one tile per registered terrain kind (``--blocks`` blocks of that kind
only) and draws ``--samples`` samples on each, so every kind is measured on its own, also the
rare ones a mixed tile seldom draws; ``--kinds`` measures only those (the weak ones again, at
finer steps: does the agreement converge?).
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np

from mtrmap.data import Dataset
from mtrmap.hardware import machine_summary
from mtrmap.sim.batch import SimulateConfig, simulate_dataset
from mtrmap.sim.config import PhysicsConfig, SimConfig
from mtrmap.sim.sampling import PlanConfig
from mtrmap.terrain.batch import write_tiles
from mtrmap.terrain.tile import TileConfig


def simulate(tiles: Path, out: Path, physics: PhysicsConfig, samples: int, workers: int):
    """(samples table, seconds) of the plan's samples on ``tiles`` with ``physics``."""
    cfg = SimulateConfig(
        sim=SimConfig(physics=physics), plan=PlanConfig(samples=samples, force_split="train")
    )
    start = time.perf_counter()
    simulate_dataset(tiles, out, cfg, workers=workers)
    return Dataset(out).samples(), time.perf_counter() - start


def compare(tiles: Path, tmp: Path, steps, samples: int, workers: int):
    """Labels (kind, label at the default step, label at the fine step) and the two times."""
    (a, ta), (b, tb) = (
        simulate(tiles, tmp / name, physics, samples, workers)
        for name, physics in zip(("coarse", "fine"), steps, strict=True)
    )
    ok = (a["label"] >= 0) & (b["label"] >= 0)
    return a["kind"][ok], a["label"][ok], b["label"][ok], (ta, tb), int((~ok).sum())


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--samples", type=int, default=None, help="3000, or 120 per kind")
    parser.add_argument("--tiles", type=int, default=12)
    parser.add_argument("--step-ms", type=float, default=None, help="coarse step (default 8)")
    parser.add_argument("--divisor", type=int, default=4, help="fine step = coarse / this")
    parser.add_argument("--per-kind", action="store_true")
    parser.add_argument("--blocks", type=int, default=2, help="--per-kind: blocks per tile")
    parser.add_argument("--workers", type=int, default=0)
    parser.add_argument("--kinds", default="", help="--per-kind: only these (comma-separated)")
    args = parser.parse_args()
    kinds = [k for k in args.kinds.split(",") if k] or list(TileConfig().kind_names)
    unknown = sorted(set(kinds) - set(TileConfig().kind_names))
    if unknown:
        parser.error(f"unknown kinds {unknown}; kinds: {', '.join(TileConfig().kind_names)}")
    base = PhysicsConfig()
    if args.step_ms:
        base = dataclasses.replace(base, timestep_s=args.step_ms / 1000)
    fine = dataclasses.replace(base, timestep_s=base.timestep_s / args.divisor)
    parts, times, invalid = [], np.zeros(2), 0
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if args.per_kind:
            samples = args.samples or 120
            for kind in kinds:
                cfg = TileConfig(kinds=(kind,), blocks=args.blocks)
                write_tiles(tmp / kind / "tiles", cfg, 1, seed=0, workers=args.workers)
                *labels, t, bad = compare(
                    tmp / kind / "tiles", tmp / kind, (base, fine), samples, args.workers
                )
                parts.append(labels)
                times += t
                invalid += bad
        else:
            write_tiles(tmp / "tiles", TileConfig(), args.tiles, seed=0, workers=args.workers)
            *labels, t, invalid = compare(
                tmp / "tiles", tmp, (base, fine), args.samples or 3000, args.workers
            )
            parts.append(labels)
            times += t
    kinds, a, b = (np.concatenate(x) for x in zip(*parts, strict=True))
    agree = a == b
    print(
        f"timestep {base.timestep_s * 1000:g} ms vs {fine.timestep_s * 1000:g} ms on "
        f"{len(a)} samples ({'one tile per kind' if args.per_kind else f'{args.tiles} tiles'}):"
        f" label agreement {agree.mean():.1%}; simulation {times[0]:.0f} s vs {times[1]:.0f} s "
        f"(x{times[1] / times[0]:.1f})"
    )
    print(f"{'terrain':<20} {'samples':>7} {'agree':>7} {'traversable':>11}")
    rows = []
    for kind in sorted(set(kinds)):
        sel = kinds == kind
        rows.append((agree[sel].mean(), kind, sel.sum(), (a[sel] == 1).mean()))
    for share, kind, n, trav in sorted(rows):
        flag = "" if share >= 0.97 else "  < 97 %"
        print(f"{kind:<20} {n:>7} {share:>7.1%} {trav:>11.1%}{flag}")
    print(f"invalid samples: {invalid}; on {machine_summary()}")


if __name__ == "__main__":
    main()
