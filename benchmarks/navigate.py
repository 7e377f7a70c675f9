"""The closed loop measured: does the robot get there on its own, against isotropic planners?

    python benchmarks/navigate.py [--tiles 3] [--pairs-per-tile 3] [--workers 2]
        [--runs docs/bench/navigate_runs.jsonl] [--json docs/bench/navigate.json]
        [--plot docs/navigate.png]

Tasks:

- the direction-matters scenes of :mod:`mtrmap.terrain.planning_scenes`, every task;
- start / goal pairs 8-18 m apart on procedural tiles no training run used (seed 2027, four
  blocks a side, every registered kind).

A task is *feasible* when the directional planner on the complete clean MTrMap finds a path
and ``mtrmap drive`` drives it to the goal (that drive is the upper bound's run: the map known
beforehand, not closed loop). The others are *infeasible*: the right answer there is to give
up (no path, or a time-out) without tipping over.

Variants, each ``mtrmap navigate`` from an empty map: the 8 directions with a VLP-16 and with
an OS1-32; the isotropic min and max of the directions and the geometric baseline (VLP-16).

Every run is appended to ``--runs`` (JSON lines) as it finishes, and a rerun skips the runs
already there, so an interrupted benchmark resumes. ``--json`` gets, per variant, success on
feasible tasks, tip-overs, stalls and false give-ups with 95 % Wilson intervals, time and
distance against the upper bound, compute per cycle, and the same on the scenes alone.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import tempfile
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np
from tqdm import tqdm

from mtrmap.errors import MtrmapError
from mtrmap.hardware import machine_summary
from mtrmap.mapping.mtrmapper import MTrMapper
from mtrmap.navigation.loop import NavigateConfig, Navigator
from mtrmap.plan.costmap import CostConfig, DirectionalCostmap
from mtrmap.plan.hybrid_astar import NoPathError, PlannerConfig, plan_path
from mtrmap.plan.run import planning_radius
from mtrmap.pretrained import pretrained_student
from mtrmap.robot import HUNTER_SE_STEERING, RobotSpec
from mtrmap.robots import RobotFile
from mtrmap.sensing.lidar import lidar_preset
from mtrmap.sim.drive import DriveConfig, drive_path
from mtrmap.terrain.batch import write_tiles
from mtrmap.terrain.planning_scenes import SCENES
from mtrmap.terrain.tile import TileConfig, load_tile

VARIANTS = {  # name: (isotropic variant, lidar)
    "directional": (None, "vlp16"),
    "directional os1-32": (None, "os1-32"),
    "isotropic min": ("min", "vlp16"),
    "isotropic max": ("max", "vlp16"),
    "geometric": ("geometric", "vlp16"),
}
TILE_SEED = 2027
TILE = TileConfig(blocks=4)  # every registered kind; 5.25 m blocks (training tiles: 3 a side)


def tasks(tiles: int, pairs_per_tile: int, folder: Path, batches: int = 1) -> list[dict]:
    """Every task: scene tasks, then random pairs on the tiles (written into ``folder``).
    Batch b > 0 adds ``tiles`` more tiles (the next indices) with pairs from their own
    generator, so that adding a batch leaves the earlier tasks as they were."""
    out = []
    for scene, make in SCENES.items():
        _, scene_tasks = make()
        for t in scene_tasks:
            start = (t.start[0], t.start[1], math.radians(t.start[2]))
            out.append({"key": f"{scene}/{t.name}", "source": "scene", "scene": scene,
                        "start": start, "goal": (*t.goal, None)})  # fmt: skip
    count = tiles * batches
    paths = write_tiles(folder, TILE, count, seed=TILE_SEED, workers=1) if count else []
    for i, path in enumerate(paths):
        batch = i // tiles
        if i % tiles == 0:
            rng = np.random.default_rng(TILE_SEED if batch == 0 else [TILE_SEED, batch])
        emap = load_tile(path).elevation
        for j, (start, goal) in enumerate(random_pairs(emap, pairs_per_tile, rng)):
            out.append({"key": f"tile{i}/{j}", "source": "tile", "tile": str(path),
                        "start": start, "goal": goal})  # fmt: skip
    return out


def random_pairs(emap, n: int, rng: np.random.Generator, distance_m=(8.0, 18.0)) -> list:
    """``n`` (start, goal) pairs ``distance_m`` apart (8..18 m), 1.5 m or more inside the map,
    the start allowed at its heading and the goal at some heading by the directional map of
    the clean terrain (a robot cannot start where it cannot stand); feasibility is decided
    later, by planning and driving."""
    robot = RobotSpec()
    mtr = MTrMapper.from_pretrained(backend="torch", precision="fp32")(emap)
    costmap = DirectionalCostmap.from_mtrmap(mtr, robot.length_m / 2, CostConfig())
    x0, x1, y0, y1 = emap.extent
    pairs = []
    for _ in range(2000 * n):
        if len(pairs) == n:
            break
        s = rng.uniform((x0 + 1.5, y0 + 1.5), (x1 - 1.5, y1 - 1.5))
        g = rng.uniform((x0 + 1.5, y0 + 1.5), (x1 - 1.5, y1 - 1.5))
        yaw = float(rng.uniform(-math.pi, math.pi))
        if not distance_m[0] <= math.hypot(*(g - s)) <= distance_m[1]:
            continue
        start_ok = np.isfinite(costmap.cost_per_metre(costmap.probability(s[0], s[1], yaw)))
        headings = np.arange(8) * math.pi / 4
        goal_p = costmap.probability(np.full(8, g[0]), np.full(8, g[1]), headings)
        if start_ok and np.isfinite(costmap.cost_per_metre(goal_p)).any():
            pairs.append(((float(s[0]), float(s[1]), yaw), (float(g[0]), float(g[1]), None)))
    return pairs


def terrain_of(task: dict):
    if task["source"] == "scene":
        return SCENES[task["scene"]]()[0]
    return load_tile(Path(task["tile"])).elevation


def upper_bound(task: dict) -> dict:
    """The directional planner on the complete clean MTrMap, driven: feasibility, and the
    time and distance the closed loop is compared with."""
    emap = terrain_of(task)
    robot = RobotSpec()
    mtr = MTrMapper.from_pretrained(backend="torch", precision="fp32")(emap)
    costmap = DirectionalCostmap.from_mtrmap(mtr, robot.length_m / 2, CostConfig())
    try:
        plan = plan_path(
            costmap, task["start"], task["goal"], PlannerConfig(planning_radius(RobotFile()))
        )
    except (NoPathError, MtrmapError) as err:
        return {"key": task["key"], "variant": "upper bound", "feasible": False, "why": str(err)}
    drive = drive_path(emap, plan.poses, DriveConfig(), robot, HUNTER_SE_STEERING)
    return {"key": task["key"], "variant": "upper bound", "feasible": drive.success,
            "why": drive.reason, **drive.summary()}  # fmt: skip


def closed_loop(task: dict, variant: str) -> dict:
    isotropic, sensor = VARIANTS[variant]
    emap = terrain_of(task)
    cfg = NavigateConfig(isotropic=isotropic)
    try:
        nav = Navigator(emap, pretrained_student(), lidar_preset(sensor), cfg)
        result = nav.run(task["start"], task["goal"])
    except MtrmapError as err:  # a start the robot cannot stand on (tile pairs are unchecked)
        return {"key": task["key"], "variant": variant, "refused": str(err)}
    row = {"key": task["key"], "variant": variant, **result.summary()}
    if task["source"] == "tile":  # where a run ended: the terrain kind, for the misses' table
        row["kind_at_end"] = kind_at(task, result.final_x, result.final_y)
    return row


def kind_at(task: dict, x: float, y: float) -> str:
    tile = load_tile(Path(task["tile"]))
    r, c = (int(round(v)) for v in tile.elevation.world_to_cell(x, y))
    r = min(max(r, 0), tile.kind_map.shape[0] - 1)
    c = min(max(c, 0), tile.kind_map.shape[1] - 1)
    return tile.kind_names[int(tile.kind_map[r, c])]


def run_one(job: tuple[dict, str]) -> dict:
    task, variant = job
    row = upper_bound(task) if variant == "upper bound" else closed_loop(task, variant)
    return {**row, "source": task["source"]}


def _one_thread() -> None:
    """Each worker computes on one core: two workers share the two without oversubscribing."""
    import torch

    torch.set_num_threads(1)


def done_keys(runs: Path) -> set[tuple[str, str]]:
    if not runs.is_file():
        return set()
    return {(r["key"], r["variant"]) for r in map(json.loads, runs.read_text().splitlines())}


def wilson(k: int, n: int, z: float = 1.96) -> list[float]:
    """The 95 % Wilson interval of k successes in n trials, as fractions."""
    if n == 0:
        return [math.nan, math.nan]
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return [round(centre - half, 4), round(centre + half, 4)]


def share(rows: list[dict], test) -> dict:
    k = sum(1 for r in rows if test(r))
    return {"k": k, "n": len(rows), "rate": round(k / len(rows), 4) if rows else math.nan,
            "wilson95": wilson(k, len(rows))}  # fmt: skip


def summarise(rows: list[dict]) -> dict:
    bound = {r["key"]: r for r in rows if r["variant"] == "upper bound"}
    feasible = {k for k, r in bound.items() if r["feasible"]}
    out = {"tasks": len(bound), "feasible": len(feasible), "variants": {}}
    out["tile_tasks"] = sum(1 for r in bound.values() if r["source"] == "tile")
    out["tile_feasible"] = sum(1 for k in feasible if bound[k]["source"] == "tile")
    out["misses"] = [  # the directional variants' failures on feasible tasks, for the next run
        {
            k: r.get(k)
            for k in (
                "key",
                "variant",
                "reason",
                "detail",
                "kind_at_end",
                "final_x",
                "final_y",
                "final_yaw_deg",
            )
        }  # fmt: skip
        for r in rows
        if r["variant"].startswith("directional") and r["key"] in feasible and not r.get("success")
    ]
    for variant in VARIANTS:
        mine = [r for r in rows if r["variant"] == variant and r["key"] in bound]
        out["variants"][variant] = summarise_variant(mine, feasible, bound)
        for source, name in (("scene", "scenes"), ("tile", "tiles")):
            part = [r for r in mine if r["source"] == source and r["key"] in feasible]
            out["variants"][variant][name] = share(part, lambda r: r.get("success", False))
    return out


def summarise_variant(rows: list[dict], feasible: set, bound: dict) -> dict:
    on = [r for r in rows if r["key"] in feasible]
    off = [r for r in rows if r["key"] not in feasible]
    ratios = [
        (r["time_s"] / bound[r["key"]]["time_s"], r["distance_m"] / bound[r["key"]]["distance_m"])
        for r in on
        if r.get("success")
    ]
    compute = [r["compute_ms"]["total"] for r in rows if "compute_ms" in r]
    robot = [r["compute_ms"]["robot"] for r in rows if "robot" in r.get("compute_ms", {})]
    offsets = [r["max_offset_m"] for r in rows if "max_offset_m" in r]
    return {
        "success": share(on, lambda r: r.get("success", False)),
        "tip_overs": share(rows, lambda r: r.get("reason") == "tilt"),
        "stalls": share(rows, lambda r: r.get("reason") == "stall"),
        "false_give_ups": share(on, lambda r: r.get("reason") == "no path"),
        # the rule: it gives up (no path, or a time-out) without tipping over
        "infeasible_given_up": share(
            off, lambda r: r.get("reason") in ("no path", "time out") or "refused" in r
        ),
        "infeasible_no_tip_over": share(off, lambda r: r.get("reason") != "tilt"),
        "time_vs_upper_bound_median": _median([t for t, _ in ratios]),
        "distance_vs_upper_bound_median": _median([d for _, d in ratios]),
        "compute_ms_median": _median([c["median"] for c in compute]),
        "compute_ms_p95_max": max((c["p95"] for c in compute), default=math.nan),
        "robot_compute_ms_median": _median([c["median"] for c in robot]),
        "robot_compute_ms_p95_median": _median([c["p95"] for c in robot]),
        "max_offset_m_median": _median(offsets),
        "max_offset_m_max": round(max(offsets), 3) if offsets else math.nan,
        "recomputed_fraction_median": _median(
            [r["recomputed_fraction"] for r in rows if "recomputed_fraction" in r]
        ),
        "new_fraction_median": _median(
            [r["new_fraction"] for r in rows if math.isfinite(r.get("new_fraction", math.nan))]
        ),
        "keeps_up": share([r for r in rows if "keeps_up" in r], lambda r: r["keeps_up"]),
    }


def _median(values: list[float]) -> float:
    return round(float(np.median(values)), 3) if values else math.nan


def draw_side_by_side(key: str, variants: list[str], out: Path) -> None:
    """Navigate the scene task ``key`` with each variant and draw the runs in a row: the
    terrain, the adopted plans (faded), the track and where each run ended."""
    import matplotlib.pyplot as plt

    from mtrmap.viz import save_figure
    from mtrmap.viz.elevation import draw_elevation

    with tempfile.TemporaryDirectory() as tmp:
        task = next(t for t in tasks(0, 0, Path(tmp)) if t["key"] == key)
    emap = terrain_of(task)
    fig, axes = plt.subplots(1, len(variants), figsize=(4.2 * len(variants), 4.6), dpi=100)
    for ax, variant in zip(np.atleast_1d(axes), variants, strict=True):
        isotropic, sensor = VARIANTS[variant]
        nav = Navigator(
            emap, pretrained_student(), lidar_preset(sensor), NavigateConfig(isotropic=isotropic)
        )
        r = nav.run(task["start"], task["goal"])
        draw_elevation(ax, emap, colorbar=False)
        for i, poses in enumerate(r.plans):
            ax.plot(
                poses[:, 0],
                poses[:, 1],
                color="tab:blue",
                lw=0.8,
                alpha=0.2 + 0.6 * (i + 1) / len(r.plans),
            )
        colour = "tab:green" if r.success else "tab:red"
        ax.plot(r.track[:, 1], r.track[:, 2], color=colour, lw=2)
        ax.plot(*task["start"][:2], "o", color="black")
        ax.plot(*task["goal"][:2], "*", color="black", ms=12)
        ax.plot(r.final_x, r.final_y, "s" if r.success else "X", color=colour, ms=8)
        ax.set_title(f"{variant}: {r.reason}", fontsize="small")
    fig.suptitle(f"{key}: closed loop from an empty map, per variant", fontsize="medium")
    fig.tight_layout()
    save_figure(fig, out)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--tiles", type=int, default=3)
    parser.add_argument("--pairs-per-tile", type=int, default=3)
    parser.add_argument(
        "--batches", type=int, default=1, help="batches of --tiles tiles (each adds tasks)"
    )
    parser.add_argument("--variants", nargs="*", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--runs", default="docs/bench/navigate_runs.jsonl")
    parser.add_argument("--json", default="docs/bench/navigate.json")
    parser.add_argument("--tile-dir", default="", help="keep the tiles here (default: a temp)")
    parser.add_argument("--figure", default="", help="draw one scene task's runs side by side")
    parser.add_argument("--figure-task", default="causeway/causeway east")
    parser.add_argument(
        "--feasible-tiles-only",
        action="store_true",
        help="run the closed-loop variants on the tiles' feasible tasks only (the upper "
        "bound decides; every drawn pair still gets its upper-bound run)",
    )
    parser.add_argument(
        "--summarise", action="store_true", help="only summarise --runs into --json (no runs)"
    )
    args = parser.parse_args()
    if args.figure:
        draw_side_by_side(args.figure_task, args.variants, Path(args.figure))
        return
    runs = Path(args.runs)
    if args.summarise:
        write_summary(runs, Path(args.json))
        return
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(args.tile_dir or tmp)
        all_tasks = tasks(args.tiles, args.pairs_per_tile, folder, args.batches)
        # spawn: the parent has run PyTorch (drawing the pairs), and forked OpenMP hangs
        spawn = multiprocessing.get_context("spawn")
        pool = ProcessPoolExecutor(args.workers, mp_context=spawn, initializer=_one_thread)
        with pool, runs.open("a") as log:
            bounds = [(t, "upper bound") for t in all_tasks]  # first: which tasks are feasible
            _run_jobs(pool, log, bounds, done_keys(runs))
            feasible = feasible_keys(runs)
            jobs = [(t, v) for t in all_tasks for v in args.variants]
            if args.feasible_tiles_only:  # the closed loop on the tiles' feasible tasks only
                jobs = [j for j in jobs if j[0]["source"] == "scene" or j[0]["key"] in feasible]
            _run_jobs(pool, log, jobs, done_keys(runs))
    write_summary(runs, Path(args.json))


def _run_jobs(pool, log, jobs: list, done: set) -> None:
    """Run the ``jobs`` (task, variant) not in ``done``, appending each row as it finishes."""
    jobs = [j for j in jobs if (j[0]["key"], j[1]) not in done]
    futures = [pool.submit(run_one, job) for job in jobs]
    for future in tqdm(as_completed(futures), total=len(jobs), desc="runs", unit="run"):
        log.write(json.dumps(future.result()) + "\n")  # in the order they finish
        log.flush()


def feasible_keys(runs: Path) -> set[str]:
    rows = [json.loads(line) for line in runs.read_text().splitlines()]
    return {r["key"] for r in rows if r["variant"] == "upper bound" and r["feasible"]}


def write_summary(runs: Path, out: Path) -> None:
    rows = [json.loads(line) for line in runs.read_text().splitlines()]
    record = {"machine": machine_summary(), "tile_seed": TILE_SEED, **summarise(rows)}
    out.write_text(json.dumps(record, indent=1) + "\n")
    print(json.dumps(record, indent=1))


if __name__ == "__main__":
    main()
