"""``mtrmap bench``: how fast MTrMaps are made on this machine (DESIGN §8, paper Table I/II).

Student maps are timed end to end on 10, 15 and 20 m maps (250, 375, 500 cells at 4 cm) with
PyTorch and ONNX Runtime (median of repeats after a warm-up). The sliding-window teacher is
timed on a small map and scaled by cell count (said so in the output). Patch classification
rates are batched.
"""

from __future__ import annotations

import json
import os
import platform
import resource
import time
from pathlib import Path

import numpy as np
import torch

from mtrmap.errors import MtrmapError
from mtrmap.fsutil import atomic_write_bytes
from mtrmap.grid import ElevationMap
from mtrmap.mapping.mtrmapper import MTrMapper
from mtrmap.train.checkpoint import read_meta

SIDES_M = (10, 15, 20)


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return f"{cpu}, {os.cpu_count()} cores"


def test_map(side_cells: int, resolution: float) -> ElevationMap:
    """A generated terrain crop of the given size (fixed seed)."""
    from mtrmap.terrain.tile import TileConfig, generate_tile

    tile = generate_tile(TileConfig(size_m=max(21.0, side_cells * resolution + 1)), seed=0)
    return tile.elevation.crop(slice(0, side_cells), slice(0, side_cells))


def _median_seconds(fn, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def _teacher_seconds_per_cell(teacher_path: Path, res: float) -> float:
    from mtrmap.mapping.sliding_teacher import sliding_window_teacher
    from mtrmap.models.registry import load_model

    teacher = load_model(teacher_path)
    length = read_meta(teacher_path)["robot"]["length_m"]
    emap = test_map(44 + 24, res)  # 24 x 24 interior cells x 8 headings
    seconds = _median_seconds(lambda: sliding_window_teacher(teacher, emap, length), 2)
    return seconds / 24**2


def _patch_rate(model, shape, batch: int = 256, repeats: int = 5) -> float:
    x = torch.randn(batch, *shape) * 0.05
    with torch.no_grad():
        seconds = _median_seconds(lambda: model(x), repeats)
    return batch / seconds


def run_bench(
    student: Path,
    teacher: str | Path | None = None,
    json_out=None,
    threads: int = 0,
    repeats: int = 10,
) -> dict:
    """Measure and return the benchmark results (and write them as JSON)."""
    from mtrmap.models.registry import load_model

    threads = threads or os.cpu_count() or 1
    torch.set_num_threads(threads)
    meta = read_meta(student)
    res = float(meta["resolution"])
    results: dict = {
        "machine": machine(),
        "threads": threads,
        "torch": torch.__version__,
        "resolution_m": res,
        "model": str(student),
        "maps": {},
    }
    mappers = {
        "torch": MTrMapper.from_checkpoint(student, threads=threads, precision="fp32"),
        "torch-bf16": MTrMapper.from_checkpoint(student, threads=threads, precision="bf16"),
    }
    try:
        mappers["onnx"] = MTrMapper.from_checkpoint(student, backend="onnx", threads=threads)
    except MtrmapError as err:
        results["onnx_error"] = str(err)
    for side in SIDES_M:
        cells = int(round(side / res))
        emap = test_map(cells, res)
        results["maps"][str(side)] = {
            name: 1.0 / _median_seconds(lambda m=m, e=emap: m.map(e), repeats)
            for name, m in mappers.items()
        }
    best = max(mappers, key=lambda n: results["maps"]["10"][n])
    results["backend"] = best
    results["student_fps"] = {k: v[best] for k, v in results["maps"].items()}
    teacher_path = Path(teacher) if teacher else _teacher_of(student)
    if teacher_path is not None:
        per_cell = _teacher_seconds_per_cell(teacher_path, res)
        results["teacher_fps"] = {
            str(s): 1.0 / (per_cell * int(round(s / res)) ** 2) for s in SIDES_M
        }
        results["teacher_timing"] = "sliding window timed on 24 x 24 cells, scaled by cell count"
        results["speedup_10m"] = results["student_fps"]["10"] / results["teacher_fps"]["10"]
        results["teacher_patches_per_s"] = _patch_rate(load_model(teacher_path), (27, 27))
    results["student_patches_per_s"] = _patch_rate(load_model(student), (45, 45))
    results["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    if json_out:
        atomic_write_bytes(Path(json_out), (json.dumps(results, indent=2) + "\n").encode())
    return results


def _teacher_of(student: Path) -> Path | None:
    """The teacher checkpoint beside a student (shipped model or pipeline run folder)."""
    for candidate in (
        Path(student).parent / "teacher",
        Path(student).parent.parent / "teacher" / "best",
    ):
        if (candidate / "checkpoint.json").is_file():
            return candidate
    return None


def format_bench(r: dict) -> str:
    lines = [
        f"machine: {r['machine']}, {r['threads']} threads, torch {r['torch']}",
        f"{'map':>6} {'cells':>9} "
        + " ".join(f"{b + ' fps':>11}" for b in r["maps"]["10"])
        + f" {'teacher fps':>12}",
    ]
    for side, fps in r["maps"].items():
        cells = int(round(int(side) / r["resolution_m"]))
        teacher = r.get("teacher_fps", {}).get(side)
        lines.append(
            f"{side + ' m':>6} {f'{cells}²':>9} "
            + " ".join(f"{v:>11.1f}" for v in fps.values())
            + f" {(f'{teacher:.2e}' if teacher else '-'):>12}"
        )
    if "teacher_fps" in r:
        lines.append(
            f"student ({r['backend']}) vs sliding-window teacher at 10 m: "
            f"{r['speedup_10m']:,.0f}x ({r['teacher_timing']})"
        )
        lines.append(
            f"patch classification: teacher {r['teacher_patches_per_s']:.0f}/s, "
            f"student {r['student_patches_per_s']:.0f}/s (batch 256)"
        )
    lines.append(f"peak memory {r['peak_rss_mb']:.0f} MB")
    return "\n".join(lines)
