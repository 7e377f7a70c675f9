"""Re-simulating shards of a finished dataset and comparing them with the originals
(``mtrmap info DATASET --resimulate N``): a dataset that was killed and resumed, or moved
between machines, is checked against what an uninterrupted run on this machine makes.

A shard depends only on (seed, tile, config) and the MuJoCo release (docs/bench/
label_agreement.txt), so under the dataset's own release a re-simulated shard is
byte-identical; under another release its raw outcomes differ and some labels near a
threshold may too, which the comparison counts.
"""

from __future__ import annotations

import dataclasses
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mtrmap.data.dataset import Dataset, read_table, sha256_file
from mtrmap.sim.batch import prepare, read_plan
from mtrmap.sim.shard import run_shard


@dataclass(frozen=True)
class ShardCheck:
    """One re-simulated shard: identical bytes, or how many labels differ of how many."""

    file: str
    identical: bool
    labels_differ: int
    samples: int


def resimulate_shards(root: Path, count: int, seed: int = 1) -> list[ShardCheck]:
    """Re-simulate ``count`` shards of the dataset at ``root`` (drawn with ``seed``) from
    scratch in a temporary folder and compare each with the original."""
    root = Path(root)
    ds = Dataset(root)
    expected = {s["file"]: s["sha256"] for s in ds.manifest["shards"]}
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        fresh = Path(tmp) / "fresh"
        fresh.mkdir()
        shutil.copy(root / "plan.json", fresh / "plan.json")
        jobs = [j for j in prepare(fresh, root / "tiles", read_plan(root)) if j.file in expected]
        pick = np.random.default_rng(seed).choice(len(jobs), min(count, len(jobs)), replace=False)
        for i in sorted(pick):
            job = dataclasses.replace(jobs[i], root=fresh)
            run_shard(job)
            original = root / "shards" / job.file  # as on disk (--verify checks the manifest)
            same = sha256_file(job.path) == sha256_file(original)
            new = read_table(job.path)["label"]
            old = read_table(original)["label"]
            out.append(ShardCheck(job.file, same, int((new != old).sum()), len(old)))
    return out
