"""One shard of a batch simulation: the dataset's config, a shard job, and running it.

A shard is samples [start, stop) of one tile's plan; its samples depend only on (seed, tile
index, config), so it gives the same bytes on any worker (a local process or a Ray task).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from mtrmap.config import require, to_dict
from mtrmap.data.dataset import cells_near_kinds, load_dataset_tile, write_table
from mtrmap.drives import DEFAULT_DRIVE
from mtrmap.labels import LabelThresholds, label_arrays
from mtrmap.robot import robot_record_dict
from mtrmap.sim.config import SimConfig
from mtrmap.sim.rollout import OUTCOME_FIELDS, Rollout
from mtrmap.sim.sampling import PlanConfig, tile_plan


@dataclass(frozen=True)
class StepRefinement:
    """A finer integration step for the samples near some terrain kinds, whose sharp edges ask
    more of the integrator (``benchmarks/sim_fidelity.py --per-kind``; README, Simulation).

    Attributes:
        kinds: terrain kind names (as in the tiles' kind maps); empty = no refinement.
        timestep_s: the integration step of those samples.
        reach_m: a sample is refined when a cell of one of ``kinds`` lies within this distance
            of its cell. The robot's footprint, from its start (centre half a length behind
            the cell) to the end of the 0.24 m drive, stays within 1.13 m of the cell (Hunter
            SE), so 1.2 m covers every cell a refined kind's edge could touch it on.
    """

    kinds: tuple[str, ...] = ()
    timestep_s: float = 0.002
    reach_m: float = 1.2

    def __post_init__(self) -> None:
        require(self, timestep_s="(0, 0.02]", reach_m="[0, inf)")
        from mtrmap.terrain import check_kind_names  # the registry, not needed to simulate

        check_kind_names(self.kinds, "refine.kinds")


@dataclass(frozen=True)
class SimulateConfig:
    """Everything that determines a dataset (saved as plan.json)."""

    sim: SimConfig = field(default_factory=SimConfig)
    plan: PlanConfig = field(default_factory=PlanConfig)
    labels: LabelThresholds = field(default_factory=LabelThresholds)
    seed: int = 0
    refine: StepRefinement = field(default_factory=StepRefinement)


def plan_record(cfg: SimulateConfig) -> dict:
    """The config as plan.json and the manifest record it: without ``refine`` when it refines
    nothing, without the robot's ``drive`` when it is ackermann, without its later fields at
    their defaults (:func:`~mtrmap.robot.robot_record_dict`) and without the physics' wheel
    armature at 0, so datasets made before they existed still resume and keep their checksums."""
    record = to_dict(cfg)
    if not cfg.refine.kinds:
        del record["refine"]
    record["sim"]["robot"] = robot_record_dict(cfg.sim.robot)
    if cfg.sim.physics.wheel_armature_mass_ratio == 0:  # a later field, at its default
        del record["sim"]["physics"]["wheel_armature_mass_ratio"]
    if cfg.sim.robot.drive == DEFAULT_DRIVE:  # a later field, at its default
        del record["sim"]["robot"]["drive"]
    return record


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


@dataclass
class TileSimulation:
    """One tile's terrain models: at the dataset's step, and at the refined step for the
    cells ``refined`` (None when nothing is refined)."""

    rollout: Rollout
    fine: Rollout | None
    refined: np.ndarray | None  # (H, W) bool
    kinds: np.ndarray
    names: tuple[str, ...]

    def rollout_at(self, row: int, col: int) -> Rollout:
        return self.fine if self.fine is not None and self.refined[row, col] else self.rollout


# One tile's terrain models per worker at a time, reused by the shards of the same tile. The
# key holds the tile file (path, size, mtime) and the simulation config, not just the tile
# index: a process that simulates two datasets (in-process runs, benchmarks, tests) must never
# reuse the first one's terrain or physics for the second.
_WORKER_CACHE: dict[tuple, TileSimulation] = {}


def _simulation_for(job: ShardJob) -> TileSimulation:
    path = job.root / "tiles" / f"tile_{job.tile_index:05d}.npz"
    stat = path.stat()
    key = (str(path.resolve()), stat.st_size, stat.st_mtime_ns, repr((job.cfg.sim, job.cfg.refine)))
    if key not in _WORKER_CACHE:
        _WORKER_CACHE.clear()
        _WORKER_CACHE[key] = tile_simulation(path, job.cfg)
    return _WORKER_CACHE[key]


def tile_simulation(path: Path, cfg: SimulateConfig) -> TileSimulation:
    """The terrain models of the dataset tile at ``path`` under ``cfg``: a rollout at the
    dataset's step and, near the kinds ``cfg.refine`` names, one at the refined step
    (``rollout_at(row, col)`` picks a cell's)."""
    emap, kinds, names = load_dataset_tile(path)
    fine = refined = None
    refine = cfg.refine
    if refine.kinds:
        refined = cells_near_kinds(kinds, names, refine.kinds, refine.reach_m, emap.resolution)
    if refined is not None and refined.any():
        physics = replace(cfg.sim.physics, timestep_s=refine.timestep_s)
        fine = Rollout(emap, replace(cfg.sim, physics=physics))
    return TileSimulation(Rollout(emap, cfg.sim), fine, refined, kinds, names)


def run_shard(job: ShardJob) -> dict:
    """Simulate one shard, write its Parquet file, return its label counts."""
    tile = _simulation_for(job)
    plan = tile_plan(
        tile.rollout.raw_elevation,
        job.split,
        job.count,
        job.cfg.seed,
        job.tile_index,
        job.cfg.plan.edge_margin_m,
    )
    cols = {k: v[job.start : job.stop] for k, v in plan.items()}
    outcomes = [
        tile.rollout_at(r, c).run(x, y, h)
        for r, c, x, y, h in zip(
            cols["row"], cols["col"], cols["x"], cols["y"], cols["heading_rad"], strict=True
        )
    ]
    table = _table(job, cols, outcomes, tile.kinds, tile.names)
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
