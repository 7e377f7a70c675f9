"""The closed loop at scale: enough tasks on unseen terrain to show (or refute) 90 %.

    python benchmarks/navigate_scale.py [--feasible 60] [--infeasible 30] [--drift-tasks 10]
        [--workers 2] [--runs docs/bench/navigate_scale_runs.jsonl]
        [--json docs/bench/navigate_scale.json] [--tiles-dir runs/navigate_scale_tiles]

Tasks. Tiles no training run used (seed 2041; 21 m, two blocks a side of every registered
kind, so that most pairs cross a block or two, not four) and start / goal pairs on them, 8 to
16 m apart, 1.5 m inside the map, the start allowed at its heading and the goal at some
heading by the directional map of the complete clean terrain. The oracle decides each drawn
pair, in the order drawn: the directional planner on that complete map, forward only (the
paper's planner), driven in MuJoCo by ``mtrmap drive`` (benchmarks/navigate.py's upper
bound). The first ``--feasible`` pairs it drives to the goal are the feasible tasks, the first
``--infeasible`` others the infeasible ones.

Runs, each ``mtrmap navigate`` from an empty map with the shipped model, a VLP-16 and the
default NavigateConfig (the robot's own odometry, no drift beyond slip):

- ``directional`` on every task;
- ``isotropic max`` and ``geometric`` on the feasible tasks (the same search, the isotropic
  costs);
- ``directional true pose``, ``directional drift 1%`` and ``drift 3%`` on the first
  ``--drift-tasks`` feasible tasks: what drift the loop tolerates.

The runs go ``--workers`` at a time (two on two cores: the condition the compute figures are
for). Every finished run is a line of ``--runs``, whose first line holds the settings; a rerun
skips what is there and refuses other settings (exit 2). ``--json`` gets per variant success
on the feasible tasks with its 95 % Wilson interval, the verdicts on the infeasible ones,
tip-overs, time and distance against the oracle's drive, the compute per part (median and p95
of the runs' medians and p95s), the pose and map errors, and every miss with the terrain kind
where it ended and its reason.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import sys
from collections import Counter
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parent))
import navigate as base  # noqa: E402  (the upper bound, the pairs, Wilson, the kind at a point)

from mtrmap.errors import MtrmapError  # noqa: E402
from mtrmap.hardware import machine_summary  # noqa: E402
from mtrmap.navigation.loop import NavigateConfig, Navigator  # noqa: E402
from mtrmap.pretrained import pretrained_student  # noqa: E402
from mtrmap.sensing.lidar import lidar_preset  # noqa: E402
from mtrmap.terrain.batch import write_tiles  # noqa: E402
from mtrmap.terrain.tile import TileConfig, load_tile  # noqa: E402

TILE_SEED = 2041
TILE = TileConfig(blocks=2)
PAIRS_PER_TILE = 4
PAIR_DISTANCE_M = (8.0, 16.0)
VARIANTS = {  # name: NavigateConfig fields; which tasks (run in this order)
    "directional": ({}, "all"),
    "directional true pose": ({"pose": "true"}, "drift"),
    "directional drift 1%": ({"drift": 0.01}, "drift"),
    "directional drift 3%": ({"drift": 0.03}, "drift"),
    "isotropic max": ({"isotropic": "max"}, "feasible"),
    "geometric": ({"isotropic": "geometric"}, "feasible"),
}
GIVE_UPS = ("no path", "time out")


_DRAWN: dict[int, list[dict]] = {}  # tile index -> its pairs (drawing maps the whole tile)


def candidates(folder: Path, tiles: int) -> list[dict]:
    """The drawn pairs, in order: ``PAIRS_PER_TILE`` per tile, tile i from (seed, i) alone."""
    out = []
    for i, path in enumerate(write_tiles(folder, TILE, tiles, seed=TILE_SEED, workers=1)):
        if i not in _DRAWN:
            rng = np.random.default_rng([TILE_SEED, i])
            emap = load_tile(path).elevation
            drawn = pairs(emap, PAIRS_PER_TILE, rng)
            _DRAWN[i] = [{"key": f"tile{i}/{j}", "source": "tile", "tile": str(path),
                          "start": start, "goal": goal}
                         for j, (start, goal) in enumerate(drawn)]  # fmt: skip
        out += _DRAWN[i]
    return out


def pairs(emap, n: int, rng) -> list:
    lo, hi = PAIR_DISTANCE_M
    return base.random_pairs(emap, n, rng, distance_m=(lo, hi))


def closed_loop(task: dict, variant: str) -> dict:
    fields, _ = VARIANTS[variant]
    emap = base.terrain_of(task)
    try:
        nav = Navigator(emap, pretrained_student(), lidar_preset("vlp16"), NavigateConfig(**fields))
        result = nav.run(task["start"], task["goal"])
    except MtrmapError as err:
        return {"key": task["key"], "variant": variant, "refused": str(err)}
    row = {"key": task["key"], "variant": variant, **result.summary()}
    row["kind_at_end"] = base.kind_at(task, result.final_x, result.final_y)
    return row


def run_one(job: tuple[dict, str]) -> dict:
    task, variant = job
    row = base.upper_bound(task) if variant == "upper bound" else closed_loop(task, variant)
    return {**row, "source": task["source"]}


def settings_of(args) -> dict:
    return {"tile_seed": TILE_SEED, "blocks": TILE.blocks, "pairs_per_tile": PAIRS_PER_TILE,
            "pair_distance_m": list(PAIR_DISTANCE_M), "feasible": args.feasible,
            "infeasible": args.infeasible, "drift_tasks": args.drift_tasks}  # fmt: skip


def open_log(path: Path, settings: dict) -> list[dict]:
    """The rows already in the run log (its settings line checked), or a new log."""
    if not path.is_file() or not path.read_text().strip():
        path.write_text(json.dumps({"settings": settings}) + "\n")
        return []
    lines = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    if lines[0].get("settings") != settings:
        raise SystemExit(
            f"error: {path} was made with other settings ({lines[0].get('settings')}); rerun "
            f"with those, or give another --runs (the log is left as it is)"
        )
    return lines[1:]


def chosen(rows: list[dict], pool: list[dict], n_feasible: int, n_infeasible: int):
    """(feasible, infeasible) tasks: the first of each, in drawn order, the oracle decided."""
    decided = {r["key"]: r["feasible"] for r in rows if r["variant"] == "upper bound"}
    feasible = [t for t in pool if decided.get(t["key"]) is True][:n_feasible]
    infeasible = [t for t in pool if decided.get(t["key"]) is False][:n_infeasible]
    return feasible, infeasible


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--feasible", type=int, default=60)
    parser.add_argument("--infeasible", type=int, default=30)
    parser.add_argument("--drift-tasks", type=int, default=10)
    parser.add_argument("--max-tiles", type=int, default=60, help="draw pairs on at most this many")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--runs", default="docs/bench/navigate_scale_runs.jsonl")
    parser.add_argument("--json", default="docs/bench/navigate_scale.json")
    parser.add_argument("--tiles-dir", default="runs/navigate_scale_tiles")
    parser.add_argument("--summarise", action="store_true", help="only write --json")
    args = parser.parse_args()
    runs = Path(args.runs)
    rows = open_log(runs, settings_of(args))
    if not args.summarise:
        spawn = multiprocessing.get_context("spawn")  # forked OpenMP hangs
        pool = ProcessPoolExecutor(args.workers, mp_context=spawn, initializer=base._one_thread)
        with pool, runs.open("a") as log:
            rows = decide(pool, log, rows, args)
            rows = drive(pool, log, rows, args)
    write_summary(rows, args, Path(args.json))


def decide(pool, log, rows: list[dict], args) -> list[dict]:
    """Oracle runs on the drawn pairs, a tile's worth at a time, until enough of each."""
    tiles = 0
    while tiles < args.max_tiles:
        tiles += 4
        drawn = candidates(Path(args.tiles_dir), tiles)
        feasible, infeasible = chosen(rows, drawn, args.feasible, args.infeasible)
        if len(feasible) >= args.feasible and len(infeasible) >= args.infeasible:
            break
        rows += _run_jobs(pool, log, [(t, "upper bound") for t in drawn], rows, "oracle")
    return rows


def drive(pool, log, rows: list[dict], args) -> list[dict]:
    drawn = candidates(Path(args.tiles_dir), _tiles_used(rows))
    feasible, infeasible = chosen(rows, drawn, args.feasible, args.infeasible)
    sets = {"all": feasible + infeasible, "feasible": feasible,
            "drift": feasible[: args.drift_tasks]}  # fmt: skip
    jobs = [(t, v) for v, (_, which) in VARIANTS.items() for t in sets[which]]
    return rows + _run_jobs(pool, log, jobs, rows, "closed loop")


def _tiles_used(rows: list[dict]) -> int:
    keys = [r["key"] for r in rows if r["variant"] == "upper bound"]
    return max((int(k.split("/")[0][4:]) for k in keys), default=-1) + 1


def _run_jobs(pool, log, jobs: list, rows: list[dict], desc: str) -> list[dict]:
    done = {(r["key"], r["variant"]) for r in rows}
    jobs = [j for j in jobs if (j[0]["key"], j[1]) not in done]
    futures = [pool.submit(run_one, job) for job in jobs]
    new = []
    for future in tqdm(as_completed(futures), total=len(jobs), desc=desc, unit="run"):
        row = future.result()
        log.write(json.dumps(row) + "\n")
        log.flush()
        new.append(row)
    return new


def write_summary(rows: list[dict], args, out: Path) -> None:
    bound = {r["key"]: r for r in rows if r["variant"] == "upper bound"}
    order = sorted(bound, key=lambda k: tuple(int(v) for v in k[4:].split("/")))
    feasible = [k for k in order if bound[k]["feasible"]][: args.feasible]
    infeasible = [k for k in order if not bound[k]["feasible"]][: args.infeasible]
    record = {"machine": machine_summary(), "settings": settings_of(args),
              "drawn": len(bound), "feasible": len(feasible), "infeasible": len(infeasible),
              "variants": {}}  # fmt: skip
    for variant in VARIANTS:
        mine = {r["key"]: r for r in rows if r["variant"] == variant}
        on = [mine[k] for k in feasible if k in mine]
        off = [mine[k] for k in infeasible if k in mine]
        record["variants"][variant] = summary(on, off, bound)
    out.write_text(json.dumps(record, indent=1) + "\n")
    print(json.dumps({k: v for k, v in record.items() if k != "variants"}, indent=1))
    for variant, v in record["variants"].items():
        s = v["feasible_success"]
        print(f"{variant}: {s['k']}/{s['n']} reached, Wilson {s['wilson95']}; "
              f"infeasible given up {v['infeasible_given_up']['k']}/{v['infeasible_given_up']['n']}")  # noqa: E501


def summary(on: list[dict], off: list[dict], bound: dict) -> dict:
    ran = [r for r in on + off if "compute_ms" in r]
    ratios = [(r["time_s"] / bound[r["key"]]["time_s"],
               r["distance_m"] / bound[r["key"]]["distance_m"])
              for r in on if r.get("success")]  # fmt: skip

    def spread(values):
        return {"median": _round(np.median(values)), "p95": _round(np.percentile(values, 95))} \
            if values else {}  # fmt: skip

    def of(part, stat):
        return [r["compute_ms"][part][stat] for r in ran]

    compute = {
        part: {"median_of_medians": _round(np.median(of(part, "median"))),
               "median_of_p95": _round(np.median(of(part, "p95"))),
               "max_p95": _round(max(of(part, "p95")))}
        for part in ("scan", "fuse", "map", "plan", "robot", "total") if ran
    }  # fmt: skip
    return {
        "feasible_success": base.share(on, lambda r: r.get("success", False)),
        "feasible_reasons": dict(Counter(r.get("reason", "refused") for r in on)),
        "infeasible_given_up": base.share(off, lambda r: r.get("reason") in GIVE_UPS),
        "infeasible_reasons": dict(Counter(r.get("reason", "refused") for r in off)),
        "tip_overs": base.share(on + off, lambda r: r.get("reason") == "tilt"),
        "time_vs_oracle": spread([t for t, _ in ratios]),
        "distance_vs_oracle": spread([d for _, d in ratios]),
        "compute_ms": compute,
        "robot_keeps_up": base.share(ran, lambda r: r["compute_ms"]["robot"]["p95"] <= 500.0),
        "pose_error_final_m": spread([r["pose_error_m"]["final"] for r in ran]),
        "map_error_p95_m": spread([r["map_error_m"]["p95"] for r in ran
                                   if math.isfinite(r["map_error_m"]["p95"])]),  # fmt: skip
        "misses": [{k: r.get(k) for k in ("key", "reason", "detail", "kind_at_end")}
                   for r in on if not r.get("success")],  # fmt: skip
    }


def _round(value) -> float:
    return round(float(value), 3)


if __name__ == "__main__":
    main()
