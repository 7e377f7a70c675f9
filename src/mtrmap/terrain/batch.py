"""Writing many tiles: parallel, resumable, reproducible (``mtrmap terrain``)."""

from __future__ import annotations

import json
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from tqdm import tqdm

from mtrmap.config import to_dict
from mtrmap.errors import MtrmapError
from mtrmap.fsutil import atomic_write_bytes
from mtrmap.terrain.tile import TileConfig, generate_tile, save_tile

CONFIG_NAME = "terrain_config.json"


def tile_path(out: Path, index: int) -> Path:
    return out / f"tile_{index:05d}.npz"


def _make(args: tuple[Path, TileConfig, int, int]) -> Path:
    out, cfg, seed, index = args
    path = tile_path(out, index)
    save_tile(generate_tile(cfg, seed, index), path)
    return path


def _claim_folder(out: Path, cfg: TileConfig, seed: int) -> None:
    """Record the config in ``out``; refuse a folder that holds tiles of another config."""
    record = {"seed": seed, "tile": to_dict(cfg)}
    path = out / CONFIG_NAME
    if path.is_file():
        if json.loads(path.read_text()) != record:
            raise MtrmapError(
                f"{out} holds tiles made with another config or seed ({path}); "
                "choose another --out or delete that folder"
            )
        return
    atomic_write_bytes(path, (json.dumps(record, indent=2) + "\n").encode())


def write_tiles(out: Path, cfg: TileConfig, count: int, seed: int, workers: int = 0) -> list[Path]:
    """Generate tiles 0..count-1 into ``out``, skipping those already there.

    Tile i depends only on (cfg, seed, i), so the result is the same for any worker count and
    an interrupted run resumes where it stopped.
    """
    if count < 1:
        raise MtrmapError(f"--count must be at least 1, got {count}")
    out.mkdir(parents=True, exist_ok=True)
    _claim_folder(out, cfg, seed)
    todo = [i for i in range(count) if not tile_path(out, i).is_file()]
    workers = workers or os.cpu_count() or 1
    jobs = [(out, cfg, seed, i) for i in todo]
    bar = tqdm(total=count, initial=count - len(todo), desc="tiles", unit="tile")
    with bar:
        if workers == 1 or len(jobs) <= 1:
            for job in jobs:
                _make(job)
                bar.update()
        else:
            with ProcessPoolExecutor(workers) as pool:
                for _ in pool.map(_make, jobs, chunksize=4):
                    bar.update()
    return [tile_path(out, i) for i in range(count)]
