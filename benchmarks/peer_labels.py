"""Our simulation's labels against another simulator's: Chavez-Garcia et al.'s Pioneer 3-AT in
Gazebo, on their heightmaps.

    python benchmarks/peer_labels.py DATA --robot P3AT.yaml [--per-csv 4] [--json OUT]

DATA holds ``csvs/`` (``meta_training.csv`` and trajectory CSVs) and ``heightmaps/`` (PNG) of
the dataset in github.com/romarcg/traversability_estimation
(``code/dataset_generation_training``), and P3AT.yaml is the robot file ``mtrmap robot import``
makes of that repository's ``pioneer3at.urdf``. Their protocol (``dataset_generation_training.py``):
the robot drives forward at 0.15 m/s for 20 s from a random pose on a 10 x 10 m heightmap of
513 x 513 pixels (heights 0-1 m: the PNG's value over its bit depth's maximum); a pose row is
traversable when the robot advanced more than 0.10 m along its heading over the next 75 rows
(rows of the first and last 2 s are left out). It is a second physics engine's opinion, not
ground truth.

Their TIMESTAMP is wall-clock time (the script's comment: rows are 0.01 s, or 0.02 s "due to
the simulation load"), and their robot advances about the same 0.12 m per 75 rows however long
the rows took: so the window is taken in simulated time, as the free advance (the 90th
percentile of their advances) over 0.15 m/s, about 0.8 s.

For sampled rows (``--per-csv`` evenly spaced in 2-18 s per trajectory), this places our robot
at their pose less its run-up (its centre there, their yaw), settles it, drives it at 0.15 m/s
for ``RUN_UP_S`` so that it is moving as theirs was, and applies their rule to its advancement
over the window. It also reports our own label rules (``mtrmap.labels``, the paper's: a rollout
from rest) for the cell ahead of the robot's front at their pose.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from collections import Counter
from pathlib import Path

import numpy as np
from PIL import Image
from tqdm import tqdm

from mtrmap.errors import MtrmapError
from mtrmap.grid import ElevationMap
from mtrmap.hardware import machine_summary
from mtrmap.labels import LabelThresholds, label_of
from mtrmap.robot import circumcircle_radius
from mtrmap.robots import load_robot
from mtrmap.sim.config import PhysicsConfig, SimConfig
from mtrmap.sim.drive import DriveConfig, Vehicle
from mtrmap.sim.rollout import Rollout

SIDE_M, WINDOW_ROWS, THRESHOLD_M, SPEED_MPS = 10.0, 75, 0.10, 0.15
RUN_UP_S = 0.6  # our robot's speed loop reaches 0.15 m/s well within this on flat ground


def heightmap(path: Path) -> ElevationMap:
    """Their PNG as a map: x right, y up, origin at the map's centre (their simulation frame)."""
    img = np.asarray(Image.open(path))
    if img.ndim == 3:
        img = img[..., :3].mean(axis=2)
    scale = 65535.0 if img.dtype == np.uint16 else 255.0
    heights = (img.astype(np.float64) / scale)[::-1]  # image row 0 is the map's top (y max)
    res = SIDE_M / heights.shape[1]
    return ElevationMap.from_array(heights.astype(np.float32), res, (-SIDE_M / 2, -SIDE_M / 2))


def their_rows(path: Path, per_csv: int) -> list[dict]:
    """Sampled rows with their pose, their advancement over the window, and its time (s)."""
    with open(path, newline="") as f:
        rows = [{k.strip(): v for k, v in r.items()} for r in csv.DictReader(f)]
    t = np.array([float(r["TIMESTAMP"]) for r in rows])
    x = np.array([float(r["S_RCP_X"]) for r in rows])
    y = np.array([float(r["S_RCP_Y"]) for r in rows])
    yaw = np.array([float(r["S_RCO_G"]) for r in rows])
    roll = np.array([float(r["S_RCO_A"]) for r in rows])
    pitch = np.array([float(r["S_RCO_B"]) for r in rows])
    ok = np.flatnonzero((t >= 2) & (t <= 18) & (np.arange(len(t)) + WINDOW_ROWS < len(t)))
    ok = ok[(np.abs(roll[ok]) <= 2.0) & (np.abs(pitch[ok]) <= 2.0)]
    if len(ok) == 0:
        return []
    out = []
    for i in ok[np.linspace(0, len(ok) - 1, per_csv).astype(int)]:
        j = i + WINDOW_ROWS
        advance = (x[j] - x[i]) * math.cos(yaw[i]) + (y[j] - y[i]) * math.sin(yaw[i])
        out.append(
            {"x": x[i], "y": y[i], "yaw": yaw[i], "advance_m": advance, "window_s": t[j] - t[i]}
        )
    return out


def ours(rollout: Rollout, vehicle: Vehicle, robot, row: dict, window_s: float) -> dict:
    """Our robot at their pose: its advancement over ``window_s`` driving straight at 0.15 m/s
    after a run-up that ends at their pose, and our label there (the labelling rollout of the
    cell ahead of the robot's front, the paper's rules)."""
    d = (math.cos(row["yaw"]), math.sin(row["yaw"]))
    ahead = robot.length_m / 2 + circumcircle_radius(rollout.raw_elevation.resolution)
    outcome = rollout.run(row["x"] + ahead * d[0], row["y"] + ahead * d[1], row["yaw"])
    if outcome.invalid:
        return {"invalid": True, "reason": outcome.reason}
    back = 0.5 * SPEED_MPS * RUN_UP_S  # about where a robot ramping up to speed starts
    x, y = row["x"] - back * d[0], row["y"] - back * d[1]
    try:
        failure = vehicle.start((x, y, row["yaw"]))
    except MtrmapError as err:
        return {"invalid": True, "reason": str(err).split(": ")[-1]}
    s = np.linspace(0.0, 3.0, 61)
    path = np.column_stack([x + s * d[0], y + s * d[1], np.full(61, row["yaw"])])
    failure = failure or vehicle.follow(path, RUN_UP_S)
    x0, y0, _ = vehicle.pose()
    failure = failure or vehicle.follow(path, window_s)
    x1, y1, _ = vehicle.pose()
    advance = (x1 - x0) * d[0] + (y1 - y0) * d[1]
    label = label_of(outcome, LabelThresholds())
    return {"invalid": False, "advance_m": float(advance), "label": label, "failure": failure}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("data", type=Path)
    parser.add_argument("--robot", type=Path, required=True)
    parser.add_argument("--per-csv", type=int, default=4)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    robot_file = load_robot(args.robot)
    robot, steering = robot_file.robot, robot_file.steering
    meta = list(csv.DictReader(open(args.data / "csvs" / "meta_training.csv")))
    jobs = [
        (r["CSV"].strip(), r["HEIGHTMAP"].strip())
        for r in meta
        if (args.data / "csvs" / r["CSV"].strip()).is_file()
    ]
    rows_out, rollouts = [], {}
    sampled = {name: their_rows(args.data / "csvs" / name, args.per_csv) for name, _ in jobs}
    free = np.percentile([r["advance_m"] for rows in sampled.values() for r in rows], 90)
    window_s = float(free / SPEED_MPS)
    for name, hm in tqdm(jobs, desc="trajectories"):
        if not sampled[name]:
            continue
        if hm not in rollouts:
            emap = heightmap(args.data / "heightmaps" / hm)
            drive = DriveConfig(speed_mps=SPEED_MPS, min_speed_mps=SPEED_MPS)
            # bare wheels in both, as the labels were simulated (a drive's default gives a
            # skid robot geared wheels)
            rollouts[hm] = (Rollout(emap, SimConfig(robot=robot)),
                            Vehicle(emap, drive, robot, steering, PhysicsConfig()))  # fmt: skip
        for row in sampled[name]:
            mine = ours(*rollouts[hm], robot, row, window_s)
            rows_out.append({"csv": name, "heightmap": hm, **row, "ours": mine})
    valid = [r for r in rows_out if not r["ours"]["invalid"]]
    theirs = np.array([r["advance_m"] > THRESHOLD_M for r in valid])
    ours_rule = np.array([r["ours"]["advance_m"] > THRESHOLD_M for r in valid])
    ours_label = np.array([r["ours"]["label"] == 1 for r in valid])
    their_p90 = float(np.percentile([r["advance_m"] for r in valid], 90))
    our_p90 = float(np.percentile([r["ours"]["advance_m"] for r in valid], 90))
    by_map = {}
    for hm in sorted({r["heightmap"] for r in valid}):
        sel = np.array([r["heightmap"] == hm for r in valid])
        by_map[hm] = {"samples": int(sel.sum()),
                      "agree_their_rule": round(float((theirs[sel] == ours_rule[sel]).mean()), 3),
                      "theirs_traversable": round(float(theirs[sel].mean()), 3)}  # fmt: skip
    summary = {
        "samples": len(rows_out),
        "valid": len(valid),
        "invalid_reasons": dict(
            Counter(r["ours"]["reason"] for r in rows_out if r["ours"]["invalid"])
        ),
        "theirs_traversable": round(float(theirs.mean()), 4),
        "ours_traversable_their_rule": round(float(ours_rule.mean()), 4),
        "agree_their_rule": round(float((theirs == ours_rule).mean()), 4),
        "agree_our_labels": round(float((theirs == ours_label).mean()), 4),
        "window_s": round(window_s, 3),
        "their_advance_p90_m": round(their_p90, 4),
        "our_advance_p90_m": round(our_p90, 4),
        "both_traversable": int((theirs & ours_rule).sum()),
        "both_not": int((~theirs & ~ours_rule).sum()),
        "only_theirs": int((theirs & ~ours_rule).sum()),
        "only_ours": int((~theirs & ours_rule).sum()),
        "by_heightmap": by_map,
    }
    for k, v in summary.items():
        if k != "by_heightmap":
            print(f"{k}: {v}")
    for hm, v in by_map.items():
        print(f"  {hm:<18} {v}")
    print(f"machine: {machine_summary()}")
    if args.json:
        record = {"machine": machine_summary(), "summary": summary, "rows": rows_out}
        args.json.write_text(json.dumps(record, indent=1, default=float) + "\n")


if __name__ == "__main__":
    main()
