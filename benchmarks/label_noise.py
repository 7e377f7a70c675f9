"""How repeatable is a label? The same samples driven again from a pose moved by less than a cell.

    python benchmarks/label_noise.py --data runs/v04rel/data --split test [--samples 4000]
        [--shift-cm 1] [--turn-deg 1] [--workers 0]

Each of ``--samples`` samples of the split (drawn with seed 0) is simulated again with the
dataset's own physics (its step and refinement), from its pose shifted by up to ``--shift-cm``
along x and y and turned by up to ``--turn-deg`` (uniform, seeded). A 4 cm elevation map cannot
tell such poses apart, so where the label changes, no model of the map can be right on both:
the agreement is a ceiling on what any model (teacher, student, baseline) can score against
these labels. Prints agreement and the balanced agreement per terrain type, with the machine.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from machine import machine_summary
from tqdm import tqdm

from mtrmap.config import from_dict
from mtrmap.data import Dataset
from mtrmap.data.dataset import PLAN, cells_near_kinds
from mtrmap.labels import label_arrays
from mtrmap.sim.rollout import OUTCOME_FIELDS, Rollout
from mtrmap.sim.shard import SimulateConfig
from mtrmap.workers import resolve_workers, worker_pool


def _tile_job(args) -> tuple[int, dict]:
    """Outcomes of one tile's jittered samples: (tile index, columns of OUTCOME_FIELDS)."""
    data, tile, cfg, rows, cols, xs, ys, headings = args
    emap, kinds, names = Dataset(data).tile(tile)
    coarse = Rollout(emap, cfg.sim)
    fine, refined = None, None
    if cfg.refine.kinds:
        refined = cells_near_kinds(
            kinds, names, cfg.refine.kinds, cfg.refine.reach_m, emap.resolution
        )
        if refined.any():
            physics = replace(cfg.sim.physics, timestep_s=cfg.refine.timestep_s)
            fine = Rollout(emap, replace(cfg.sim, physics=physics))
    outcomes = []
    for r, c, x, y, h in zip(rows, cols, xs, ys, headings, strict=True):
        rollout = fine if fine is not None and refined[r, c] else coarse
        outcomes.append(rollout.run(x, y, h))
    return tile, {k: [getattr(o, k) for o in outcomes] for k in OUTCOME_FIELDS}


def _results(jobs: list, workers: int):
    """_tile_job of every job, in order, in this process or in ``workers`` processes."""
    if workers == 1:
        yield from map(_tile_job, jobs)
        return
    with worker_pool(workers) as pool:
        yield from pool.map(_tile_job, jobs)


def jittered_labels(data: Path, split: str, n: int, shift_m: float, turn_rad: float, workers):
    """(original labels, jittered labels, kinds) of ``n`` samples of ``split``."""
    ds = Dataset(data)
    cfg = from_dict(SimulateConfig, json.loads((data / PLAN).read_text())["config"])
    s = ds.samples(split)
    valid = np.nonzero(s["label"] >= 0)[0]
    rng = np.random.default_rng(0)
    pick = np.sort(rng.choice(valid, min(n, valid.size), replace=False))
    cols = {k: np.asarray(v)[pick] for k, v in s.items()}
    dx, dy = rng.uniform(-shift_m, shift_m, (2, pick.size))
    dh = rng.uniform(-turn_rad, turn_rad, pick.size)
    jobs = []
    for tile in np.unique(cols["tile_index"]).tolist():
        m = cols["tile_index"] == tile
        jobs.append(
            (data, tile, cfg, cols["row"][m], cols["col"][m], cols["x"][m] + dx[m],
             cols["y"][m] + dy[m], cols["heading_rad"][m] + dh[m])
        )  # fmt: skip
    outcomes = {}
    with tqdm(total=pick.size, unit="sample") as bar:
        for (tile, out), job in zip(_results(jobs, workers), jobs, strict=True):
            outcomes[tile] = out
            bar.update(len(job[3]))
    order = np.argsort(cols["tile_index"], kind="stable")  # jobs went tile by tile
    merged = {k: np.concatenate([np.asarray(outcomes[t][k]) for t in sorted(outcomes)])
              for k in OUTCOME_FIELDS if k != "reason"}  # fmt: skip
    again = np.empty(pick.size, np.int8)
    again[order] = label_arrays(merged, cfg.labels)
    return cols["label"], again, np.asarray(cols["kind"])


def report(label: np.ndarray, again: np.ndarray, kinds: np.ndarray) -> str:
    ok = again >= 0
    lines = [
        f"{ok.sum()} samples driven again ({int((~ok).sum())} invalid after the move): "
        f"same label {np.mean(label[ok] == again[ok]):.2%}, "
        f"balanced {balanced(label[ok], again[ok]):.2%}"
    ]
    for kind in sorted(set(kinds)):
        m = ok & (kinds == kind)
        lines.append(
            f"  {kind:<20} {m.sum():6d}  same {np.mean(label[m] == again[m]):.1%}  "
            f"balanced {balanced(label[m], again[m]):.1%}  traversable {np.mean(label[m] == 1):.0%}"
        )
    return "\n".join(lines)


def balanced(truth: np.ndarray, other: np.ndarray) -> float:
    """Mean over the two classes of ``truth`` of the share ``other`` repeats (NaN if absent)."""
    rates = [np.mean(other[truth == c] == c) for c in (0, 1) if np.any(truth == c)]
    return float(np.mean(rates)) if len(rates) == 2 else float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--split", default="test", choices=("train", "val", "test"))
    parser.add_argument("--samples", type=int, default=4000)
    parser.add_argument("--shift-cm", type=float, default=1.0)
    parser.add_argument("--turn-deg", type=float, default=1.0)
    parser.add_argument("--workers", type=int, default=0, help="0 = all cores")
    args = parser.parse_args()
    if args.samples < 1 or args.shift_cm < 0 or args.turn_deg < 0:
        parser.error("--samples must be >= 1, --shift-cm and --turn-deg >= 0")
    start = time.perf_counter()
    label, again, kinds = jittered_labels(
        args.data, args.split, args.samples, args.shift_cm / 100, np.radians(args.turn_deg),
        resolve_workers(args.workers),
    )  # fmt: skip
    print(machine_summary())
    print(
        f"{args.split} of {args.data}, poses moved by up to {args.shift_cm:g} cm and "
        f"{args.turn_deg:g} deg, in {time.perf_counter() - start:.0f} s"
    )
    print(report(label, again, kinds))


if __name__ == "__main__":
    main()
