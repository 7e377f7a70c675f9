"""The closed loop in one process and over ROS 2, side by side, on the planning scenes.

    python benchmarks/ros2_navigate.py [--runs docs/bench/ros2_navigate_runs.jsonl]
        [--json docs/bench/ros2_navigate.json] [--tasks plateau/...] [--lidar-hz HZ]

Every task of :mod:`mtrmap.terrain.planning_scenes` is driven twice with the shipped model,
the VLP-16 and the default NavigateConfig: by ``mtrmap navigate`` (one process, the parts
one after another each cycle, simulated time) and by ``mtrmap ros2 navigate`` (sim,
elevation, mapper, planner and follower as five processes on a private loopback domain, the
simulation in real time). The runs go one at a time: the ROS 2 loop shares the machine's
cores with its own simulator and must not share them with another run.

Each run is appended to ``--runs`` (JSON lines) as it ends, and a rerun skips the runs already
there. ``--json`` gets per transport the tasks reached, the verdicts, time and distance, and
the compute per part (median of the runs' medians and p95s), with the machine.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from tqdm import tqdm

from mtrmap.hardware import machine_summary
from mtrmap.io import save_elevation
from mtrmap.terrain.planning_scenes import SCENES

TRANSPORTS = {"in-process": ["navigate"], "ros2": ["ros2", "navigate"]}


def scene_tasks() -> list[dict]:
    out = []
    for scene, make in SCENES.items():
        for t in make()[1]:
            out.append({"key": f"{scene}/{t.name}", "scene": scene, "start": t.start,
                        "goal": t.goal})  # fmt: skip
    return out


def run(task: dict, transport: str, folder: Path, extra: tuple[str, ...] = ()) -> dict:
    """One ``mtrmap [ros2] navigate`` of ``task``; its RESULT.json less the track."""
    terrain = folder / f"{task['scene']}.npz"
    if not terrain.exists():
        save_elevation(SCENES[task["scene"]]()[0], terrain)
    out = folder / f"{task['key'].replace('/', '_').replace(' ', '_')}_{transport}.json"
    x, y, yaw = task["start"]
    cmd = [sys.executable, "-m", "mtrmap.cli", *TRANSPORTS[transport], str(terrain),
           "--start", f"{x},{y},{yaw}", "--goal", f"{task['goal'][0]},{task['goal'][1]}",
           "--out", str(out)]  # fmt: skip
    if transport == "ros2":
        cmd += extra
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    result = json.loads(out.read_text())
    result.pop("track", None)
    return {"key": task["key"], "transport": transport, **result}


def summary(runs: list[dict]) -> dict:
    out = {}
    for transport in TRANSPORTS:
        rows = [r for r in runs if r["transport"] == transport]
        if not rows:
            continue
        parts = sorted({p for r in rows for p in r["compute_ms"]})
        compute = {
            p: {
                stat: round(float(np.nanmedian([r["compute_ms"][p][stat] for r in rows
                                                if p in r["compute_ms"]])), 1)
                for stat in ("median", "p95")
            }
            for p in parts
        }  # fmt: skip
        out[transport] = {
            "tasks": len(rows),
            "reached": sum(r["success"] for r in rows),
            "reasons": {k: sum(r["reason"] == k for r in rows) for k in
                        sorted({r["reason"] for r in rows})},  # fmt: skip
            "keeps_up": sum(bool(r["keeps_up"]) for r in rows),
            "compute_ms_median_of_runs": compute,
            "per_task": {r["key"]: {k: r[k] for k in ("success", "reason", "time_s",
                                                      "distance_m", "cycles", "replans")}
                         for r in rows},  # fmt: skip
        }
    both = {r["key"] for r in runs if r["transport"] == "ros2"} & {
        r["key"] for r in runs if r["transport"] == "in-process"
    }
    out["agree"] = sum(
        len({r["success"] for r in runs if r["key"] == k}) == 1 for k in sorted(both)
    )
    out["compared"] = len(both)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--runs", default="docs/bench/ros2_navigate_runs.jsonl")
    parser.add_argument("--json", default="docs/bench/ros2_navigate.json")
    parser.add_argument("--tasks", nargs="*", help="task keys (default: every scene task)")
    parser.add_argument("--lidar-hz", type=float, help="mtrmap ros2 navigate's --lidar-hz")
    args = parser.parse_args()
    tasks = [t for t in scene_tasks() if not args.tasks or t["key"] in args.tasks]
    runs_path = Path(args.runs)
    done = []
    if runs_path.exists():
        done = [json.loads(line) for line in runs_path.read_text().splitlines() if line]
    have = {(r["key"], r["transport"]) for r in done}
    todo = [(t, tr) for t in tasks for tr in TRANSPORTS if (t["key"], tr) not in have]
    with tempfile.TemporaryDirectory() as tmp:
        for task, transport in tqdm(todo, desc="runs", unit="run"):
            extra = ("--lidar-hz", str(args.lidar_hz)) if args.lidar_hz else ()
            row = run(task, transport, Path(tmp), extra)
            with runs_path.open("a") as f:
                f.write(json.dumps(row) + "\n")
            done.append(row)
    result = {"machine": machine_summary(), **summary(done)}
    Path(args.json).write_text(json.dumps(result, indent=1) + "\n")
    for transport in TRANSPORTS:
        s = result.get(transport)
        if s:
            print(f"{transport}: {s['reached']} of {s['tasks']} reached, {s['reasons']}, "
                  f"compute {s['compute_ms_median_of_runs']}")  # fmt: skip
    print(f"same verdict on {result['agree']} of {result['compared']} tasks; {result['machine']}")


if __name__ == "__main__":
    main()
