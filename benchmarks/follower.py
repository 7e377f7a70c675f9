"""How far the path follower strays from a path, on bends, slopes and rough ground.

    python benchmarks/follower.py [--json docs/bench/follower.json]

The planner keeps a margin of ``CostConfig.margin_cells`` cells (4 cm each) between a pose
and the cells it forbids; the follower must stay within it. This drives fixed paths in MuJoCo
with the Hunter SE at 0.5 m/s and records the robot centre's distance from the path (its
offset, at 50 Hz) for several follower settings:

- ``s-bend``: 2 m straight, 90 deg left and 90 deg right at the planner's tightest turn
  (1.75 m), 2 m straight, on flat ground;
- ``s-bend on a 12 deg slope``: the same, starting up the slope so that the bends turn across
  it;
- ``s-bend on rough ground``: the same on smoothed noise (4 cm standard deviation, 0.3 m
  correlation length; seed 0);
- ``wide bends``: the same bends at twice the radius (the planner's gentler primitives);
- ``step up by its ramp``: the Hybrid A* plan of the step scene's climb (a turn onto a 2 m wide
  ramp that has the 0.3 m step beside it), made with the shipped student on the clean map.

Settings: ``curve_speed_mps`` (the speed on the tightest bend) and ``lookahead_min_m``; the
first row is the follower as it was until v0.5 (0.5 m/s everywhere, a 0.6 m look-ahead),
the third the default since.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from pathlib import Path

import numpy as np
from scipy import ndimage
from tqdm import tqdm

from mtrmap.grid import ElevationMap
from mtrmap.hardware import machine_summary
from mtrmap.plan.run import PlanRequest, plan_on_map, planning_radius
from mtrmap.pretrained import pretrained_student
from mtrmap.robot import HUNTER_SE_STEERING, RobotSpec
from mtrmap.robots import RobotFile
from mtrmap.sim.drive import TRACK_COLUMNS, DriveConfig, drive_path
from mtrmap.terrain.planning_scenes import SCENES

SIDE_M, RES = 16.0, 0.04
SETTINGS = {  # id: (what it is, DriveConfig overrides)
    "v05": (
        "look-ahead 0.6 m at 0.5 m/s (v0.5)",
        {"lookahead_min_m": 0.6, "lookahead_time_s": 1.0},
    ),
    "v05_slow_bends": (
        "look-ahead 0.6 m, 0.3 m/s on the tightest bend",
        {"lookahead_min_m": 0.6, "lookahead_time_s": 1.0, "curve_speed_mps": 0.3},
    ),
    "default": ("look-ahead 0.35 m at 0.5 m/s (0.7 s x speed; the default)", {}),
    "slow_bends": ("look-ahead 0.35 m, 0.35 m/s on bends", {"curve_speed_mps": 0.35}),
    "slower_bends": (
        "look-ahead 0.35 m, 0.3 m/s on bends",
        {"curve_speed_mps": 0.3, "lookahead_time_s": 1.0},
    ),
    "slowest_bends": (
        "look-ahead 0.3 m, 0.25 m/s on bends",
        {"curve_speed_mps": 0.25, "lookahead_min_m": 0.3, "lookahead_time_s": 1.0},
    ),
}


def bend_path(start, radius_m: float, straight_m: float = 2.0) -> np.ndarray:
    """(N, 3) centre poses every 2 cm: straight, 90 deg left, 90 deg right, straight."""
    pieces = [(straight_m, 0.0), (math.pi / 2 * radius_m, 1 / radius_m),
              (math.pi / 2 * radius_m, -1 / radius_m), (straight_m, 0.0)]  # fmt: skip
    x, y, yaw = start
    poses = [(x, y, yaw)]
    for length, kappa in pieces:
        n = max(int(round(length / 0.02)), 1)
        ds = length / n
        for _ in range(n):
            yaw_mid = yaw + kappa * ds / 2
            x, y = x + ds * math.cos(yaw_mid), y + ds * math.sin(yaw_mid)
            yaw += kappa * ds
            poses.append((x, y, yaw))
    return np.array(poses)


def terrains() -> dict[str, ElevationMap]:
    n = int(round(SIDE_M / RES))
    x = (np.arange(n) + 0.5) * RES
    xx = np.broadcast_to(x, (n, n))
    noise = ndimage.gaussian_filter(np.random.default_rng(0).normal(size=(n, n)), 0.3 / RES)
    noise *= 0.04 / noise.std()
    return {
        "flat": ElevationMap.from_array(np.zeros((n, n)), RES),
        "slope": ElevationMap.from_array(xx * math.tan(math.radians(12.0)), RES),
        "steep": ElevationMap.from_array(xx * math.tan(math.radians(20.0)), RES),
        "rough": ElevationMap.from_array(noise - noise.min(), RES),
        "rougher": ElevationMap.from_array(2 * (noise - noise.min()), RES),
    }


def cases(radius_m: float) -> list[tuple[str, ElevationMap, np.ndarray]]:
    maps = terrains()
    start = (3.0, 3.0, 0.0)
    out = [
        ("s-bend", maps["flat"], bend_path(start, radius_m)),
        ("s-bend on a 12 deg slope", maps["slope"], bend_path(start, radius_m)),
        ("s-bend on a 20 deg slope", maps["steep"], bend_path(start, radius_m)),
        ("s-bend on rough ground", maps["rough"], bend_path(start, radius_m)),
        ("s-bend on rougher ground", maps["rougher"], bend_path(start, radius_m)),
        ("wide bends", maps["flat"], bend_path((2.0, 2.0, 0.0), 2 * radius_m)),
    ]
    emap, tasks = SCENES["step"]()
    task = next(t for t in tasks if t.name.startswith("step up"))
    result = plan_on_map(
        emap, (*task.start[:2], math.radians(task.start[2])), (*task.goal, None),
        PlanRequest(), pretrained_student(),
    )  # fmt: skip
    out.append(("step up by its ramp", emap, result.plan.poses))
    return out


def drive(emap, path, overrides: dict) -> dict:
    cfg = dataclasses.replace(DriveConfig(), **overrides)
    result = drive_path(emap, path, cfg, RobotSpec(), HUNTER_SE_STEERING)
    offsets = np.abs(result.track[:, TRACK_COLUMNS.index("offset_m")])
    return {
        "success": result.success,
        "reason": result.reason,
        "max_offset_m": round(result.max_offset_m, 4),
        "p95_offset_m": round(float(np.percentile(offsets, 95)), 4),
        "mean_offset_m": round(result.mean_offset_m, 4),
        "time_s": round(result.time_s, 2),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", default="docs/bench/follower.json")
    args = parser.parse_args()
    radius = planning_radius(RobotFile())
    todo = cases(radius)
    rows = {}
    with tqdm(total=len(todo) * len(SETTINGS), desc="drives") as bar:
        for setting, (_, overrides) in SETTINGS.items():
            rows[setting] = {}
            for name, emap, path in todo:
                rows[setting][name] = drive(emap, path, overrides)
                bar.update()
    out = {"machine": machine_summary(), "turning_radius_m": round(radius, 3),
           "settings": {k: {"description": d, "overrides": o} for k, (d, o) in SETTINGS.items()},
           "drives": rows}  # fmt: skip
    Path(args.json).write_text(json.dumps(out, indent=1) + "\n", encoding="utf-8")
    print(f"Machine: {out['machine']}")
    for setting, per_case in rows.items():
        print(f"{setting}: {SETTINGS[setting][0]}")
        for name, r in per_case.items():
            cm = {k: 100 * r[f"{k}_offset_m"] for k in ("max", "p95", "mean")}
            verdict = "ok  " if r["success"] else "FAIL"
            print(f"  {name:28s} {verdict} max {cm['max']:5.1f} cm  p95 {cm['p95']:5.1f} cm"
                  f"  mean {cm['mean']:4.1f} cm  {r['time_s']:5.1f} s")  # fmt: skip


if __name__ == "__main__":
    main()
