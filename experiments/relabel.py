"""Relabel one split of a dataset with other physics: the same samples at another step.

    python experiments/relabel.py --data runs/release/data --split test --timestep 0.004 \\
        --out runs/release_test_4ms [--workers 0]

A shard's samples depend only on (seed, tile index, split, plan), not on the physics, so the
split's shards simulated again with ``--timestep`` hold the same poses at the same cells with
labels from the other step. Only the dataset's step is replaced: samples the dataset refines
(``refine``: near the kinds it names) keep its refined step. The result is a dataset of that
split's samples only (its manifest lists every tile, counts nothing else), which ``mtrmap
evaluate --data OUT --split SPLIT`` scores like the original.
Prints the label agreement with the original, overall and per terrain type, and the machine.

Why: a test split simulated at 8 ms (v0.2's) carries the labels that step gets wrong near
sharp edges (README, Simulation: 98.2 % agreement with 2 ms on the procedural kinds); a model
trained on finer-step labels is scored against those errors. Scoring it on the same samples
relabelled at its own step separates the physics from the model.
"""

from __future__ import annotations

import argparse
import shutil
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from mtrmap.data import Dataset
from mtrmap.data.dataset import sha256_file
from mtrmap.errors import MtrmapError
from mtrmap.fsutil import folder_lock
from mtrmap.hardware import machine_summary
from mtrmap.sim.batch import execute_shards, prepare, read_plan, write_manifest
from mtrmap.sim.shard import SimulateConfig
from mtrmap.workers import resolve_workers


def relabel_config(data: Path, timestep_s: float) -> SimulateConfig:
    """The dataset's own simulation config (its plan.json) with the physics step replaced."""
    cfg = read_plan(data)
    physics = replace(cfg.sim.physics, timestep_s=timestep_s)
    return replace(cfg, sim=replace(cfg.sim, physics=physics))


def relabel(data: Path, out: Path, split: str, timestep_s: float, workers: int):
    """Simulate ``split`` of ``data`` again at ``timestep_s`` into ``out``; returns (samples
    simulated by this call, seconds): a rerun resumes, simulating only the missing shards."""
    if out.resolve() == data.resolve():
        raise MtrmapError(f"--out must be a new folder, not the dataset {data} itself")
    cfg = relabel_config(data, timestep_s)
    start = time.perf_counter()
    with folder_lock(out):
        every = prepare(out, data / "tiles", cfg)
        jobs = [j for j in every if j.split == split]
        if not jobs:
            raise MtrmapError(f"{data} has no {split} samples")
        for t in Dataset(data).manifest["tiles"]:  # prepare() copied them: the same files
            if sha256_file(out / "tiles" / t["file"]) != t["sha256"]:
                raise MtrmapError(f"{out / 'tiles' / t['file']} is not {data}'s tile")
        todo = [j for j in jobs if not j.path.is_file()]  # resumes like `mtrmap simulate`
        with tqdm(total=sum(j.stop - j.start for j in todo), unit="sample") as bar:
            for job, _ in execute_shards(todo, workers):
                bar.update(job.stop - job.start)
        # every tile listed (a sample's tile_index is its position in the list), one write
        write_manifest(out, jobs, cfg, tile_jobs=every)
        shutil.copyfile(data / "sources.json", out / "sources.json")
    return sum(j.stop - j.start for j in todo), time.perf_counter() - start


def agreement(data: Path, out: Path, split: str) -> str:
    """Label agreement of the two datasets' ``split``, overall and per terrain type."""
    a = Dataset(data).samples(split=split)
    b = Dataset(out).samples(split=split)
    key = ["tile_index", "sample_index"]
    if not all(np.array_equal(a[k], b[k]) for k in key + ["x", "y", "heading_rad"]):
        raise MtrmapError("the relabelled samples are not the original ones (plan changed?)")
    ok = (a["label"] >= 0) & (b["label"] >= 0)
    same = a["label"][ok] == b["label"][ok]
    kinds = np.asarray(a["kind"])[ok]
    lines = [
        f"label agreement on {ok.sum()} samples: {same.mean():.2%} "
        f"(traversable {np.mean(a['label'][ok] == 1):.1%} -> {np.mean(b['label'][ok] == 1):.1%};"
        f" {int((~ok).sum())} invalid in either)"
    ]
    for kind in sorted(set(kinds)):
        m = kinds == kind
        lines.append(f"  {kind:<20} {m.sum():6d}  {same[m].mean():.2%}")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--data", type=Path, required=True, help="the dataset to relabel")
    parser.add_argument("--split", default="test", choices=("train", "val", "test"))
    parser.add_argument("--timestep", type=float, required=True, help="physics step in s")
    parser.add_argument("--out", type=Path, required=True, help="new dataset folder")
    parser.add_argument("--workers", type=int, default=0, help="0 = all cores")
    args = parser.parse_args()
    if not args.timestep > 0:
        parser.error(f"--timestep must be > 0 s, got {args.timestep}")
    workers = resolve_workers(args.workers)
    n, seconds = relabel(args.data, args.out, args.split, args.timestep, workers)
    print(machine_summary())
    print(
        f"{args.split} of {args.data} relabelled at {args.timestep * 1e3:g} ms: "
        f"{n} samples simulated in {seconds:.0f} s ({workers} workers)"
    )
    print(agreement(args.data, args.out, args.split))


if __name__ == "__main__":
    main()
