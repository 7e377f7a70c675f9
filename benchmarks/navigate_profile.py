"""Where a closed-loop cycle's time goes: one navigation, timed by part and profiled.

    python benchmarks/navigate_profile.py [--scene causeway] [--task 0] [--sensor vlp16]
        [--out docs/bench/navigate_profile.txt]

Runs one task of a direction-matters scene with ``mtrmap navigate``'s defaults in this
process alone (PyTorch on all cores), prints each part's median and 95th percentile per cycle
(scan: the simulator's ray casting; fuse, map, plan: what a robot computes, "robot" their sum)
and the functions that take the most time of the whole run (cProfile, by own time; MuJoCo's
stepping of each cycle's drive is in it, outside the cycle's compute).
"""

from __future__ import annotations

import argparse
import cProfile
import io
import math
import pstats
import time
from pathlib import Path

from mtrmap.hardware import machine_summary
from mtrmap.navigation.loop import NavigateConfig, Navigator
from mtrmap.pretrained import pretrained_student
from mtrmap.sensing.lidar import lidar_preset
from mtrmap.terrain.planning_scenes import SCENES


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scene", default="causeway", choices=sorted(SCENES))
    parser.add_argument("--task", type=int, default=0)
    parser.add_argument("--sensor", default="vlp16")
    parser.add_argument("--out", default="docs/bench/navigate_profile.txt")
    args = parser.parse_args()
    emap, tasks = SCENES[args.scene]()
    task = tasks[args.task]
    nav = Navigator(emap, pretrained_student(), lidar_preset(args.sensor), NavigateConfig())
    start = (task.start[0], task.start[1], math.radians(task.start[2]))
    profile = cProfile.Profile()
    t0 = time.perf_counter()
    profile.enable()
    result = nav.run(start, (*task.goal, None))
    profile.disable()
    wall = time.perf_counter() - t0
    lines = [
        f"Machine: {machine_summary()}",
        f"Task: {args.scene} / {task.name}, {args.sensor}: {result.reason} in {result.cycles} "
        f"cycles, {result.time_s:.1f} s simulated, {wall:.1f} s wall (profiled)",
        f"keeps_up at {result.cycle_hz:g} Hz: {result.keeps_up}; recomputed share (median) "
        f"{result.recomputed_fraction:.2f}, new cells {result.new_fraction:.4f}, moved cells "
        f"{result.changed_fraction:.4f} of the window per cycle",
        "",
        "part      median ms   p95 ms",
    ]
    for part, t in result.compute_ms.items():
        lines.append(f"{part:8s} {t['median']:9.1f} {t['p95']:8.1f}")
    text = io.StringIO()
    pstats.Stats(profile, stream=text).sort_stats("tottime").print_stats(25)
    body = [line for line in text.getvalue().splitlines() if line.strip()]
    start_row = next(i for i, line in enumerate(body) if "ncalls" in line)
    lines += ["", "The 25 functions with the most own time over the whole run (cProfile):"]
    lines += [line.replace(str(Path.cwd()) + "/", "") for line in body[start_row:]]
    Path(args.out).write_text("\n".join(lines) + "\n", encoding="utf-8")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
