"""How fast a skid-steer robot turns on the spot in MuJoCo, against what friction predicts.

    python benchmarks/skid_turn.py [--json docs/bench/skid_turn.json]

A skid robot turns by driving its two sides in opposite directions while its wheels slip
sideways. With Coulomb friction (every wheel sliding, the same load on each), a wheel at
(x, +-b) from the centre whose rim runs at +-u while the body turns at w slips at
(u - w b, w x), and its friction force points against that slip; the body turns at the w where
the moments of those forces about the centre cancel. For four wheels at (+-a, +-b) that is
w = b u / (a^2 + b^2), half of the no-slip rate u / b for a square layout. Real robots of that
layout come close: Clearpath's Husky, wheelbase 0.51 m and track 0.55 m, runs with ROS's
wheel_separation_multiplier 1.875, i.e. at 53 % of u / b.

This turns each robot on flat ground for 3 s after a 1 s settle, asked for 1 rad/s, and prints
the yaw rate reached as a share of u / b beside the Coulomb share. The robots: the Hunter SE's
body with every wheel driven (``drive: skid``) and variants of its wheelbase, friction and
MuJoCo settings, then the shipped skid robots (Scout Mini, MRover), each with bare wheels (the
labelling physics) and with the wheel armature of their drives
(``PhysicsConfig.wheel_armature_mass_ratio``, :data:`mtrmap.sim.drive.SKID_DRIVE_ARMATURE`).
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
from mtrmap.robots import load_robot
from mtrmap.sim.config import PhysicsConfig
from mtrmap.sim.drive import SKID_DRIVE_ARMATURE
from mtrmap.sim.mujoco_scene import TerrainScene, import_mujoco

ASKED_RAD_S = 1.0
ROBOTS = Path(__file__).resolve().parents[1] / "src" / "mtrmap" / "robots"
SKID = dataclasses.replace(RobotSpec(), name="hunter_skid", drive="skid")


def _armature(ratio: float) -> PhysicsConfig:
    return PhysicsConfig(wheel_armature_mass_ratio=ratio)


def variants() -> dict[str, tuple[RobotSpec, PhysicsConfig]]:
    scout_mini = load_robot(ROBOTS / "scout_mini.yaml").robot
    mrover = load_robot(ROBOTS / "mrover.yaml").robot
    return {
        "hunter_skid": (SKID, PhysicsConfig()),
        "timestep_2ms": (SKID, PhysicsConfig(timestep_s=0.002)),
        "cylinder_wheels": (SKID, PhysicsConfig(wheel_geom="cylinder")),
        "pyramidal_cone": (SKID, PhysicsConfig(cone="pyramidal", impratio=1.0)),
        "friction_0.4": (dataclasses.replace(SKID, tyre_friction=0.4), PhysicsConfig()),
        "torque_40nm": (dataclasses.replace(SKID, max_wheel_torque_nm=40.0), PhysicsConfig()),
        "wheelbase_0.3m": (dataclasses.replace(SKID, wheelbase_m=0.3), PhysicsConfig()),
        **{f"armature_{q:g}": (SKID, _armature(q)) for q in (0.25, 1.0, 4.0)},
        "scout_mini": (scout_mini, PhysicsConfig()),
        "scout_mini_drive": (scout_mini, _armature(SKID_DRIVE_ARMATURE)),
        "mrover": (mrover, PhysicsConfig()),
        "mrover_drive": (mrover, _armature(SKID_DRIVE_ARMATURE)),
    }


def coulomb_share(robot: RobotSpec) -> float:
    """The yaw rate Coulomb friction gives, as a share of u / b: the root in w of the friction
    moment of every wheel (equal loads), by bisection."""
    b = robot.track_m / 2
    xs = np.array([robot.axle_x_m(w) for w in robot.wheels])

    def moment(w: float) -> float:  # drive moment minus resistance, per unit friction force
        along, across = 1.0 - w * b, w * xs  # slip with u = 1
        return float(np.sum((along * b - across * xs) / np.hypot(along, across)))

    lo, hi = 0.0, 1.0 / b  # moment(0) > 0 > moment(u / b)
    for _ in range(60):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if moment(mid) > 0 else (lo, mid)
    return lo * b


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
    for name, (robot, physics) in variants().items():
        rate = turn_rate(robot, physics)
        rows[name] = {
            "robot": robot.name,
            "wheel_armature_mass_ratio": physics.wheel_armature_mass_ratio,
            "yaw_rate_deg_s": round(math.degrees(rate), 2),
            "share_of_no_slip": round(rate / ASKED_RAD_S, 3),
            "coulomb_share": round(coulomb_share(robot), 3),
        }
        row = rows[name]
        row["share_of_coulomb"] = round(row["share_of_no_slip"] / row["coulomb_share"], 3)
        print(f"{name:<18} {row['yaw_rate_deg_s']:6.1f} deg/s: {row['share_of_no_slip']:.0%} "
              f"of u/b (Coulomb {row['coulomb_share']:.0%})")  # fmt: skip
    out = {"machine": machine_summary(), "asked_rad_s": ASKED_RAD_S, "variants": rows}
    print(f"machine: {out['machine']}")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
