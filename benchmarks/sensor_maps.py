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
   tile from 3 random trajectories of 20 poses, with a VLP-16 and with an OS1-32. Each student
   is scored at P >= 0.5 and at its balanced operating point (the tau of
   ``mtrmap.train.metrics.balanced_threshold`` fitted on its map of the clean validation
   tiles), so that the false-traversable rates of two models compare at the same rule.
3. **Cost at 20 m** (500 x 500 cells): the mask-input student with its footprint policy against
   the same network without the mask channel and with the receptive-field rule, on the same
   map and for the same output cells, PyTorch fp32, ``--repeats`` rounds timed in alternation
   in one process, medians (:func:`policy_cost`).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from scipy import ndimage

from mtrmap.config import from_dict  # noqa: E402
from mtrmap.evaluation.sensor_eval import (  # noqa: E402
    SensorEvalConfig,
    evaluate_sensor,
    format_sensor_table,
    operating_points,
)
from mtrmap.hardware import machine_summary  # noqa: E402
from mtrmap.io import load_elevation  # noqa: E402
from mtrmap.mapping.mtrmapper import MTrMapper  # noqa: E402
from mtrmap.models.checkpoint import read_meta  # noqa: E402
from mtrmap.models.multitcnn import MultiTCNN, MultiTCNNConfig  # noqa: E402
from mtrmap.sensing.lidar import lidar_preset  # noqa: E402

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
    """Median ms of mapping 20 m: the mask student (footprint policy, unseen penalty) and the
    same architecture with random weights without the mask (receptive-field rule), on a map
    with lidar-like gaps (every third row unknown) and on a complete one.

    Two comparisons: the same 500 x 500 map (the clean model leaves its 22-cell edge
    unmapped, the mask model maps it), and the same 500 x 500 output (the clean model reads
    the 544 x 544 map around it, which it needs for those cells). All mappers are timed in
    alternation, and each ratio is the median of the per-round ratios: this machine's speed
    drifts by 20 % and more within a process, and alternation cancels the drift."""
    meta = read_meta(model)
    cfg = from_dict(MultiTCNNConfig, meta["model"], where="model")
    clean = MTrMapper.from_model(
        MultiTCNN(replace(cfg, mask_input=False)).eval(), 0.04, footprint_m=(0.82, 0.69)
    )
    masked = MTrMapper.from_checkpoint(model, backend="torch", precision="fp32")
    rng = np.random.default_rng(0)
    wide = ndimage.gaussian_filter(rng.normal(size=(544, 544)), 5).astype(np.float32)
    gappy_wide = wide.copy()
    gappy_wide[::3] = np.nan
    from mtrmap.grid import ElevationMap

    def crop(heights):  # the 20 m map the mask model reads: the wide map less 22 cells a side
        return ElevationMap.from_array(heights[22:-22, 22:-22], 0.04)

    runs = {  # (mapper, map) per label, per map
        name: {
            "clean_model": (clean, crop(heights)),
            "clean_model_same_output": (clean, ElevationMap.from_array(heights, 0.04)),
            "mask_model_and_policy": (masked, crop(heights)),
        }
        for name, heights in (("complete", wide), ("lidar_rows", gappy_wide))
    }
    out = {"threads": torch.get_num_threads(), "repeats": repeats, "interleaved": True}
    for name, pairs in runs.items():
        times = {label: [] for label in pairs}
        for mapper, emap in pairs.values():
            mapper.map(emap)  # warm up
        for _ in range(repeats):
            for label, (mapper, emap) in pairs.items():
                start = time.perf_counter()
                mapper.map(emap)
                times[label].append(time.perf_counter() - start)
        for label in pairs:
            out[f"{label}/{name}_ms"] = 1000 * statistics.median(times[label])
        mask = times["mask_model_and_policy"]
        bases = {"ratio": "clean_model", "ratio_same_output": "clean_model_same_output"}
        for ratio, base in bases.items():
            per_round = [m / c for m, c in zip(mask, times[base], strict=True)]
            out[f"{ratio}/{name}"] = statistics.median(per_round)
    return out


def plot_figure(path: Path, mappers: dict, data: Path, k: int = 0) -> None:
    """Two rows: the stair hall (lidar snapshot, the clean-map student, the mask student) and a
    test tile (terrain, its lidar map, the mask student on both), heading k."""
    import matplotlib.pyplot as plt

    from mtrmap.data.dataset import Dataset
    from mtrmap.evaluation.evaluate import load_split
    from mtrmap.evaluation.sensor_eval import scan_tiles
    from mtrmap.grid import COMPASS
    from mtrmap.viz import save_figure
    from mtrmap.viz.directions import draw_direction
    from mtrmap.viz.elevation import draw_elevation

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
    results["operating_points"] = taus = operating_points(students, args.data)
    print(
        "balanced operating points (fitted on the clean val tiles): "
        + ", ".join(f"{name} P >= {tau:.2f}" for name, tau in taus.items())
    )
    results["sensor_eval"] = {}
    for lidar in ("vlp16", "os1-32"):
        r = evaluate_sensor(
            students, args.data, lidar_preset(lidar), SensorEvalConfig(), thresholds=taus
        )
        results["sensor_eval"][lidar] = r
        print(format_sensor_table(r))
    report_cost(results, args)
    if args.figure:
        plot_figure(args.figure, mappers, args.data)


def report_cost(results: dict, args: argparse.Namespace) -> None:
    results["policy_cost"] = cost = policy_cost(args.model, args.repeats)
    print(
        f"cost at 20 m (PyTorch fp32, {cost['threads']} threads, {cost['repeats']} alternating "
        "rounds, medians of per-round ratios):"
    )
    for name, label in (("complete", "complete map"), ("lidar_rows", "every third row unknown")):
        print(
            f"  {label}: same 500 x 500 map: clean {cost[f'clean_model/{name}_ms']:.0f} ms "
            f"(456 x 456 mapped), mask + policy {cost[f'mask_model_and_policy/{name}_ms']:.0f}"
            f" ms (500 x 500 mapped), x{cost[f'ratio/{name}']:.2f}; same 500 x 500 output: "
            f"clean {cost[f'clean_model_same_output/{name}_ms']:.0f} ms (from 544 x 544), "
            f"x{cost[f'ratio_same_output/{name}']:.2f}"
        )
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
