"""One shard of a batch simulation: the dataset's config, a shard job, and running it.

A shard is samples [start, stop) of one tile's plan; its samples depend only on (seed, tile
index, config), so it gives the same bytes on any worker (a local process or a Ray task).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mtrmap.data.dataset import load_dataset_tile, write_table
from mtrmap.labels import LabelThresholds, label_arrays
from mtrmap.sim.config import SimConfig
from mtrmap.sim.plan import PlanConfig, tile_plan
from mtrmap.sim.rollout import OUTCOME_FIELDS, Rollout


@dataclass(frozen=True)
class SimulateConfig:
    """Everything that determines a dataset (saved as plan.json)."""

    sim: SimConfig = field(default_factory=SimConfig)
    plan: PlanConfig = field(default_factory=PlanConfig)
    labels: LabelThresholds = field(default_factory=LabelThresholds)
    seed: int = 0


@dataclass(frozen=True)
class ShardJob:
    """Samples [start, stop) of tile ``tile_index``'s plan."""

    root: Path
    tile_index: int
    split: str
    start: int
    stop: int
    count: int  # samples planned for the whole tile
    cfg: SimulateConfig

    @property
    def file(self) -> str:
        return f"shard_t{self.tile_index:05d}_{self.start // self.cfg.plan.shard_size:04d}.parquet"

    @property
    def path(self) -> Path:
        return self.root / "shards" / self.file


# One terrain model per worker at a time, reused by the shards of the same tile. The key holds
# the tile file (path, size, mtime) and the simulation config, not just the tile index: a
# process that simulates two datasets (in-process runs, benchmarks, tests) must never reuse the
# first one's terrain or physics for the second.
_WORKER_CACHE: dict[tuple, tuple[Rollout, np.ndarray, tuple[str, ...]]] = {}


def _rollout_for(job: ShardJob):
    path = job.root / "tiles" / f"tile_{job.tile_index:05d}.npz"
    stat = path.stat()
    key = (str(path.resolve()), stat.st_size, stat.st_mtime_ns, repr(job.cfg.sim))
    if key not in _WORKER_CACHE:
        _WORKER_CACHE.clear()
        emap, kinds, names = load_dataset_tile(path)
        _WORKER_CACHE[key] = (Rollout(emap, job.cfg.sim), kinds, names)
    return _WORKER_CACHE[key]


def run_shard(job: ShardJob) -> dict:
    """Simulate one shard, write its Parquet file, return its label counts."""
    rollout, kinds, names = _rollout_for(job)
    plan = tile_plan(
        rollout.raw_elevation,
        job.split,
        job.count,
        job.cfg.seed,
        job.tile_index,
        job.cfg.plan.edge_margin_m,
    )
    cols = {k: v[job.start : job.stop] for k, v in plan.items()}
    outcomes = [
        rollout.run(x, y, h)
        for x, y, h in zip(cols["x"], cols["y"], cols["heading_rad"], strict=True)
    ]
    table = _table(job, cols, outcomes, kinds, names)
    write_table(job.path, table)
    return {"file": job.file, "counts": label_counts(table["label"])}


def _table(job, cols, outcomes, kinds, names) -> dict:
    n = job.stop - job.start
    table = {
        "tile_index": np.full(n, job.tile_index, np.int32),
        "sample_index": np.arange(job.start, job.stop, dtype=np.int64),
        "split": [job.split] * n,
        "row": cols["row"].astype(np.int32),
        "col": cols["col"].astype(np.int32),
        "x": cols["x"],
        "y": cols["y"],
        "heading_rad": cols["heading_rad"],
        "direction": cols["direction"].astype(np.int8),
        "kind": [names[k] for k in kinds[cols["row"], cols["col"]]],
    }
    for name in OUTCOME_FIELDS:
        values = [getattr(o, name) for o in outcomes]
        table[name] = values if name == "reason" else np.asarray(values)
    table["label"] = label_arrays(table, job.cfg.labels)
    return table


def label_counts(labels: np.ndarray) -> dict[str, int]:
    return {
        "traversable": int((labels == 1).sum()),
        "non_traversable": int((labels == 0).sum()),
        "invalid": int((labels == -1).sum()),
    }
