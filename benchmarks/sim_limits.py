"""The simulated robot's climbing limits, found by sweeping purpose-built terrains.

    python benchmarks/sim_limits.py

Prints the steepest slope the robot climbs and descends under the label rules, the steepest
slope it can stand on nose-down without sliding, and the highest step it climbs (every cell of
the approach traversable). Compare with the Hunter SE spec sheet: 30 deg, 50 mm, unloaded.
"""

from __future__ import annotations

import argparse
import dataclasses
import math

import numpy as np
from machine import machine_summary

from mtrmap.labels import label_of
from mtrmap.sim import probe_terrains
from mtrmap.sim.config import SimConfig
from mtrmap.sim.rollout import Rollout

CFG = SimConfig()


def configure(settle_s: float) -> None:
    global CFG
    CFG = dataclasses.replace(
        CFG, protocol=dataclasses.replace(CFG.protocol, settle_time_s=settle_s)
    )


def slope_outcomes(angle: float):
    emap = probe_terrains.slope(angle)
    rollout = Rollout(emap, CFG)
    x, y = emap.cell_to_world(*probe_terrains.centre_cell(emap))
    return rollout.run(x, y, 0.0), rollout.run(x, y, math.pi)


def step_climbed(height: float) -> bool:
    """Whether every target cell from 0.3 m before to 0.5 m past the edge is traversable."""
    emap = probe_terrains.step(height, offset_m=0.0)
    rollout = Rollout(emap, CFG)
    row, col = probe_terrains.centre_cell(emap)
    cells = range(col - 8, col + 13)
    return all(label_of(rollout.run(*emap.cell_to_world(row, c), 0.0)) == 1 for c in cells)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument(
        "--settle",
        type=float,
        default=SimConfig().protocol.settle_time_s,
        help="settle time in seconds (default: the protocol's)",
    )
    parser.add_argument("--no-steps", action="store_true", help="skip the step sweep")
    configure(parser.parse_args().settle)
    args = parser.parse_args()
    climb = descend = hold = 0.0
    for angle in np.arange(2.0, 46.0, 1.0):
        up, down = slope_outcomes(float(angle))
        if label_of(up) == 1:
            climb = angle
        if label_of(down) == 1:
            descend = angle
        if (
            down.settle_speed_mps < CFG.protocol.rest_speed_mps
            and down.settle_displacement_m < 0.02
        ):
            hold = angle
        print(
            f"  {angle:4.0f} deg: up {label_of(up)} (pass {up.pass_time_s:.2f} s), down "
            f"{label_of(down)} (settle slid {100 * down.settle_displacement_m:.0f} cm, "
            f"{down.settle_speed_mps:.2f} m/s)"
        )
    heights = [] if args.no_steps else np.arange(0.01, 0.31, 0.01)
    step = max((h for h in heights if step_climbed(float(h))), default=0.0)
    print(
        f"steepest slope climbed: {climb:.0f} deg; descended: {descend:.0f} deg; "
        f"held nose-down without sliding: {hold:.0f} deg; highest step climbed: "
        f"{100 * step:.0f} cm (spec: 30 deg, 5 cm)"
    )
    print(f"machine: {machine_summary()}")


if __name__ == "__main__":
    main()
