"""Batch simulation into a dataset: shards, resume, local processes or Ray (docs/design.md §9).

The work is cut into shards of consecutive samples of one tile. A shard's samples depend only
on (seed, tile index, config), and MuJoCo is deterministic (for one release, on any CPU;
simulator.json records the release), so a shard gives the same bytes on any worker and in any
order; a shard file appears only when complete (atomic rename), so an interrupted run resumes
by skipping the shard files that exist.

The dataset folder is locked while it is written (one writer per folder). A run that fails
before its first shard (a damaged terrain file, Ctrl-C) removes what it created, so the folder
is left as it was found and the same command can be retried once the cause is fixed.
"""

from __future__ import annotations

import contextlib
import json
import shutil
import warnings
from collections import Counter
from pathlib import Path

import numpy as np
from tqdm import tqdm

from mtrmap import __version__
from mtrmap.config import from_dict
from mtrmap.data.dataset import (
    DATASET_FORMAT,
    MANIFEST,
    PLAN,
    load_dataset_tile,
    read_table,
    save_dataset_tile,
    sha256_file,
)
from mtrmap.errors import MtrmapError
from mtrmap.fsutil import (
    LOCK_NAME,
    atomic_write_bytes,
    folder_lock,
    refuse_if_locked,
    remove_stale_temporaries,
)
from mtrmap.hardware import machine_line
from mtrmap.io import load_elevation
from mtrmap.sim.mujoco_scene import import_mujoco
from mtrmap.sim.ray_backend import run_on_ray
from mtrmap.sim.sampling import SPLITS, assign_splits, samples_per_tile
from mtrmap.sim.shard import ShardJob, SimulateConfig, label_counts, plan_record, run_shard
from mtrmap.terrain.tile import UNREADABLE_NPZ
from mtrmap.workers import interruptible_map, resolve_workers, worker_pool

TILE_SUFFIXES = (".npz", ".tif", ".tiff")
SIMULATOR = "simulator.json"


# --- preparing a dataset folder -------------------------------------------------------------


def find_tiles(terrains: Path) -> list[Path]:
    """Terrain files in a folder (sorted), or the single file given."""
    if terrains.is_file():
        return [terrains]
    if not terrains.is_dir():
        raise MtrmapError(
            f"terrain folder {terrains} does not exist (make one with mtrmap terrain)"
        )
    files = sorted(p for p in terrains.iterdir() if p.suffix.lower() in TILE_SUFFIXES)
    if not files:
        raise MtrmapError(f"{terrains} holds no terrain files (.npz / .tif); run mtrmap terrain")
    return files


def _read_terrain(path: Path):
    """(elevation, kind_map, kind_names) of an mtrmap tile or any elevation map file.

    Raises MtrmapError naming the file when it is truncated or damaged.
    """
    try:
        return _read_terrain_file(path)
    except UNREADABLE_NPZ as err:
        raise MtrmapError(
            f"terrain file {path} is truncated or damaged ({type(err).__name__}: {err}); "
            "make it again (re-run the mtrmap terrain command that made it) or remove it"
        ) from None


def _read_terrain_file(path: Path):
    with_kinds = path.suffix == ".npz"
    if with_kinds:
        with np.load(path, allow_pickle=False) as data:
            with_kinds = "kind_map" in data.files
    if with_kinds:
        return load_dataset_tile(path)
    emap = load_elevation(path)
    return emap, np.zeros(emap.shape, np.uint8), ("unknown",)


def prepare(out: Path, terrains: Path, cfg: SimulateConfig) -> list[ShardJob]:
    """Create or re-open ``out``: copy tiles, record the plan, list every shard."""
    plan_text = json.dumps(
        {"format": DATASET_FORMAT, "config": plan_record(cfg)}, indent=2, sort_keys=True
    )
    plan_path = out / PLAN
    resuming = plan_path.is_file()
    if resuming and plan_path.read_text() != plan_text + "\n":
        raise MtrmapError(
            f"{out} holds a dataset made with another configuration or seed; "
            "use another --out or delete it"
        )
    if not resuming and not _unstarted(out):
        raise MtrmapError(f"{out} exists and is not an mtrmap dataset; choose an empty --out")
    files = find_tiles(terrains)
    (out / "tiles").mkdir(parents=True, exist_ok=True)
    (out / "shards").mkdir(exist_ok=True)
    remove_stale_temporaries(out / "tiles")
    remove_stale_temporaries(out / "shards")
    splits = assign_splits(len(files), cfg.plan, cfg.seed)
    jobs = []
    for index, (path, split) in enumerate(zip(files, splits, strict=True)):
        per_tile = samples_per_tile(cfg.plan, len(files), split)
        target = out / "tiles" / f"tile_{index:05d}.npz"
        # Without a plan, copies are an interrupted preparation's, maybe of other terrains.
        if not (resuming and target.is_file()):
            emap, kinds, names = _read_terrain(path)
            save_dataset_tile(target, emap, kinds, names)
        size = cfg.plan.shard_size
        jobs += [
            ShardJob(out, index, split, s, min(s + size, per_tile), per_tile, cfg)
            for s in range(0, per_tile, size)
        ]
    names = {f"tile_{i:05d}.npz": p.name for i, p in enumerate(files)}
    atomic_write_bytes(out / "sources.json", (json.dumps(names, indent=2) + "\n").encode())
    if not resuming:
        atomic_write_bytes(plan_path, (plan_text + "\n").encode())
    record_simulator(out)
    return jobs


def simulator_record() -> dict:
    """This run's simulator: MuJoCo's version and the machine (CPU and ISA)."""
    return {"mujoco": import_mujoco().__version__, "machine": machine_line()}


def record_simulator(out: Path) -> list[dict]:
    """Add this run's :func:`simulator_record` to ``out/simulator.json`` (the distinct records
    of every run that simulated into ``out``, in order) and return the list.

    A dataset resumed with another MuJoCo release warns: labels near a threshold change from
    one release to the next (docs/bench/label_agreement.txt), so its shards would mix two
    simulators' opinions. The CPU does not change them, and is recorded for the record.
    """
    path = out / SIMULATOR
    records = json.loads(path.read_text()) if path.is_file() else []
    now = simulator_record()
    versions = {r["mujoco"] for r in records}
    if versions and now["mujoco"] not in versions:
        warnings.warn(
            f"{out} was simulated with MuJoCo {', '.join(sorted(versions))} and this run uses "
            f"{now['mujoco']}: labels near a threshold differ between MuJoCo releases, so the "
            f"dataset will mix both. To continue it as it was made, pip install "
            f"mujoco=={records[0]['mujoco']}",
            stacklevel=2,
        )
    if now not in records:
        records.append(now)
        atomic_write_bytes(path, (json.dumps(records, indent=2) + "\n").encode())
    return records


def read_plan(root: Path) -> SimulateConfig:
    """The config a dataset folder was simulated with (its plan.json, as ``prepare`` wrote it)."""
    path = Path(root) / PLAN
    return from_dict(SimulateConfig, json.loads(path.read_text())["config"], where=str(path))


def _unstarted(out: Path) -> bool:
    """True if ``out`` is missing, empty, or holds only what a preparation killed before it
    wrote the plan leaves: tile copies, sources.json, no shard."""
    if not out.is_dir():
        return not out.exists()
    names = {p.name for p in out.iterdir()} - {LOCK_NAME}
    if not names <= {"tiles", "shards", "sources.json"}:
        return False
    tiles = list((out / "tiles").iterdir()) if (out / "tiles").is_dir() else []
    shards = list((out / "shards").iterdir()) if (out / "shards").is_dir() else []
    return all(p.name.startswith(("tile_", ".")) for p in tiles) and all(
        p.name.endswith(".tmp") for p in shards
    )


# --- running many ---------------------------------------------------------------------------

BACKENDS = ("local", "ray")


def simulate_dataset(
    terrains: Path,
    out: Path,
    cfg: SimulateConfig,
    workers: int = 0,
    backend: str = "local",
    address: str | None = None,
    only_splits: tuple[str, ...] = (),
) -> Path:
    """Simulate every shard not yet on disk, then write the manifest. Returns ``out``.

    ``only_splits`` (e.g. ``("val", "test")``) simulates only those splits' shards: the plan,
    the split of every tile and every simulated sample are those of the whole dataset (the
    manifest lists every tile), so the test figures of a model can be reproduced without
    paying for its training split, and a later run without the option adds the rest.

    Raises MtrmapError, before any work, for a bad worker count, backend or split, a folder
    another process is writing, or one holding another dataset; and for a damaged terrain
    file, naming it, after removing whatever this run had created.
    """
    workers = resolve_workers(workers)
    if backend not in BACKENDS:
        raise MtrmapError(f"unknown backend {backend!r}; use {' or '.join(BACKENDS)}")
    unknown = sorted(set(only_splits) - set(SPLITS))
    if unknown:
        raise MtrmapError(
            f"unknown split {unknown[0]!r} in --only-splits; use some of {', '.join(SPLITS)}"
        )
    refuse_if_locked(terrains)
    with folder_lock(out):
        jobs, chosen = _prepare_and_run(terrains, out, cfg, workers, backend, address, only_splits)
        write_manifest(out, chosen, cfg, tile_jobs=jobs)
    return out


def _chosen(jobs: list[ShardJob], only_splits: tuple[str, ...]) -> list[ShardJob]:
    """The shards to simulate and list: those of ``only_splits`` (all when empty), and those of
    every other split already complete on disk, so that a run with the option never drops what
    an earlier run simulated."""
    if not only_splits:
        return jobs
    present = {j.split for j in jobs}
    missing = sorted(set(only_splits) - present)
    if missing:
        raise MtrmapError(
            f"--only-splits {','.join(only_splits)}: this plan puts no tile in {missing[0]!r} "
            f"(its tiles are in {', '.join(sorted(present))})"
        )
    done = {s for s in present if all(j.path.is_file() for j in jobs if j.split == s)}
    keep = set(only_splits) | done
    return [j for j in jobs if j.split in keep]


def _prepare_and_run(
    terrains: Path,
    out: Path,
    cfg: SimulateConfig,
    workers: int,
    backend: str,
    address: str | None,
    only_splits: tuple[str, ...] = (),
) -> tuple[list[ShardJob], list[ShardJob]]:
    """prepare + run the shards :func:`_chosen` picks; returns (every job of the plan, those).
    A failure before the first new shard undoes what this run created."""
    before = _entries(out)
    try:
        jobs = prepare(out, terrains, cfg)
        chosen = _chosen(jobs, only_splits)
        _run([j for j in chosen if not j.path.is_file()], chosen, workers, backend, address)
    except BaseException:
        if not any(p.parent.name == "shards" for p in _entries(out) - before):
            _remove_new(out, before)
        raise
    return jobs, chosen


def _entries(out: Path) -> set[Path]:
    """Every path directly in ``out``, ``out/tiles`` and ``out/shards``."""
    folders = (out, out / "tiles", out / "shards")
    return {p for folder in folders if folder.is_dir() for p in folder.iterdir()}


def _remove_new(out: Path, before: set[Path]) -> None:
    """Remove the files and folders of ``out`` that are not in ``before`` (we hold the lock,
    so this run made them)."""
    for path in sorted(_entries(out) - before, reverse=True):  # a folder's files first
        if path.is_dir():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink(missing_ok=True)


def _run(
    todo: list[ShardJob], jobs: list[ShardJob], workers: int, backend: str, address: str | None
) -> None:
    """Simulate the shards of ``todo``, with a progress bar over all of ``jobs``."""
    total = sum(j.stop - j.start for j in jobs)
    bar = tqdm(
        total=total,
        initial=total - sum(j.stop - j.start for j in todo),
        desc="simulate",
        unit="sample",
        smoothing=0.05,
    )
    balance: Counter = Counter()
    results = execute_shards(todo, workers, backend, address)
    with bar, contextlib.closing(results):
        for job, result in results:
            balance.update(result["counts"])
            bar.update(job.stop - job.start)
            done = max(sum(balance.values()), 1)
            bar.set_postfix(
                trav=f"{balance['traversable'] / done:.0%}",
                invalid=f"{balance['invalid'] / done:.1%}",
            )


def execute_shards(
    todo: list[ShardJob], workers: int, backend: str = "local", address: str | None = None
):
    """(job, result) per shard of ``todo``, simulated in this process (``workers`` 1), in a
    local process pool or on Ray; workers stop with the caller (closing this generator)."""
    if backend == "ray":
        yield from run_on_ray(todo, address)
        return
    if workers == 1 or len(todo) <= 1:
        for job in todo:
            yield job, run_shard(job)
        return
    with worker_pool(workers) as pool:
        yield from zip(todo, interruptible_map(pool, run_shard, todo), strict=True)


def write_manifest(
    out: Path, jobs: list[ShardJob], cfg: SimulateConfig, tile_jobs: list[ShardJob] | None = None
) -> dict:
    """Checksum every tile and shard and write manifest.json (the dataset's table of contents).

    The shards are ``jobs``'; the tiles are those of ``tile_jobs`` (default: ``jobs``), so a
    dataset of some splits' shards can still list every tile: a sample's ``tile_index`` is its
    tile's position in that list."""
    tiles, shards, counts = {}, [], {}
    for job in jobs:
        table = read_table(job.path)
        c = label_counts(table["label"])
        shards.append(
            {
                "file": job.file,
                "tile_index": job.tile_index,
                "split": job.split,
                "samples": job.stop - job.start,
                "sha256": sha256_file(job.path),
                "counts": c,
            }
        )
        split_counts = counts.setdefault(job.split, Counter())
        split_counts.update(c)
        split_counts["samples"] += job.stop - job.start
    for job in jobs if tile_jobs is None else tile_jobs:
        if job.tile_index not in tiles:
            tiles[job.tile_index] = _tile_record(out, job)
    manifest = {
        "format": DATASET_FORMAT,
        "mtrmap_version": __version__,
        "seed": cfg.seed,
        "config": plan_record(cfg),
        "simulated_with": _simulated_with(out),
        "counts": {k: dict(v) for k, v in counts.items()},
        "tiles": [tiles[i] for i in sorted(tiles)],
        "shards": shards,
    }
    atomic_write_bytes(out / MANIFEST, (json.dumps(manifest, indent=2) + "\n").encode())
    return manifest


def _simulated_with(out: Path) -> list[dict]:
    path = out / SIMULATOR
    return json.loads(path.read_text()) if path.is_file() else []


def _tile_record(out: Path, job: ShardJob) -> dict:
    """The manifest entry of ``job``'s tile (its file in ``out/tiles``, checksummed)."""
    path = out / "tiles" / f"tile_{job.tile_index:05d}.npz"
    emap, _, _ = load_dataset_tile(path)
    return {
        "index": job.tile_index,
        "file": path.name,
        "name": path.stem,
        "split": job.split,
        "shape": list(emap.shape),
        "resolution": emap.resolution,
        "sha256": sha256_file(path),
    }
