"""How much do a skid robot's labels change when its wheels are geared (wheel armature)?

    python benchmarks/armature_labels.py [--robot src/mtrmap/robots/scout_mini.yaml]
        [--tiles 4] [--samples 1200] [--ratio 1.0] [--json OUT.json]

The drives of a skid robot use geared wheels (``PhysicsConfig.wheel_armature_mass_ratio``,
:func:`mtrmap.sim.drive.drive_physics`) so that it turns as friction lets it; its labels, and
every shipped dataset, were simulated on bare wheels. This simulates one plan twice with the
``robot`` preset's simulation for ``--robot`` (its tiles: seed 1, not a training run's), once
each way, and reports the share of samples whose label is the same, the label balance of
each, and the terrain kinds of the samples that differ.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
from collections import Counter
from pathlib import Path

import numpy as np

from mtrmap.data import Dataset
from mtrmap.hardware import machine_summary
from mtrmap.labels import TRAVERSABLE
from mtrmap.robots import load_robot
from mtrmap.sim.batch import simulate_dataset
from mtrmap.sim.sampling import PlanConfig
from mtrmap.terrain.batch import write_tiles
from mtrmap.workflows.pipeline import pipeline_config, with_robot

ROBOTS = Path(__file__).resolve().parents[1] / "src" / "mtrmap" / "robots"
TILE_SEED = 1


def labels(tiles: Path, out: Path, cfg, workers: int) -> dict[tuple[int, int], tuple[int, str]]:
    """(tile, sample) -> (label, terrain kind) of the dataset ``cfg`` simulates on ``tiles``."""
    simulate_dataset(tiles, out, cfg, workers=workers)
    s = Dataset(out).samples()
    keys = zip(s["tile_index"].tolist(), s["sample_index"].tolist(), strict=True)
    return dict(zip(keys, zip(s["label"].tolist(), s["kind"].tolist(), strict=True), strict=True))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--robot", type=Path, default=ROBOTS / "scout_mini.yaml")
    parser.add_argument("--tiles", type=int, default=4)
    parser.add_argument("--samples", type=int, default=1200)
    parser.add_argument("--ratio", type=float, default=1.0, help="the geared wheels' armature")
    parser.add_argument("--workers", type=int, default=0)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    robot = load_robot(args.robot)
    preset = with_robot(pipeline_config("robot"), robot)
    bare = dataclasses.replace(
        preset.simulate, plan=PlanConfig(samples=args.samples, force_split="train")
    )
    physics = dataclasses.replace(bare.sim.physics, wheel_armature_mass_ratio=args.ratio)
    geared = dataclasses.replace(bare, sim=dataclasses.replace(bare.sim, physics=physics))
    with tempfile.TemporaryDirectory() as tmp:
        tiles = Path(tmp) / "tiles"
        write_tiles(tiles, preset.terrain.tile, args.tiles, TILE_SEED, args.workers)
        a = labels(tiles, Path(tmp) / "bare", bare, args.workers)
        b = labels(tiles, Path(tmp) / "geared", geared, args.workers)
    keys = sorted(a.keys() & b.keys())
    same = np.array([a[k][0] == b[k][0] for k in keys])
    out = {
        "robot": robot.robot.name,
        "wheel_armature_mass_ratio": args.ratio,
        "samples": len(keys),
        "same_label": round(float(same.mean()), 4),
        "changed_label": round(1 - float(same.mean()), 4),
        "traversable_bare": round(float(np.mean([a[k][0] == TRAVERSABLE for k in keys])), 4),
        "traversable_geared": round(float(np.mean([b[k][0] == TRAVERSABLE for k in keys])), 4),
        "differ_by_kind": dict(Counter(a[k][1] for k, s in zip(keys, same, strict=True) if not s)),
        "machine": machine_summary(),
    }
    print(json.dumps(out, indent=1))
    if args.json:
        args.json.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
