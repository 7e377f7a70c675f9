"""The planner, proved by driving (issue 11): plan with the shipped student's MTrMap and with
each isotropic variant, then drive every planned path in MuJoCo; the drive decides success.

    python benchmarks/planning.py --json docs/bench/planning.json --plot docs/planning.png

Two parts:

- the direction-matters scenes of :mod:`mtrmap.terrain.planning_scenes`: a variant succeeds on
  a task when the robot drives its path to the goal, or, where no path exists, when it says
  "no path";
- random start/goal pairs on procedural tiles (``mtrmap terrain``, a seed no training run
  used), 4 to 12 m apart, each start allowed at its heading and each goal at some heading by
  the directional map. Planning time is measured here (the tiles are 21 m x 21 m at 4 cm).

Everything runs on one core after another; the JSON records the machine.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np
from tqdm import tqdm

from mtrmap.errors import MtrmapError
from mtrmap.hardware import machine_line
from mtrmap.mapping.geometric import GeometricThresholds
from mtrmap.mapping.mtrmapper import MTrMapper
from mtrmap.models.checkpoint import read_meta
from mtrmap.paths import TURN, with_spot_turns
from mtrmap.plan.costmap import CostConfig, DirectionalCostmap, geometric_costmap, isotropic
from mtrmap.plan.hybrid_astar import NoPathError, PlannerConfig, plan_path
from mtrmap.plan.run import planning_radius
from mtrmap.pretrained import pretrained_student
from mtrmap.robots import robot_for_model
from mtrmap.sim.drive import DriveConfig, drive_path
from mtrmap.terrain.batch import write_tiles
from mtrmap.terrain.planning_scenes import SCENES
from mtrmap.terrain.tile import TileConfig, load_tile

VARIANTS = ["directional", "min", "max", "geometric"]


class Bench:
    """A student (the shipped one by default), its robot, and how each variant's costmap is
    made. A skid robot's plans may turn on the spot."""

    def __init__(self, cost: CostConfig | None = None, student: Path | None = None):
        self.cost = cost or CostConfig()
        student = student or pretrained_student()
        meta = read_meta(student)
        robot = robot_for_model(meta, str(student))
        self.robot, self.steering = robot.robot, robot.steering
        entry = meta["geometric_baseline"]
        self.thresholds = GeometricThresholds(**entry["thresholds"])
        self.window_m = entry["patch_cells"] * meta["resolution"]
        self.mapper = MTrMapper.from_checkpoint(student, backend="torch", precision="fp32")
        self.planner = PlannerConfig(
            turning_radius_m=planning_radius(robot),
            point_turns=self.robot.drivetrain.turns_on_spot,
        )
        self.front = self.robot.length_m / 2

    def costmaps(self, emap) -> dict[str, DirectionalCostmap]:
        mtr = self.mapper(emap)
        front, cost = self.front, self.cost
        return {
            "directional": DirectionalCostmap.from_mtrmap(mtr, front, cost),
            "min": isotropic(mtr, "min", front, cost),
            "max": isotropic(mtr, "max", front, cost),
            "geometric": geometric_costmap(emap, self.thresholds, self.window_m, front, cost),
        }

    def attempt(self, emap, costmap, start, goal) -> dict:
        """Plan, then drive the plan: one record."""
        t0 = time.perf_counter()
        try:
            plan = plan_path(costmap, start, goal, self.planner)
        except NoPathError:
            return {"planned": False, "plan_s": time.perf_counter() - t0, "refused": "no path"}
        except MtrmapError as err:  # this variant forbids the start or the goal
            return {"planned": False, "plan_s": time.perf_counter() - t0, "refused": str(err)}
        drive = drive_path(emap, plan.poses, DriveConfig(), self.robot, self.steering)
        return {
            "planned": True,
            "plan_s": plan.seconds,
            "length_m": plan.length_m,
            "success": drive.success,
            "reason": drive.reason,
            "max_pitch_deg": drive.max_pitch_deg,
            "spot_turns": int((with_spot_turns(plan.poses) == TURN).sum()),
            "track": drive.track[:, 1:3].round(3).tolist(),
            "path": plan.poses[:, :2].round(3).tolist(),
        }


def run_scenes(bench: Bench) -> list[dict]:
    rows = []
    for scene, make in tqdm(SCENES.items(), desc="scenes", unit="scene"):
        emap, tasks = make()
        costmaps = bench.costmaps(emap)
        for task in tasks:
            start = (task.start[0], task.start[1], math.radians(task.start[2]))
            goal = (task.goal[0], task.goal[1], None)
            for variant in VARIANTS:
                r = bench.attempt(emap, costmaps[variant], start, goal)
                ok = r["success"] if r["planned"] else not task.exists
                rows.append({"scene": scene, "task": task.name, "exists": task.exists,
                             "variant": variant, "ok": bool(ok), **r})  # fmt: skip
    return rows


def random_pairs(costmap: DirectionalCostmap, n: int, rng: np.random.Generator) -> list:
    """``n`` (start, goal) pairs 4..12 m apart, the start allowed at its heading and the goal
    at some heading by the directional map."""
    rows, cols = costmap.shape
    res, (x0, y0) = costmap.resolution, costmap.origin
    pairs = []
    for _ in range(200 * n):
        if len(pairs) == n:
            break
        (sr, sc), (gr, gc) = rng.integers(0, (rows, cols), size=(2, 2))
        sx, sy = x0 + (sc + 0.5) * res, y0 + (sr + 0.5) * res
        gx, gy = x0 + (gc + 0.5) * res, y0 + (gr + 0.5) * res
        if not 4 <= math.hypot(gx - sx, gy - sy) <= 12:
            continue
        yaw = rng.uniform(-math.pi, math.pi)
        start_ok = np.isfinite(costmap.cost_per_metre(costmap.probability(sx, sy, yaw)))
        headings = np.arange(8) * math.pi / 4
        goal_p = costmap.probability(np.full(8, gx), np.full(8, gy), headings)
        if start_ok and np.isfinite(costmap.cost_per_metre(goal_p)).any():
            pairs.append(((sx, sy, yaw), (gx, gy, None)))
    return pairs


def run_tiles(bench: Bench, tiles: int, pairs_per_tile: int, seed: int) -> list[dict]:
    rows = []
    rng = np.random.default_rng(seed)
    with tempfile.TemporaryDirectory() as folder:
        paths = write_tiles(Path(folder), TileConfig(), tiles, seed=seed, workers=1)
        for index, path in enumerate(tqdm(paths, desc="tiles", unit="tile")):
            emap = load_tile(path).elevation
            costmaps = bench.costmaps(emap)
            for start, goal in random_pairs(costmaps["directional"], pairs_per_tile, rng):
                for variant in VARIANTS:
                    r = bench.attempt(emap, costmaps[variant], start, goal)
                    r.pop("track", None), r.pop("path", None)
                    rows.append({"tile": index, "variant": variant, **r})
    return rows


def summarise(rows: list[dict], key: str = "variant") -> dict:
    out = {}
    for variant in VARIANTS:
        mine = [r for r in rows if r[key] == variant]
        planned = [r for r in mine if r["planned"]]
        driven = [r for r in planned if r["success"]]
        times = np.array([r["plan_s"] for r in mine])
        out[variant] = {
            "attempts": len(mine),
            "planned": len(planned),
            "driven_to_goal": len(driven),
            "success_of_planned": len(driven) / len(planned) if planned else None,
            "success_of_attempts": len(driven) / len(mine) if mine else None,
            "failures": dict(Counter(_kind(r["reason"]) for r in planned if not r["success"])),
            "median_length_m": float(np.median([r["length_m"] for r in planned]))
            if planned
            else None,
            "median_plan_s": float(np.median(times)) if len(times) else None,
            "p90_plan_s": float(np.quantile(times, 0.9)) if len(times) else None,
            "max_plan_s": float(times.max()) if len(times) else None,
        }
    return out


def _kind(reason: str) -> str:
    return reason.split(":")[0].split(" at ")[0]


def plot_scenes(rows: list[dict], path: Path) -> None:
    import matplotlib.pyplot as plt

    from mtrmap.viz import save_figure
    from mtrmap.viz.elevation import draw_elevation

    colours = dict(zip(VARIANTS, ("tab:blue", "tab:orange", "tab:red", "tab:purple"), strict=True))
    tasks = list(dict.fromkeys((r["scene"], r["task"]) for r in rows))
    cols = 4
    fig, axes = plt.subplots(math.ceil(len(tasks) / cols), cols, figsize=(4.2 * cols, 8.6))
    for ax, (scene, task) in zip(axes.ravel(), tasks, strict=False):
        emap, _ = SCENES[scene]()
        draw_elevation(ax, emap, colorbar=False)
        for r in (r for r in rows if r["task"] == task):
            if not r["planned"]:
                continue
            c = colours[r["variant"]]
            ax.plot(*np.array(r["path"]).T, color=c, lw=1, ls="--")
            mark = "o" if r["success"] else "x"
            ax.plot(*np.array(r["track"]).T, color=c, lw=2)
            ax.plot(*np.array(r["track"])[-1], mark, color=c, ms=8, mec="black")
        verdicts = ", ".join(
            f"{r['variant'][:3]} {'ok' if r['ok'] else 'FAIL'}" for r in rows if r["task"] == task
        )
        ax.set_title(f"{task}\n{verdicts}", fontsize=8)
        ax.set_xlabel(""), ax.set_ylabel("")
    for ax in axes.ravel()[len(tasks) :]:
        ax.axis("off")
    handles = [plt.Line2D([], [], color=c, lw=2, label=v) for v, c in colours.items()]
    fig.legend(handles=handles, loc="lower center", ncol=4)
    fig.suptitle("planned (dashed) and driven (solid; o reached, x failed) paths per variant")
    save_figure(fig, path)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", type=Path, help="write the results here")
    p.add_argument("--plot", type=Path, help="draw the scenes' paths here")
    p.add_argument("--tiles", type=int, default=5, help="procedural tiles (default 5; 0: none)")
    p.add_argument("--pairs-per-tile", type=int, default=20, help="default 20")
    p.add_argument("--seed", type=int, default=20261216, help="tiles and pairs")
    p.add_argument("--min-probability", type=float, default=CostConfig.min_probability)
    p.add_argument("--weight", type=float, default=CostConfig.weight, help="lambda")
    p.add_argument("--margin-cells", type=int, default=CostConfig.margin_cells)
    p.add_argument("--variants", default=",".join(VARIANTS), help="comma-separated subset")
    p.add_argument("--no-scenes", action="store_true", help="tiles only")
    p.add_argument(
        "--model",
        type=Path,
        help="a student checkpoint (default: the shipped one); its robot plans and drives",
    )
    p.add_argument(
        "--turning-radius",
        type=float,
        help="plan arcs on this radius (m) instead of the robot file's; a large one leaves a "
        "skid robot straight lines and turns on the spot",
    )
    args = p.parse_args()
    VARIANTS[:] = [v for v in args.variants.split(",") if v]
    cost = CostConfig(args.min_probability, args.weight, margin_cells=args.margin_cells)
    bench = Bench(cost, args.model)
    if args.turning_radius:
        bench.planner = dataclasses.replace(bench.planner, turning_radius_m=args.turning_radius)
    scenes = [] if args.no_scenes else run_scenes(bench)
    tiles = run_tiles(bench, args.tiles, args.pairs_per_tile, args.seed) if args.tiles else []
    result = {
        "machine": machine_line(),
        "model": str(args.model or "shipped"),
        "robot": bench.robot.name,
        "planner": {
            "point_turns": bench.planner.point_turns,
            "turning_radius_m": bench.planner.turning_radius_m,
            "min_probability": bench.cost.min_probability,
            "weight": bench.cost.weight,
            "margin_cells": bench.cost.margin_cells,
        },
        "scenes": {v: sum(r["ok"] for r in scenes if r["variant"] == v) for v in VARIANTS},
        "scene_tasks": len(scenes) // len(VARIANTS),
        "scene_rows": [{k: v for k, v in r.items() if k not in ("track", "path")} for r in scenes],
        "tiles": summarise(tiles),
    }
    print(f"machine: {result['machine']}")
    print(f"scenes ({result['scene_tasks']} tasks): successes per variant {result['scenes']}")
    for r in result["scene_rows"]:
        state = "no path"
        if r["planned"]:
            state = "path " + ("driven" if r["success"] else f"FAILED ({r['reason']})")
            state += f", {r['spot_turns']} turns on the spot" if r["spot_turns"] else ""
        print(f"  {r['task']:<38} {r['variant']:<12} {'ok  ' if r['ok'] else 'FAIL'} {state}")
    if tiles:
        print(f"tiles ({args.tiles} x {args.pairs_per_tile} start/goal pairs):")
    for v, s in result["tiles"].items() if tiles else ():
        rate = f"{s['success_of_planned']:.1%}" if s["success_of_planned"] is not None else "-"
        print(
            f"  {v:<12} planned {s['planned']}/{s['attempts']}, driven to the goal "
            f"{s['driven_to_goal']} ({rate} of planned), failures {s['failures']}, "
            f"plan time median {s['median_plan_s']:.2f} s, p90 {s['p90_plan_s']:.2f} s"
        )
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    if args.plot:
        plot_scenes(scenes, args.plot)


if __name__ == "__main__":
    main()
