"""Scenes where the right answer depends on the robot, driven in MuJoCo by each robot file.

    python benchmarks/robot_scenes.py [--json docs/bench/robot_scenes.json]

Four robots: the Hunter SE (Ackermann: rear-wheel drive, free front wheels, wheels of 0.1375 m
radius, track 0.52 m), the Scout Mini (skid: four driven wheels of 0.0875 m, track 0.49 m),
the Scout 2.0 (skid: four driven wheels of 0.1646 m, track 0.583 m) and MRover (skid: six
driven wheels of 0.13 m on a 0.83 m wheelbase, the front and middle pair of each side on a
bogie, track 0.91 m, 0.32 m under its chassis, 50 kg, 7.6 N m a wheel), from
``src/mtrmap/robots/``. Each drives a straight path across each scene at the labelling
protocol's 0.2 m/s (``mtrmap drive``'s follower and judge). What geometry and statics say, and so
what each robot is expected to do, was written down before the runs (EXPECTED):

- **step_4cm / step_8cm**, a step up across the path. A wheel meets the edge at the angle phi,
  cos phi = (r - h) / r. A free wheel pushed into it needs a push of tan phi times its load; a
  driven wheel adds its own grip. Hunter: 4 cm (h/r 0.29: tan phi 0.84 x its front load 0.41 mg
  = 0.34 mg, under its rear wheels' grip 0.8 x 0.59 mg = 0.47 mg) yes, 8 cm (h/r 0.58: 0.88 mg)
  no; its spec sheet says 5 cm. Scout Mini: 4 cm (h/r 0.46) yes with four driven wheels, 8 cm
  (h/r 0.91, the edge at 85 degrees) no. Scout 2.0: both (h/r 0.24 and 0.49) yes.
- **trench_20cm**, 0.2 m wide and 0.3 m deep across the path. The Scout Mini's wheels (0.175 m
  across) fall in and meet a 0.3 m wall: no. The Hunter's dip 4.3 cm and meet a 4.3 cm edge
  (as the 4 cm step): yes. The Scout 2.0's dip 3.4 cm: yes.
- **raised_path_55cm / raised_path_50cm**, a path 0.2 m above the ground on both sides, 3 m long,
  from a wide platform at its height. A robot stays on it while its wheel centres do (half
  track under half the path's width): 0.55 m: Hunter (0.26) and Scout Mini (0.245) yes, Scout
  2.0 (0.29) no; 0.50 m: only the Scout Mini (0.245 < 0.25, by 5 mm) yes.
- **ridge_15cm**, a ridge 0.25 m wide and 0.15 m high along the path (a log the robot would
  straddle; the hump between two ruts), 2 m long, its end a vertical face. It fits between
  every robot's wheels (their inner gap 0.37 m or more), so only the chassis meets it: a robot
  passes when its clearance exceeds 0.15 m. Hunter (0.12), Scout Mini (0.121), Scout 2.0
  (0.138): no. MRover (0.322): yes.
- **MRover** (written with the ridge, before its runs). A third of its weight on each axle,
  six motors of 7.6 N m at 0.13 m: 351 N = 0.72 mg of drive in all. step_4cm: the front
  wheels meet the edge at phi = 46 degrees, tan phi x mg / 3 = 0.35 mg, under both the drive
  and the other four wheels' grip (0.53 mg): yes. step_8cm: phi = 67 degrees, 0.79 mg, more
  than its motors give: no. trench_20cm: its wheels dip 4.7 cm, an edge as the 4 cm step:
  yes. Both raised paths: half track 0.455 m: no. slope_33deg: m g sin 33 = 267 N; with its
  centre of mass 0.31 m up the front axle keeps 37 N, the rear 237 N, so the front wheels
  grip 30 N, the middle 110 N, the rear their torque, 117 N: 257 N, 4 % short: no.
- **slope_33deg**, a 33 degree ramp up to 1 m. Rear-wheel drive: the rear wheels' grip with
  the load moving back on the slope falls short (the Hunter's spec: 30 degrees): no. Four
  driven wheels: the grip limit is atan(0.8) = 38.7 degrees and both Scouts' torque exceeds
  m g sin 33 (Mini 155 N against 117 N, Scout 2.0 365 N against 278 N): yes.

A drive succeeds when the robot gets to the path's end (``mtrmap drive``: within 0.5 m, no
tilt over 45 degrees, no stall of 5 cm in 3 s).

With ``--model ROBOT=STUDENT`` (repeatable) the robot's own student maps each scene too, and
its verdict is set beside the drive's: the path is crossable by the map when every cell on it
between x = -2.5 and 2.5 m is traversable heading east (P >= 0.5).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from mtrmap.grid import ElevationMap
from mtrmap.hardware import machine_summary
from mtrmap.robots import load_robot
from mtrmap.sim.config import PhysicsConfig
from mtrmap.sim.drive import DriveConfig, drive_path

RES = 0.04
ROBOTS = {name: Path(__file__).parents[1] / "src/mtrmap/robots" / f"{name}.yaml"
          for name in ("hunter_se", "scout_mini", "scout_v2", "mrover")}  # fmt: skip
EXPECTED = {  # scene: (hunter_se, scout_mini, scout_v2, mrover), written before its first run
    "step_4cm": (True, True, True, True),
    "step_8cm": (False, False, True, False),
    "trench_20cm": (True, False, True, True),
    "raised_path_55cm": (True, True, False, False),
    "raised_path_50cm": (False, True, False, False),
    "ridge_15cm": (False, False, False, True),
    "slope_33deg": (False, True, True, False),
}
START_X, END_X = -3.0, 3.0


def _grid(length_m: float = 10.0, width_m: float = 3.0):
    """(x, y) of cell centres of a map x -5..5 m, y -1.5..1.5 m, and its origin."""
    cols, rows = int(round(length_m / RES)), int(round(width_m / RES))
    origin = (-length_m / 2, -width_m / 2)
    x = origin[0] + (np.arange(cols) + 0.5) * RES
    y = origin[1] + (np.arange(rows) + 0.5) * RES
    return *np.meshgrid(x, y), origin


def scene(name: str) -> ElevationMap:
    """The scene's map: the feature at x = 0 across the path along +x at y = 0."""
    x, y, origin = _grid()
    if name.startswith("step_"):
        h = float(name[5:-2]) / 100 * (x >= 0)
    elif name == "trench_20cm":
        h = np.where((x >= 0) & (x < 0.2), -0.3, 0.0)
    elif name.startswith("raised_path_"):
        width = float(name[12:-2]) / 100
        on = (x < -1.0) | (x > 2.0) | (np.abs(y) <= width / 2)
        h = np.where(on, 0.2, 0.0)
    elif name == "ridge_15cm":
        h = np.where((x >= 0) & (x < 2.0) & (np.abs(y) <= 0.125), 0.15, 0.0)
    elif name == "slope_33deg":
        h = np.clip(x * math.tan(math.radians(33)), 0.0, 1.0)
    else:
        raise ValueError(name)
    return ElevationMap.from_array(h.astype(np.float32), RES, origin)


def run(scene_name: str, robot_name: str) -> dict:
    robot = load_robot(ROBOTS[robot_name])
    n = int(round((END_X - START_X) / 0.05)) + 1
    path = np.column_stack([np.linspace(START_X, END_X, n), np.zeros(n), np.zeros(n)])
    cfg = DriveConfig(speed_mps=0.2, min_speed_mps=0.2)
    t0 = time.perf_counter()
    # bare wheels, as the robot's labels were simulated (a drive gives a skid robot geared ones)
    result = drive_path(
        scene(scene_name), path, cfg, robot.robot, robot.steering, physics=PhysicsConfig()
    )
    return {
        "success": result.success,
        "reason": result.reason,
        "progress_m": round(result.progress_m, 3),
        "max_pitch_deg": round(result.max_pitch_deg, 1),
        "max_roll_deg": round(result.max_roll_deg, 1),
        "compute_s": round(time.perf_counter() - t0, 2),
    }


def model_verdict(scene_name: str, robot_name: str, student: Path) -> dict:
    """What ``student`` (made for ``robot_name``) says of the scene's path heading east: the
    lowest P(traversable) of its cells from x = -2.5 to 2.5 m at y = 0."""
    from mtrmap.mapping.mtrmapper import MTrMapper
    from mtrmap.models.checkpoint import read_meta
    from mtrmap.robots import robot_for_model

    robot_for_model(read_meta(student), str(student), load_robot(ROBOTS[robot_name]))
    emap = scene(scene_name)
    trav = MTrMapper.from_checkpoint(student)(emap).trav[0]  # heading east
    row, cols = emap.world_to_index(np.array([-2.5, 2.5]), np.zeros(2))
    lowest = float(np.nanmin(trav[row[0], cols[0] : cols[1] + 1]))
    return {"model_min_p": round(lowest, 3), "model_crossable": lowest >= 0.5}


def _models(pairs: list[str]) -> dict[str, Path]:
    out = {}
    for pair in pairs:
        name, _, path = pair.partition("=")
        if name not in ROBOTS or not path:
            raise SystemExit(f"--model wants ROBOT=STUDENT, ROBOT one of {', '.join(ROBOTS)}")
        out[name] = Path(path)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", type=Path, help="write the results here")
    parser.add_argument(
        "--model", action="append", default=[], metavar="ROBOT=STUDENT",
        help="also map each scene with this robot's student (repeatable)",
    )  # fmt: skip
    args = parser.parse_args()
    models = _models(args.model)
    rows, agree = {}, 0
    jobs = [(s, r) for s in EXPECTED for r in ROBOTS]
    for scene_name, robot_name in tqdm(jobs, desc="drives"):
        out = run(scene_name, robot_name)
        if robot_name in models:
            out.update(model_verdict(scene_name, robot_name, models[robot_name]))
            out["model_agrees"] = out["model_crossable"] == out["success"]
        out["expected"] = EXPECTED[scene_name][list(ROBOTS).index(robot_name)]
        out["as_expected"] = out["success"] == out["expected"]
        agree += out["as_expected"]
        rows.setdefault(scene_name, {})[robot_name] = out
    print(f"{'scene':<18}" + "".join(f"{r:>26}" for r in ROBOTS))
    for scene_name, by_robot in rows.items():
        cells = []
        for r in ROBOTS:
            o = by_robot[r]
            mark = (
                "" if o["as_expected"] else " (expected " + ("yes" if o["expected"] else "no") + ")"
            )
            cells.append(f"{('yes' if o['success'] else 'no') + mark:>26}")
        print(f"{scene_name:<18}" + "".join(cells))
    for scene_name, by_robot in rows.items():
        for r, o in by_robot.items():
            if not o["success"]:
                print(f"  {scene_name} / {r}: {o['reason']}")
    total = len(jobs)
    print(f"as expected: {agree} of {total}; machine: {machine_summary()}")
    summary = {"as_expected": agree, "drives": total}
    for name, student in models.items():
        mine = [by_robot[name] for by_robot in rows.values()]
        agrees = summary.setdefault("model_agrees", {})
        agrees[name] = sum(o["model_agrees"] for o in mine)
        verdicts = ", ".join(
            f"{s} {'yes' if rows[s][name]['model_crossable'] else 'no'} "
            f"({rows[s][name]['model_min_p']:.2f})"
            for s in rows
        )
        print(f"{name}'s student ({student}): agrees with the drive on "
              f"{agrees[name]} of {len(mine)}: {verdicts}")  # fmt: skip
    if args.json:
        record = {"machine": machine_summary(), "summary": summary, "scenes": rows}
        args.json.write_text(json.dumps(record, indent=1) + "\n")


if __name__ == "__main__":
    main()
