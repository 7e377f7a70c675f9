"""How repeatable is a label? The same samples driven again from a pose moved by less than a cell.

    python experiments/label_noise.py --data runs/v04rel/data --split test [--samples 4000]
        [--shift-cm 1] [--turn-deg 1] [--workers 0]

Each of ``--samples`` valid samples of the split (drawn with seed 0) is simulated again with
the dataset's own physics (its step and refinement), from its pose shifted by up to
``--shift-cm`` along x and y and turned by up to ``--turn-deg`` (uniform, seeded). A 4 cm
elevation map cannot tell such poses apart, and a robot is never exactly at a cell centre, so
a label that changes under the move is a knife edge: right or wrong by luck, for any model of
the map. The share that repeats says how much of a model's error such labels can explain
(not a ceiling: the scored samples themselves are deterministic). Prints the share and the
balanced share per terrain type, with the machine."""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from mtrmap.data import Dataset
from mtrmap.hardware import machine_summary
from mtrmap.labels import label_arrays
from mtrmap.sim.batch import read_plan
from mtrmap.sim.rollout import OUTCOME_FIELDS
from mtrmap.sim.shard import SimulateConfig, tile_simulation
from mtrmap.workers import resolve_workers, worker_pool


@dataclass(frozen=True)
class MovedSamples:
    """The moved poses of one tile's samples: (n,) cell rows and columns, world x, y (m) and
    headings (rad)."""

    data: Path
    tile: int
    cfg: SimulateConfig
    rows: np.ndarray
    cols: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray


def _drive(job: MovedSamples) -> dict[str, list]:
    """Outcomes (columns of OUTCOME_FIELDS) of driving ``job``'s poses, each cell with the
    rollout the dataset would simulate it with."""
    record = Dataset(job.data).tiles[job.tile]
    sim = tile_simulation(record.path, job.cfg)
    outcomes = [
        sim.rollout_at(r, c).run(x, y, h)
        for r, c, x, y, h in zip(job.rows, job.cols, job.x, job.y, job.heading, strict=True)
    ]
    return {k: [getattr(o, k) for o in outcomes] for k in OUTCOME_FIELDS}


def _results(jobs: list[MovedSamples], workers: int):
    """_drive of every job, in order, in this process or in ``workers`` processes."""
    if workers == 1:
        yield from map(_drive, jobs)
        return
    with worker_pool(workers) as pool:
        yield from pool.map(_drive, jobs)


def jittered_labels(
    data: Path, split: str, n: int, shift_m: float, turn_rad: float, workers: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(n,) int8 labels, (n,) int8 labels after the move (-1 = invalid) and (n,) terrain kinds
    of ``n`` valid samples of ``split`` (all of them when it has fewer)."""
    ds = Dataset(data)
    cfg = read_plan(data)
    s = ds.samples(split)
    valid = np.nonzero(s["label"] >= 0)[0]
    rng = np.random.default_rng(0)
    pick = np.sort(rng.choice(valid, min(n, valid.size), replace=False))
    cols = {k: np.asarray(v)[pick] for k, v in s.items()}
    dx, dy = rng.uniform(-shift_m, shift_m, (2, pick.size))
    dh = rng.uniform(-turn_rad, turn_rad, pick.size)
    tiles = np.unique(cols["tile_index"]).tolist()
    where = [np.nonzero(cols["tile_index"] == t)[0] for t in tiles]
    jobs = [
        MovedSamples(data, t, cfg, cols["row"][i], cols["col"][i], cols["x"][i] + dx[i],
                     cols["y"][i] + dy[i], cols["heading_rad"][i] + dh[i])
        for t, i in zip(tiles, where, strict=True)
    ]  # fmt: skip
    again = np.empty(pick.size, np.int8)
    with tqdm(total=pick.size, unit="sample") as bar:
        for i, out in zip(where, _results(jobs, workers), strict=True):
            fields = {k: np.asarray(v) for k, v in out.items() if k != "reason"}
            again[i] = label_arrays(fields, cfg.labels)
            bar.update(len(i))
    return cols["label"], again, np.asarray(cols["kind"])


def report(label: np.ndarray, again: np.ndarray, kinds: np.ndarray) -> str:
    """The share of (n,) ``label`` that (n,) ``again`` repeats, overall and per terrain kind
    (samples invalid after the move left out)."""
    ok = again >= 0
    lines = [
        f"{ok.sum()} samples driven again ({int((~ok).sum())} invalid after the move): "
        f"same label {np.mean(label[ok] == again[ok]):.2%}, "
        f"balanced {balanced(label[ok], again[ok]):.2%}"
    ]
    for kind in sorted(set(kinds)):
        m = ok & (kinds == kind)
        if not m.any():
            lines.append(f"  {kind:<20} {0:6d}  (every sample invalid after the move)")
            continue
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
