"""Backing up a slope or a step against driving forward up it: what the reverse gear assumes.

    python benchmarks/reverse.py [--json docs/bench/reverse.json]

An MTrMap's directions are directions of travel, and labels were made driving forward. When a
plan backs up, the planner reads the heading the robot moves in (yaw + 180 deg), i.e. it
assumes that the robot gets across a cell backward exactly when it gets across it forward in
the same direction of travel. The Hunter SE is not symmetric: its rear wheels drive, its front
wheels steer, its centre of mass sits 5 cm behind the middle. This drives the robot in MuJoCo
across ramps (10-35 deg, up and down) and steps (5-30 cm, up and down), forward and backward
in the same direction of travel at the labelling protocol's 0.2 m/s (the reverse speed), and
counts where the two disagree.

A crossing succeeds when the robot's centre gets 1.5 m past the feature (ramp top or step)
without tipping over (45 deg) and without stalling (under 5 cm in 4 s).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
from tqdm import tqdm

from mtrmap.grid import ElevationMap
from mtrmap.hardware import machine_summary
from mtrmap.robot import HUNTER_SE_STEERING, RobotSpec
from mtrmap.sim.drive import DriveConfig, Vehicle

RES, LENGTH_M, WIDTH_M = 0.04, 14.0, 4.0
RAMPS_DEG = (10, 15, 20, 25, 30, 35)
STEPS_M = (0.05, 0.1, 0.15, 0.2, 0.25, 0.3)
RAMP_HEIGHT_M = 0.8


def ramp(slope_deg: float) -> tuple[ElevationMap, float, float]:
    """(map, x where the feature starts, x where it ends) of a ramp up +x from x = 5 m."""
    run = RAMP_HEIGHT_M / math.tan(math.radians(slope_deg))
    x = (np.arange(int(LENGTH_M / RES)) + 0.5) * RES
    z = np.clip((x - 5.0) * math.tan(math.radians(slope_deg)), 0, RAMP_HEIGHT_M)
    return _map(z), 5.0, 5.0 + run


def step(height_m: float) -> tuple[ElevationMap, float, float]:
    x = (np.arange(int(LENGTH_M / RES)) + 0.5) * RES
    return _map(np.where(x >= 7.0, height_m, 0.0)), 7.0, 7.0


def _map(profile: np.ndarray) -> ElevationMap:
    rows = int(WIDTH_M / RES)
    return ElevationMap.from_array(np.tile(profile, (rows, 1)).astype(np.float32), RES)


def cross(emap: ElevationMap, x0: float, x1: float, up: bool, backward: bool) -> dict:
    """Drive across the feature between x0 and x1: up (+x) or down (-x), forward or backward."""
    travel = 1.0 if up else -1.0
    start_x = x0 - 2.0 if up else x1 + 2.0
    end_x = x1 + 1.5 if up else x0 - 1.5
    yaw = 0.0 if travel > 0 else math.pi
    if backward:
        yaw += math.pi
    y = WIDTH_M / 2
    cfg = DriveConfig(speed_mps=0.2, reverse_speed_mps=0.2)
    vehicle = Vehicle(emap, cfg, RobotSpec(), HUNTER_SE_STEERING)
    failure = vehicle.start((start_x, y, yaw))
    xs = np.linspace(start_x, end_x + travel * 1.0, 200)
    path = np.column_stack([xs, np.full_like(xs, y), np.full_like(xs, yaw)])
    gears = np.full(len(xs), -1.0 if backward else 1.0)
    history = [(0.0, start_x)]
    while not failure:
        failure = vehicle.follow(path, 0.5, gears)
        x, _, _ = vehicle.pose()
        t = vehicle.time_s
        history.append((t, x))
        if (x - end_x) * travel >= 0:
            break
        earlier = [h for h in history if h[0] <= t - 4.0]
        if earlier and abs(x - earlier[-1][1]) < 0.05:
            failure = f"stalled at x = {x:.2f} m"
        if t > 2.5 * abs(end_x - start_x) / 0.2 + 10:
            failure = "time out"
    stats = vehicle.stats()
    return {"success": not failure, "reason": failure or "crossed",
            "max_pitch_deg": round(stats["max_pitch_deg"], 1)}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", default="docs/bench/reverse.json")
    args = parser.parse_args()
    features = [(f"ramp {d} deg", ramp(d)) for d in RAMPS_DEG]
    features += [(f"step {100 * h:.0f} cm", step(h)) for h in STEPS_M]
    rows = []
    with tqdm(total=len(features) * 4, desc="crossings") as bar:
        for name, (emap, x0, x1) in features:
            for up in (True, False):
                row = {"feature": name, "direction": "up" if up else "down"}
                for gear in ("forward", "backward"):
                    row[gear] = cross(emap, x0, x1, up, gear == "backward")
                    bar.update()
                row["agree"] = row["forward"]["success"] == row["backward"]["success"]
                rows.append(row)
    agree = sum(r["agree"] for r in rows)
    only = {gear: sum(r[gear]["success"] and not r[other]["success"] for r in rows)
            for gear, other in (("backward", "forward"), ("forward", "backward"))}  # fmt: skip
    out = {"machine": machine_summary(), "crossings": len(rows), "agree": agree,
           "backward_only": only["backward"], "forward_only": only["forward"],
           "rows": rows}  # fmt: skip
    Path(args.json).write_text(json.dumps(out, indent=1) + "\n", encoding="utf-8")
    print(f"Machine: {out['machine']}")
    for r in rows:
        f, b = r["forward"], r["backward"]
        print(f"  {r['feature']:12s} {r['direction']:4s}  forward {f['reason']:24s} "
              f"backward {b['reason']:24s} {'' if r['agree'] else '<- differ'}")  # fmt: skip
    print(
        f"{agree} of {len(rows)} agree; backward only {out['backward_only']}, "
        f"forward only {out['forward_only']}"
    )


if __name__ == "__main__":
    main()
