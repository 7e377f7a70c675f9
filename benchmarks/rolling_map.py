"""Incremental updates on a rolling map: a robot drives, its lidar re-observes, the map moves.

    python benchmarks/rolling_map.py [--side-m 20] [--frames 40] [--tolerance-m 0.005]
                                     [--json docs/bench/rolling.json]

The world is a generated 30 m tile. The robot drives across it at 0.5 m/s (``--speed-mps``; 0:
it stands still); the lidar runs at 10 Hz, so the robot-centred window moves 5 cm (1-2 cells)
per frame. Every frame the cells
the lidar sees from the robot (``mtrmap.sensing.visibility``: rings, blind zone, shadows) are
fused into the map as a running mean of measurements with 2 cm noise, as an elevation
mapper does; cells never seen are unknown. Each frame is mapped twice, by
``MTrMapper.map`` (everything) and by ``RollingMTrMapper.update`` (only what changed), and
the script reports the median time per frame of both, the share of outputs recomputed, and
how far the incremental map is from the full one (the tolerance's price). Timings exclude
the simulated sensing and fusion.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from mtrmap.grid import ElevationMap
from mtrmap.hardware import machine, machine_summary
from mtrmap.mapping.mtrmapper import MTrMapper
from mtrmap.mapping.rolling import RollingMTrMapper
from mtrmap.sensing.visibility import observed
from mtrmap.terrain.tile import TileConfig, generate_tile

NOISE_M = 0.02
SPEED_MPS, RATE_HZ = 0.5, 10.0


def frames(side: int, count: int, speed_mps: float = SPEED_MPS, seed: int = 0):
    """Yield robot-centred ElevationMaps of ``side`` cells along a drive."""
    tile = generate_tile(TileConfig(size_m=30.0), seed=seed).elevation
    res = tile.resolution
    rng = np.random.default_rng(seed)
    total = np.zeros(tile.shape)
    n = np.zeros(tile.shape)
    step = speed_mps / RATE_HZ / res  # cells per frame
    start = np.array([side / 2 + 5, side / 2 + 5])
    direction = np.array([0.6, 0.8])
    for i in range(count):
        centre = np.round(start + i * step * direction).astype(int)  # (row, col) in the tile
        r0, c0 = centre - side // 2
        window = tile.crop(slice(r0, r0 + side), slice(c0, c0 + side))
        seen = observed(window, (side // 2, side // 2))
        noise = rng.normal(0.0, NOISE_M, seen.sum())
        total[r0 : r0 + side, c0 : c0 + side][seen] += window.heights[seen] + noise
        n[r0 : r0 + side, c0 : c0 + side][seen] += 1
        sub_n = n[r0 : r0 + side, c0 : c0 + side]
        fused = np.where(
            sub_n > 0, total[r0 : r0 + side, c0 : c0 + side] / np.maximum(sub_n, 1), np.nan
        )
        yield ElevationMap.from_array(fused.astype(np.float32), res, window.origin)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--side-m", type=float, default=20.0)
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--tolerance-m", type=float, default=0.005)
    parser.add_argument("--speed-mps", type=float, default=SPEED_MPS, help="0: the robot stands")
    parser.add_argument("--backend", default="auto")
    parser.add_argument("--json", help="write the results here")
    args = parser.parse_args()
    mapper = MTrMapper.from_pretrained(backend=args.backend)
    rolling = RollingMTrMapper(mapper, tolerance_m=args.tolerance_m)
    side = int(round(args.side_m / mapper.resolution))
    full_s, inc_s, share, max_dp, flips = [], [], [], [], []
    for i, emap in enumerate(frames(side, args.frames, args.speed_mps)):
        t0 = time.perf_counter()
        full = mapper.map(emap).mtrmap.trav
        t1 = time.perf_counter()
        inc = rolling.update(emap).mtrmap.trav
        t2 = time.perf_counter()
        if i == 0:
            continue  # the first frame is a full computation for both (and a warm-up)
        full_s.append(t1 - t0)
        inc_s.append(t2 - t1)
        share.append(rolling.stats.recomputed_fraction)
        known = np.isfinite(full)
        max_dp.append(float(np.abs(inc - full)[known].max()) if known.any() else 0.0)
        flips.append(float(((inc >= 0.5) != (full >= 0.5))[known].mean()) if known.any() else 0.0)
    result = {
        "machine": machine(),
        "machine_summary": machine_summary(),
        "backend": f"{mapper.backend}-{mapper.precision}",
        "threads": torch.get_num_threads(),
        "side_m": args.side_m,
        "frames": args.frames,
        "tolerance_m": args.tolerance_m,
        "speed_mps": args.speed_mps,
        "full_fps_median": 1 / float(np.median(full_s)),
        "incremental_fps_median": 1 / float(np.median(inc_s)),
        "recomputed_fraction_median": float(np.median(share)),
        "max_abs_dp": float(np.max(max_dp)),
        "class_flips_fraction_max": float(np.max(flips)),
    }
    print(machine_summary(), f"backend {result['backend']}, {result['threads']} threads")
    print(
        f"{args.side_m:g} m rolling map, {args.frames} frames at {RATE_HZ:g} Hz, robot at "
        f"{args.speed_mps:g} m/s, tolerance {args.tolerance_m * 100:g} cm: full "
        f"{result['full_fps_median']:.1f} fps, incremental {result['incremental_fps_median']:.1f} "
        f"fps (medians), {result['recomputed_fraction_median']:.0%} of outputs recomputed; "
        f"incremental vs full: max |dP| {result['max_abs_dp']:.3f}, "
        f"class flips <= {result['class_flips_fraction_max']:.2%} of known cell-headings"
    )
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
