"""``mtrmap bench``: how fast MTrMaps are made on this machine (docs/design.md §8, paper
Table I/II).

What is timed, and how it is counted (medians of ``repeats`` runs after a warm-up, never the
best run):

- **Student maps, end to end** (``MTrMapper.map``: unknown handling, inference, output) on
  10, 15 and 20 m maps (250, 375, 500 cells at 4 cm), each twice: a clean map, and the same
  map as a lidar on the robot at its centre sees it (rings, blind zone, shadows; about half
  of it unknown, ``mtrmap.sensing.visibility``), with every backend: PyTorch fp32, PyTorch bf16
  (native only with AMX / AVX-512 BF16, emulated and slower elsewhere: reported either way)
  and ONNX Runtime fp32.
- **FLOPs and fraction of peak**: each rate comes with the student's FLOPs per map (2 x
  multiply-adds, every layer at its own unpadded size) and the GFLOP/s it reaches as a
  fraction of the machine's measured fp32 matmul peak (``mtrmap.hardware.peak_gflops``).
- **Sliding-window teacher**: timed on 24 x 24 classified cells and scaled by the cells it
  classifies on each map (those 22 or more from the edge, (side - 44)^2), not all cells.
- **Patch classification** counts the same work for both networks: one *cell-heading* is one
  (cell, heading) classified. A teacher patch is one cell-heading; a student 45 x 45 patch
  gives all 8 headings of its cell.
- The machine's CPU, ISA features (AVX2, AVX-512, VNNI, AVX512-BF16, AMX), oneDNN cap and
  library versions are recorded beside the rates.
"""

from __future__ import annotations

import json
import os
import resource
import sys
from pathlib import Path

import numpy as np
import torch

from mtrmap.config import from_dict
from mtrmap.errors import MtrmapError
from mtrmap.fsutil import atomic_write_bytes
from mtrmap.grid import NUM_DIRECTIONS, ElevationMap
from mtrmap.hardware import (
    machine,
    machine_line,
    median_seconds,
    native_bf16,
    onnxruntime_version,
    peak_gflops,
)
from mtrmap.mapping.mtrmapper import MTrMapper
from mtrmap.mapping.sliding_teacher import sliding_window_teacher
from mtrmap.models.checkpoint import read_meta
from mtrmap.models.multitcnn import RECEPTIVE_FIELD, MultiTCNNConfig, macs_per_cell, macs_per_map
from mtrmap.models.registry import load_model
from mtrmap.robot import RobotSpec
from mtrmap.sensing.visibility import observed
from mtrmap.terrain.tile import TileConfig, generate_tile

SIDES_M = (10, 15, 20)
TEACHER_CELLS = 24  # the sliding-window teacher is timed on 24 x 24 classified cells


def test_map(side_cells: int, resolution: float) -> ElevationMap:
    """A generated terrain crop of the given size (fixed seed)."""
    tile = generate_tile(TileConfig(size_m=max(21.0, side_cells * resolution + 1)), seed=0)
    return tile.elevation.crop(slice(0, side_cells), slice(0, side_cells))


def sensor_view(emap: ElevationMap) -> ElevationMap:
    """``emap`` as a lidar at its centre cell observes it (unobserved cells NaN)."""
    seen = observed(emap, (emap.shape[0] // 2, emap.shape[1] // 2))
    return emap.replace(heights=np.where(seen, emap.heights, np.nan))


def bench_maps(side_cells: list[int], res: float, input_map: ElevationMap | None):
    """{name: (clean map, sensor-like map)} to time: generated squares, or the user's map."""
    if input_map is not None:
        _check_size(input_map.shape, "--input")
        return {"input": (input_map, sensor_view(input_map))}
    for n in side_cells:
        _check_size((n, n), "--sides")
    return {f"{n * res:g}": (e, sensor_view(e)) for n in side_cells for e in [test_map(n, res)]}


def _check_size(shape, what: str) -> None:
    if min(shape) < RECEPTIVE_FIELD:
        raise MtrmapError(
            f"{what}: a {shape[1]} x {shape[0]}-cell map is smaller than the student's "
            f"{RECEPTIVE_FIELD} x {RECEPTIVE_FIELD}-cell receptive field, so no cell gets a "
            f"value; bench maps of at least {RECEPTIVE_FIELD} cells a side"
        )


def _mappers(student: Path, results: dict) -> dict[str, MTrMapper]:
    mappers = {
        "torch-fp32": MTrMapper.from_checkpoint(student, precision="fp32"),
        "torch-bf16": MTrMapper.from_checkpoint(student, precision="bf16"),
    }
    try:
        mappers["onnx-fp32"] = MTrMapper.from_checkpoint(
            student, backend="onnx", threads=torch.get_num_threads()
        )
    except MtrmapError as err:
        results["onnx_error"] = str(err)
    return mappers


def _map_rates(mappers, maps, cfg: MultiTCNNConfig, peak: dict, repeats: int) -> dict:
    out = {}
    for name, (clean, sensor) in maps.items():
        h, w = clean.shape
        flops = 2 * macs_per_map(cfg, h, w)
        entry = {
            "cells": [h, w],
            "gflop_per_map": flops / 1e9,
            "unknown_fraction_sensor": float(np.isnan(sensor.heights).mean()),
        }
        for kind, emap in (("clean", clean), ("sensor", sensor)):
            entry[kind] = {}
            for backend, m in mappers.items():
                fps = 1.0 / median_seconds(lambda m=m, e=emap: m.map(e), repeats)
                entry[kind][backend] = {
                    "fps": fps,
                    "fraction_of_peak": flops * fps / 1e9 / _peak_for(backend, peak),
                }
        out[name] = entry
    return out


def _peak_for(backend: str, peak: dict) -> float:
    """The peak a backend's rate is a share of: the bf16 matmul's for native bf16, else fp32."""
    return peak.get("matmul_bf16", peak["matmul"]) if backend.endswith("bf16") else peak["matmul"]


def _teacher_rates(teacher_path: Path, maps: dict, res: float, rf: int) -> dict:
    """The teacher's rate over the cells a student of receptive field ``rf`` classifies."""
    teacher = load_model(teacher_path)
    robot = from_dict(RobotSpec, read_meta(teacher_path)["robot"], where="teacher robot")
    small = test_map(rf - 1 + TEACHER_CELLS, res)
    margin = rf // 2  # the cells the student classifies in the same map
    seconds = median_seconds(
        lambda: sliding_window_teacher(teacher, small, robot, margin=margin), 2
    )
    per_cell = seconds / TEACHER_CELLS**2
    classified = {
        name: (clean.shape[0] - rf + 1) * (clean.shape[1] - rf + 1)
        for name, (clean, _) in maps.items()
    }
    return {
        "fps": {name: 1.0 / (per_cell * n) for name, n in classified.items()},
        "classified_cells": classified,
        "timing": f"sliding window timed on {TEACHER_CELLS} x {TEACHER_CELLS} classified cells "
        "x 8 headings, scaled by the cells each map classifies ((side - 44)^2)",
        "cell_headings_per_s": _patch_rate(teacher, (teacher.cfg.patch_cells,) * 2, headings=1),
    }


def _patch_rate(model, shape, headings: int, batch: int = 256, repeats: int = 5) -> float:
    """Classified (cell, heading) pairs per second for batches of patches of ``shape``, each
    patch classifying ``headings`` headings of its cell (teacher 1, student 8)."""
    x = torch.randn(batch, *shape) * 0.05
    with torch.no_grad():
        seconds = median_seconds(lambda: model(x), repeats)
    return batch * headings / seconds


def run_bench(
    student: Path,
    teacher: str | Path | None = None,
    json_out=None,
    threads: int = 0,
    repeats: int = 10,
    sides_m: tuple[float, ...] = SIDES_M,
    input_map: ElevationMap | None = None,
) -> dict:
    """Measure and return the benchmark results (and write them as JSON); see the module doc.

    ``threads`` 0 uses every core. ``input_map`` times the user's map instead of the
    generated squares of ``sides_m`` metres.
    """
    threads = threads or os.cpu_count() or 1
    torch.set_num_threads(threads)
    meta = read_meta(student)
    res = float(meta["resolution"])
    cfg = load_model(student).cfg
    maps = bench_maps([int(round(s / res)) for s in sides_m], res, input_map)
    peak = peak_gflops()
    results: dict = {
        "command": " ".join(["mtrmap", *sys.argv[1:]]) if sys.argv[0].endswith("mtrmap") else "",
        "machine": machine(),
        "machine_line": machine_line(),
        "threads": threads,
        "torch": torch.__version__,
        "onnxruntime": onnxruntime_version(),
        "peak_gflops": peak,
        "resolution_m": res,
        "model": {
            "path": str(student),
            "config": meta["model"],
            "macs_per_cell": macs_per_cell(cfg),
        },
        "repeats": repeats,
    }
    mappers = _mappers(student, results)
    results["maps"] = _map_rates(mappers, maps, cfg, peak, repeats)
    results["bf16_native"] = native_bf16()
    first = next(iter(results["maps"].values()))
    best = max(mappers, key=lambda b: first["clean"][b]["fps"])
    results["backend"] = best
    results["student_fps"] = {k: v["clean"][best]["fps"] for k, v in results["maps"].items()}
    results["student_cell_headings_per_s"] = _patch_rate(
        load_model(student), (cfg.receptive_field,) * 2, headings=NUM_DIRECTIONS
    )
    teacher_path = Path(teacher) if teacher else _teacher_of(student)
    if teacher_path is not None:
        results["teacher"] = _teacher_rates(teacher_path, maps, res, cfg.receptive_field)
        name = next(iter(results["maps"]))
        results["speedup"] = {
            "map": name,
            "ratio": results["student_fps"][name] / results["teacher"]["fps"][name],
        }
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
    """The results as the table ``mtrmap bench`` prints."""
    backends = list(next(iter(r["maps"].values()))["clean"])
    peak = r["peak_gflops"]
    lines = [
        f"machine: {r['machine_line']}, {r['threads']} threads, torch {r['torch']}, "
        f"onnxruntime {r['onnxruntime'] or '-'}; bf16 "
        + ("native" if r["bf16_native"] else "emulated (slower than fp32 here)"),
        f"measured fp32 peak: matmul {peak['matmul']:.1f} GFLOP/s, dense 3x3 conv "
        f"{peak['conv3x3_w16']:.1f} GFLOP/s; student {r['model']['macs_per_cell']:,} "
        "multiply-adds per output cell",
        f"maps per second (median of {r['repeats']}), in brackets the share of the measured "
        "matmul peak (fp32; bf16's own where bf16 is native"
        + (f": {peak['matmul_bf16']:.0f} GFLOP/s" if "matmul_bf16" in peak else "")
        + "):",
        f"{'map':>8} {'GFLOP':>6} {'input':>7} "
        + " ".join(f"{b:>17}" for b in backends)
        + f" {'teacher':>9}",
    ]
    teacher = r.get("teacher", {}).get("fps", {})
    for name, m in r["maps"].items():
        for kind in ("clean", "sensor"):
            first = kind == "clean"
            label = "clean" if first else f"{m['unknown_fraction_sensor']:.0%} unk"
            gflop = f"{m['gflop_per_map']:.1f}" if first else ""
            t = f"{teacher[name]:.2e}" if first and name in teacher else ""
            rates = " ".join(
                f"{m[kind][b]['fps']:>9.1f} ({m[kind][b]['fraction_of_peak']:>4.0%})"
                for b in backends
            )
            where = (f"{name} m" if name != "input" else "input") if first else ""
            lines.append(f"{where:>8} {gflop:>6} {label:>7} {rates} {t:>9}")
    lines.append(
        f"fastest on clean maps: {r['backend']}; patch classification: student "
        f"{r['student_cell_headings_per_s']:,.0f} cell-headings/s"
        + (
            f", teacher {r['teacher']['cell_headings_per_s']:,.0f} cell-headings/s (batch 256)"
            if "teacher" in r
            else ""
        )
    )
    if "speedup" in r:
        lines.append(
            f"student ({r['backend']}) vs sliding-window teacher on the "
            + (f"{r['speedup']['map']} m map" if r["speedup"]["map"] != "input" else "input map")
            + ": "
            f"{r['speedup']['ratio']:,.0f}x ({r['teacher']['timing']})"
        )
    lines.append(f"peak memory {r['peak_rss_mb']:.0f} MB")
    return "\n".join(lines)
