"""Maps as robots see them: coverage on real lidar snapshots, scores on simulated lidar maps,
and what the unknown mask and the footprint policy cost.

    python benchmarks/sensor_maps.py --model src/mtrmap/pretrained/student \
        --clean-student runs/v02_student --data runs/release/data \
        --json docs/bench/sensor_maps.json > docs/bench/sensor_maps.txt

1. **Stair hall** (``../shared/data/real/elevation_mapping_cupy/elevationMap_{8..11}_*cm.png``,
   a robot's raw elevation layer at 0.03 m, resampled to the model's 0.04 m as ``mtrmap map
   --resample 0.04`` does): of the cells whose 0.5 m neighbourhood (a disc of radius 0.5 m) is
   at least half observed, the share that gets a value at any heading and at all 8, for each
   model (the clean-map one also with ``--fill-holes 3000``).
2. **Simulated lidar maps** of the dataset's test tiles (``mtrmap evaluate --sensor``): each
   tile from 3 random trajectories of 20 poses, with a VLP-16 and with an OS1-32.
3. **Cost at 20 m** (500 x 500 cells): the mask-input student with its footprint policy against
   the same network without the mask channel and with the receptive-field rule, PyTorch fp32,
   ``--repeats`` rounds timed in alternation in one process, medians.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from scipy import ndimage

sys.path.insert(0, str(Path(__file__).parent))
from machine import machine_summary  # noqa: E402

from mtrmap.checkpoint import read_meta  # noqa: E402
from mtrmap.config import from_dict  # noqa: E402
from mtrmap.io import load_elevation  # noqa: E402
from mtrmap.mapping.mtrmapper import MTrMapper  # noqa: E402
from mtrmap.models.multitcnn import MultiTCNN, MultiTCNNConfig  # noqa: E402
from mtrmap.sensing.lidar import lidar_preset  # noqa: E402
from mtrmap.workflows.sensor_eval import (  # noqa: E402
    SensorEvalConfig,
    evaluate_sensor,
    format_sensor_table,
)

REAL = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "real"
STAIR_HALL = {
    "elevationMap_8_139cm.png": 1.39,
    "elevationMap_9_308cm.png": 3.08,
    "elevationMap_10_277cm.png": 2.77,
    "elevationMap_11_278cm.png": 2.78,
}


def eligible(known: np.ndarray, resolution: float, radius_m: float = 0.5) -> np.ndarray:
    """(H, W) bool: cells whose disc of ``radius_m`` is at least half observed (off the map
    counts as unobserved)."""
    r = int(round(radius_m / resolution))
    yy, xx = np.mgrid[-r : r + 1, -r : r + 1]
    disc = (yy**2 + xx**2 <= r * r).astype(np.float64)
    seen = ndimage.correlate(known.astype(np.float64), disc, mode="constant")
    return seen >= 0.5 * disc.sum()


def stair_hall(models: dict[str, tuple[MTrMapper, int]]) -> list[dict]:
    rows = []
    for name, top in STAIR_HALL.items():
        raw = load_elevation(
            REAL / "elevation_mapping_cupy" / name,
            resolution=0.03,
            height_range=(0, top),
            png_layout="grid_map",
        )
        emap = raw.resample(0.04)
        ok = eligible(emap.valid, emap.resolution)
        row = {
            "map": name,
            "cells": int(ok.size),
            "known_share": float(emap.valid.mean()),
            "known_share_at_0.03": float(raw.valid.mean()),
            "eligible": int(ok.sum()),
        }
        for label, (mapper, fill) in models.items():
            trav = mapper.map(emap, fill_holes_cells=fill).mtrmap.trav
            finite = np.isfinite(trav)
            row[label] = {
                "any_heading": float(finite.any(0)[ok].mean()),
                "all_headings": float(finite.all(0)[ok].mean()),
                "all_cells_any_heading": float(finite.any(0).mean()),
            }
        rows.append(row)
    return rows


def policy_cost(model: Path, repeats: int) -> dict:
    """Median ms of a 500 x 500 map: the mask student (footprint policy, unseen penalty) and
    the same architecture with random weights without the mask (receptive-field rule), on a
    map with lidar-like gaps (every third row unknown) and on a complete one. The two are
    timed in alternation, and the ratio is the median of the per-round ratios: this machine's
    speed drifts by 20 % and more within a process, and alternation cancels the drift."""
    meta = read_meta(model)
    cfg = from_dict(MultiTCNNConfig, meta["model"], where="model")
    clean = MTrMapper(MultiTCNN(replace(cfg, mask_input=False)).eval(), 0.04, precision="fp32")
    masked = MTrMapper.from_checkpoint(model, backend="torch", precision="fp32")
    rng = np.random.default_rng(0)
    heights = ndimage.gaussian_filter(rng.normal(size=(500, 500)), 5).astype(np.float32)
    gappy = heights.copy()
    gappy[::3] = np.nan
    from mtrmap.grid import ElevationMap

    maps = {"complete": ElevationMap.from_array(heights, 0.04)}
    maps["lidar_rows"] = ElevationMap.from_array(gappy, 0.04)
    mappers = {"clean_model": clean, "mask_model_and_policy": masked}
    out = {"threads": torch.get_num_threads(), "repeats": repeats, "interleaved": True}
    # the clean model has no output within 22 cells of the edge; the mask model maps every cell
    cells = {"clean_model": (500 - 44) ** 2, "mask_model_and_policy": 500**2}
    for name, emap in maps.items():
        times = {label: [] for label in mappers}
        for mapper in mappers.values():
            mapper.map(emap)  # warm up
        for _ in range(repeats):
            for label, mapper in mappers.items():
                start = time.perf_counter()
                mapper.map(emap)
                times[label].append(time.perf_counter() - start)
        for label in mappers:
            out[f"{label}/{name}_ms"] = 1000 * statistics.median(times[label])
        pairs = zip(times["mask_model_and_policy"], times["clean_model"], strict=True)
        ratios = [m / c for m, c in pairs]
        out[f"ratio/{name}"] = statistics.median(ratios)
        out[f"ratio_per_output_cell/{name}"] = (
            out[f"ratio/{name}"] * cells["clean_model"] / cells["mask_model_and_policy"]
        )
    return out


def plot_figure(path: Path, mappers: dict, data: Path, k: int = 0) -> None:
    """Two rows: the stair hall (lidar snapshot, the clean-map student, the mask student) and a
    test tile (terrain, its lidar map, the mask student on both), heading k."""
    import matplotlib.pyplot as plt

    from mtrmap.data.dataset import Dataset
    from mtrmap.grid import COMPASS
    from mtrmap.viz import save_figure
    from mtrmap.viz.directions import draw_direction
    from mtrmap.viz.elevation import draw_elevation
    from mtrmap.workflows.evaluate import load_split
    from mtrmap.workflows.sensor_eval import scan_tiles

    hall = load_elevation(
        REAL / "elevation_mapping_cupy" / "elevationMap_8_139cm.png",
        resolution=0.03,
        height_range=(0, 1.39),
        png_layout="grid_map",
    ).resample(0.04)
    ds = Dataset(data)
    samples = load_split(ds, "test")
    cfg = SensorEvalConfig(trajectories=1)
    tile, _, lidar_map = next(scan_tiles(samples, lidar_preset("vlp16"), cfg, ds.robot()))
    terrain = samples.tiles[tile]
    mask, _ = mappers["mask"]
    clean, fill = mappers[next(k for k in mappers if k.startswith("clean_fill"))]
    panels = [
        ("stair hall: robot's map (0.04 m)", hall, None),
        (f"v0.2 clean-map student, --fill-holes {fill}", None, clean.map(hall, fill).mtrmap),
        ("mask student, footprint policy", None, mask(hall)),
        ("", None, None),
        (f"test tile {tile}: terrain", terrain, None),
        ("its VLP-16 map (20 poses)", lidar_map, None),
        ("mask student on the lidar map", None, mask(lidar_map)),
        ("mask student on the terrain", None, mask(terrain)),
    ]
    fig, axes = plt.subplots(2, 4, figsize=(17, 8.6), dpi=100, constrained_layout=True)
    image = None
    for ax, (title, emap, mtr) in zip(axes.ravel(), panels, strict=True):
        if emap is not None:
            draw_elevation(ax, emap, colorbar=False)
        elif mtr is not None:
            image = draw_direction(ax, mtr, k)
        else:
            ax.axis("off")
        ax.set_title(title, fontsize="small")
        ax.tick_params(labelsize="x-small")
    fig.colorbar(
        image,
        ax=axes,
        shrink=0.6,
        label=f"P(traversable) heading k={k} ({COMPASS[k]}); brown: unknown",
    )
    save_figure(fig, path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", type=Path, required=True, help="mask-input student")
    parser.add_argument("--clean-student", type=Path, required=True, help="clean-map student")
    parser.add_argument("--data", type=Path, required=True, help="dataset with a test split")
    parser.add_argument("--fill-holes", type=int, default=3000)
    parser.add_argument("--repeats", type=int, default=21)
    parser.add_argument("--cost-only", action="store_true", help="only part 3, the cost")
    parser.add_argument("--json", type=Path)
    parser.add_argument("--figure", type=Path, help="draw the stair hall and a lidar tile here")
    args = parser.parse_args()
    print(machine_summary())
    results = {"machine": machine_summary(), "model": str(args.model)}
    if args.cost_only:
        return report_cost(results, args)
    mappers = {
        "mask": (MTrMapper.from_checkpoint(args.model), 0),
        "clean": (MTrMapper.from_checkpoint(args.clean_student), 0),
        f"clean_fill{args.fill_holes}": (
            MTrMapper.from_checkpoint(args.clean_student),
            args.fill_holes,
        ),
    }
    results["clean_student"] = str(args.clean_student)
    results["stair_hall"] = stair_hall(mappers)
    print("stair hall: share of cells with >= half of their 0.5 m disc observed that get a value")
    for row in results["stair_hall"]:
        parts = [
            f"{k} {row[k]['any_heading']:.1%} any / {row[k]['all_headings']:.1%} all"
            for k in mappers
        ]
        print(f"  {row['map']:<28} {row['eligible']:>6} cells: " + "; ".join(parts))
    students = {"mask": (args.model, 0), "clean": (args.clean_student, args.fill_holes)}
    results["sensor_eval"] = {}
    for lidar in ("vlp16", "os1-32"):
        r = evaluate_sensor(students, args.data, lidar_preset(lidar), SensorEvalConfig())
        results["sensor_eval"][lidar] = r
        print(format_sensor_table(r))
    report_cost(results, args)
    if args.figure:
        plot_figure(args.figure, mappers, args.data)


def report_cost(results: dict, args: argparse.Namespace) -> None:
    results["policy_cost"] = cost = policy_cost(args.model, args.repeats)
    print(
        f"cost at 20 m (500 x 500, PyTorch fp32, {cost['threads']} threads, {cost['repeats']} "
        f"alternating rounds, medians): complete map: clean {cost['clean_model/complete_ms']:.0f}"
        f" ms, mask + policy {cost['mask_model_and_policy/complete_ms']:.0f} ms "
        f"(x{cost['ratio/complete']:.2f}); every third row unknown: clean "
        f"{cost['clean_model/lidar_rows_ms']:.0f} ms, mask + policy "
        f"{cost['mask_model_and_policy/lidar_rows_ms']:.0f} ms (x{cost['ratio/lidar_rows']:.2f})"
        f"; per output cell (the mask model also maps the 22-cell edge) "
        f"x{cost['ratio_per_output_cell/complete']:.2f} / "
        f"x{cost['ratio_per_output_cell/lidar_rows']:.2f}"
    )
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
