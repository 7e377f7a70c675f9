"""Where a whole-map MTrMap's time goes outside the network.

    python benchmarks/map_overhead.py [--side 500] [--repeats 9] [--json FILE]

``MTrMapper.map`` on a 20 m map (500 x 500 cells at 4 cm) is the network plus what surrounds
it: the unknown mask's padding, the footprint's observed share per heading (the mask-input
student's unknown policy), the unseen penalty, the sigmoid, the copies. This times each step
alone on the same map, clean and as a lidar at its centre sees it, with the shipped student
on PyTorch fp32 and ONNX Runtime fp32, one process, medians of ``repeats`` runs after a
warm-up (never the best run), and prints the remainder: the end-to-end time minus the
network's.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from mtrmap.evaluation.bench import sensor_view, test_map
from mtrmap.hardware import machine_summary, median_seconds
from mtrmap.mapping.mtrmapper import HALF, MTrMapper
from mtrmap.models.outputs import traversable_probability


def steps(mapper: MTrMapper, emap) -> dict:
    """{step: callable} of one map's parts, each on its own inputs."""
    heights = emap.heights
    unknown = np.isnan(heights)
    padded = np.ascontiguousarray(
        np.pad(heights.astype(np.float32), HALF, constant_values=np.nan)[None]
    )
    logits = mapper._engine.logits(padded)
    observed = mapper._observed(unknown)
    return {
        "end to end (MTrMapper.map)": lambda: mapper.map(emap),
        "network (engine logits)": lambda: mapper._engine.logits(padded),
        "pad the input": lambda: np.pad(heights.astype(np.float32), HALF, constant_values=np.nan),
        "observed share (8 headings)": lambda: mapper._observed(unknown),
        "penalty shift": lambda: np.float32(2.0) * (np.float32(1) - observed),
        "sigmoid of the logits": lambda: traversable_probability(logits, 1.0, None),
        "hide below threshold": lambda: _hide(logits, observed),
    }


def _hide(logits, observed):
    trav = traversable_probability(logits, 1.0, None)
    trav[observed < 0.5] = np.nan
    return trav


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--side", type=int, default=500)
    parser.add_argument("--repeats", type=int, default=9)
    parser.add_argument("--json", default="docs/bench/map_overhead.json")
    args = parser.parse_args()
    clean = test_map(args.side, 0.04)
    maps = {"clean": clean, "lidar": sensor_view(clean)}
    out = {"machine": machine_summary(), "side_cells": args.side, "repeats": args.repeats}
    for backend in ("torch", "onnx"):
        mapper = MTrMapper.from_pretrained(backend=backend, precision="fp32")
        for name, emap in maps.items():
            times = {
                step: round(1000 * median_seconds(fn, args.repeats), 2)
                for step, fn in steps(mapper, emap).items()
            }
            total, net = times["end to end (MTrMapper.map)"], times["network (engine logits)"]
            times["remainder (end to end - network)"] = round(total - net, 2)
            out.setdefault(backend, {})[name] = times
            print(f"{backend} fp32, {name} {args.side}x{args.side}: " + ", ".join(
                f"{k} {v:.1f} ms" for k, v in times.items()))  # fmt: skip
    Path(args.json).write_text(json.dumps(out, indent=1) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
