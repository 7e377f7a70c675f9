"""How fast a skid-steer robot turns on the spot in MuJoCo, against what friction predicts.

    python benchmarks/skid_turn.py [--json docs/bench/skid_turn.json]

A skid robot turns by driving its two sides in opposite directions while its wheels slip
sideways. With Coulomb friction (every wheel sliding, the same load on each), wheels at
(+-a, +-b) from the centre whose rims run at +-u turn the body at w = b u / (a^2 + b^2) (the
moments of the four friction forces about the centre cancel), half of the no-slip rate u / b
for a square layout. Real robots of that layout come close: Clearpath's Husky, wheelbase 0.51 m
and track 0.55 m, runs with ROS's wheel_separation_multiplier 1.875, i.e. at 53 % of u / b.

This turns the Hunter SE's body with every wheel driven (``drive: skid``), and variants of its
wheelbase, friction and MuJoCo settings, on flat ground for 3 s after a 1 s settle at a side
speed u = 0.26 m/s (1 rad/s asked), and prints the yaw rate reached as a share of u / b
beside the Coulomb share.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from mtrmap.grid import ElevationMap
from mtrmap.hardware import machine_summary
from mtrmap.robot import RobotSpec
from mtrmap.sim.config import PhysicsConfig
from mtrmap.sim.mujoco_scene import TerrainScene, import_mujoco

ASKED_RAD_S = 1.0
SKID = dataclasses.replace(RobotSpec(), name="hunter_skid", drive="skid")
VARIANTS = {
    "hunter_skid": (SKID, PhysicsConfig()),
    "timestep_2ms": (SKID, PhysicsConfig(timestep_s=0.002)),
    "cylinder_wheels": (SKID, PhysicsConfig(wheel_geom="cylinder")),
    "pyramidal_cone": (SKID, PhysicsConfig(cone="pyramidal", impratio=1.0)),
    "friction_0.4": (dataclasses.replace(SKID, tyre_friction=0.4), PhysicsConfig()),
    "torque_40nm": (dataclasses.replace(SKID, max_wheel_torque_nm=40.0), PhysicsConfig()),
    "wheelbase_0.3m": (dataclasses.replace(SKID, wheelbase_m=0.3), PhysicsConfig()),
}


def turn_rate(robot: RobotSpec, physics: PhysicsConfig) -> float:
    """Mean yaw rate (rad/s) over 3 s of turning on the spot at ASKED_RAD_S."""
    mujoco = import_mujoco()
    scene = TerrainScene(ElevationMap.from_array(np.zeros((100, 100)), 0.04, (-2, -2)),
                         robot, physics)  # fmt: skip
    m, d = scene.model, scene.data
    d.qpos[2] = robot.wheel_radius_m + 0.005
    mujoco.mj_forward(m, d)
    dt = m.opt.timestep
    for _ in range(int(round(1.0 / dt))):
        scene.drive_command(0.0, 0.0, dt)
        mujoco.mj_step(m, d)
    yaws = []
    for _ in range(int(round(3.0 / dt))):
        scene.drive_command(0.0, ASKED_RAD_S, dt)
        mujoco.mj_step(m, d)
        xmat = d.xmat[scene.base_body]
        yaws.append(math.atan2(xmat[3], xmat[0]))
    return float(np.unwrap(yaws)[-1] - np.unwrap(yaws)[0]) / (3.0 - dt)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", type=Path, help="write the results here")
    args = parser.parse_args()
    rows = {}
    for name, (robot, physics) in VARIANTS.items():
        a, b = robot.wheelbase_m / 2, robot.track_m / 2
        rate = turn_rate(robot, physics)
        rows[name] = {
            "yaw_rate_deg_s": round(math.degrees(rate), 2),
            "share_of_no_slip": round(rate / ASKED_RAD_S, 3),
            "coulomb_share": round(b * b / (a * a + b * b), 3),
        }
        row = rows[name]
        print(f"{name:<16} {row['yaw_rate_deg_s']:6.1f} deg/s: {row['share_of_no_slip']:.0%} "
              f"of u/b (Coulomb {row['coulomb_share']:.0%})")  # fmt: skip
    out = {"machine": machine_summary(), "asked_rad_s": ASKED_RAD_S, "variants": rows}
    print(f"machine: {out['machine']}")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
