"""Writing many tiles: parallel, resumable, reproducible (``mtrmap terrain``).

A re-run into the same folder makes only the tiles that are missing or unreadable, so an
interrupted run resumes where it stopped. The folder is locked while it is written, and its
``terrain_config.json`` is written only once the first tile is made: a run that fails before
that (too big a tile, a bad option) leaves nothing that would block a retry with other options.
"""

from __future__ import annotations

import contextlib
import json
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from mtrmap.config import to_dict
from mtrmap.errors import MtrmapError
from mtrmap.fsutil import atomic_write_bytes, folder_lock, remove_stale_temporaries
from mtrmap.memory import format_bytes, memory_limit_bytes
from mtrmap.terrain.tile import UNREADABLE_NPZ, TileConfig, generate_tile, save_tile
from mtrmap.workers import interruptible_map, resolve_workers, worker_pool

CONFIG_NAME = "terrain_config.json"


def tile_path(out: Path, index: int) -> Path:
    return out / f"tile_{index:05d}.npz"


def _make(args: tuple[Path, TileConfig, int, int]) -> Path:
    out, cfg, seed, index = args
    path = tile_path(out, index)
    save_tile(generate_tile(cfg, seed, index), path)
    return path


def _config_record(cfg: TileConfig, seed: int) -> dict:
    return {"seed": seed, "tile": to_dict(cfg)}


def _refuse_other_config(out: Path, cfg: TileConfig, seed: int) -> None:
    """Refuse a folder whose recorded config or seed is not this run's."""
    path = out / CONFIG_NAME
    if not path.is_file():
        return
    try:
        recorded = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise MtrmapError(
            f"{path} is unreadable ({err}); delete it to let the tiles' own records decide"
        ) from None
    if recorded != _config_record(cfg, seed):
        raise MtrmapError(
            f"{out} holds tiles made with another config or seed ({path}); "
            "choose another --out or delete that folder"
        )


def _record_config(out: Path, cfg: TileConfig, seed: int) -> None:
    path = out / CONFIG_NAME
    if not path.is_file():
        atomic_write_bytes(path, (json.dumps(_config_record(cfg, seed), indent=2) + "\n").encode())


def check_tile_memory(cfg: TileConfig, workers: int) -> int:
    """How many of ``workers`` can generate tiles at once in the memory available.

    Raises MtrmapError, before anything is allocated, when one tile needs more than the limit.
    """
    need, limit = cfg.memory_bytes, memory_limit_bytes()
    if limit is None:
        return workers
    if need > limit:
        raise MtrmapError(
            f"a {cfg.size_m:g} m tile at {cfg.resolution_m:g} m is {cfg.cells} x {cfg.cells} "
            f"cells and needs about {format_bytes(need)} of memory to generate; the limit is "
            f"{format_bytes(limit)} (80% of the memory available now). Use a smaller --size-m "
            "or a coarser --resolution"
        )
    return max(1, min(workers, limit // need))


def tile_problem(path: Path, cfg: TileConfig, seed: int, index: int) -> str | None:
    """Why the existing ``path`` is not tile ``index`` of (cfg, seed), or None if it is.

    Reads every array, so a truncated or damaged file (a failed checksum in the archive) is
    found. Raises MtrmapError for a readable tile made with another config or seed, which must
    not be silently replaced.
    """
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {name: data[name] for name in data.files}  # reading checks each CRC
        stamp = (str(arrays["config"]), int(arrays["seed"]), int(arrays["index"]))
        shapes = {arrays["heights"].shape, arrays["kind_map"].shape}
    except UNREADABLE_NPZ as err:
        return f"unreadable ({type(err).__name__}: {err})"
    if stamp != (json.dumps(to_dict(cfg), sort_keys=True), seed, index):
        raise MtrmapError(
            f"{path} was made with another config, seed or index; "
            "choose another --out or delete that folder"
        )
    if shapes != {(cfg.cells, cfg.cells)}:
        return f"its arrays have shapes {sorted(shapes)}, not {(cfg.cells, cfg.cells)}"
    return None


def _tiles_to_make(out: Path, cfg: TileConfig, seed: int, count: int) -> list[int]:
    """Indices of the tiles that are missing or unreadable; says which ones are remade."""
    todo = []
    for i in range(count):
        path = tile_path(out, i)
        problem = tile_problem(path, cfg, seed, i) if path.is_file() else "missing"
        if problem and problem != "missing":
            tqdm.write(f"{path} is {problem}: making it again", file=sys.stderr)
        if problem:
            todo.append(i)
    return todo


def write_tiles(out: Path, cfg: TileConfig, count: int, seed: int, workers: int = 0) -> list[Path]:
    """Generate tiles 0..count-1 into ``out``, skipping those already there and intact.

    Tile i depends only on (cfg, seed, i), so the result is the same for any worker count and
    an interrupted run resumes where it stopped. Raises MtrmapError for a bad count or worker
    count, a tile too big for the memory, or a folder another process is writing.
    """
    if count < 1:
        raise MtrmapError(f"--count must be at least 1, got {count}")
    workers = check_tile_memory(cfg, resolve_workers(workers))
    with folder_lock(out):
        remove_stale_temporaries(out)
        _refuse_other_config(out, cfg, seed)
        todo = _tiles_to_make(out, cfg, seed, count)
        if todo:
            _make_tiles([(out, cfg, seed, i) for i in todo], workers, count)
        _record_config(out, cfg, seed)
    return [tile_path(out, i) for i in range(count)]


def _make_tiles(jobs: list[tuple[Path, TileConfig, int, int]], workers: int, count: int) -> None:
    """Make the tiles of ``jobs``; the config is recorded as soon as the first one is made."""
    out, cfg, seed, _ = jobs[0]
    bar = tqdm(total=count, initial=count - len(jobs), desc="tiles", unit="tile")
    with bar, contextlib.closing(_made(jobs, workers)) as made:
        for _ in made:
            _record_config(out, cfg, seed)
            bar.update()


def _made(jobs: list[tuple[Path, TileConfig, int, int]], workers: int):
    if workers == 1 or len(jobs) <= 1:
        yield from map(_make, jobs)
        return
    with worker_pool(workers) as pool:
        yield from interruptible_map(pool, _make, jobs)
