"""The simulated robot's climbing limits, found by sweeping purpose-built terrains.

    python benchmarks/sim_limits.py
    python benchmarks/sim_limits.py --jumps [--timestep 0.004]

Prints the steepest slope the robot climbs and descends under the label rules, the steepest
slope it can stand on nose-down without sliding, and the highest step it climbs (every cell of
the approach traversable). Compare with the Hunter SE spec sheet: 30 deg, 50 mm, unloaded.

``--jumps`` drives every cell within 1 m of a one-cell jump 0.2-2 m high, climbing it,
driving off it and along it, and counts the labels that change from one height to the next:
above the robot's height nothing more of it meets the wall, which bounds how far a student's
encoding may clip a jump (``MultiTCNNConfig.grad_clip_m``).
"""

from __future__ import annotations

import argparse
import dataclasses
import math

import numpy as np

from mtrmap.hardware import machine_summary
from mtrmap.labels import label_of
from mtrmap.sim.config import SimConfig
from mtrmap.sim.rollout import Rollout
from mtrmap.terrain import probes as probe_terrains

CFG = SimConfig()


def configure(settle_s: float, timestep_s: float | None = None) -> None:
    global CFG
    CFG = dataclasses.replace(
        CFG, protocol=dataclasses.replace(CFG.protocol, settle_time_s=settle_s)
    )
    if timestep_s:
        CFG = dataclasses.replace(
            CFG, physics=dataclasses.replace(CFG.physics, timestep_s=timestep_s)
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


JUMPS_M = (0.2, 0.3, 0.4, 0.5, 0.6, 0.8, 1.0, 1.5, 2.0)
JUMP_HEADINGS = {"climbing": 0, "driving off": 4, "along": 2}  # the step rises toward 0 deg


def jump_labels(height: float) -> dict[str, np.ndarray]:
    """Labels of the 51 cells from 1 m before to 1 m past a one-cell jump of ``height`` (the
    edge at the centre cell), per way of meeting it (:data:`JUMP_HEADINGS`)."""
    emap = probe_terrains.step(height, offset_m=0.0)
    rollout = Rollout(emap, CFG)
    row, col = probe_terrains.centre_cell(emap)
    out = {}
    for name, k in JUMP_HEADINGS.items():
        poses = [emap.cell_to_world(row, c) for c in range(col - 25, col + 26)]
        out[name] = np.array([label_of(rollout.run(x, y, k * math.pi / 4)) for x, y in poses])
    return out


def print_jumps() -> None:
    """Per jump height: traversable cells per way of meeting it, and how many of the 153
    labels differ from the next lower height's."""
    previous = None
    for h in JUMPS_M:
        labels = jump_labels(h)
        counts = ", ".join(f"{n} {int(v.sum())}/51" for n, v in labels.items())
        changed = "" if previous is None else (
            f"; {sum(int((labels[n] != previous[n]).sum()) for n in labels)} of "
            f"{3 * 51} labels differ from the lower jump's"
        )  # fmt: skip
        print(f"  {h:3.1f} m jump: traversable {counts}{changed}", flush=True)
        previous = labels
    print(
        f"timestep {1000 * CFG.physics.timestep_s:.0f} ms; the robot is "
        f"{CFG.robot.height_m:.2f} m tall"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument(
        "--settle",
        type=float,
        default=SimConfig().protocol.settle_time_s,
        help="settle time in seconds (default: the protocol's)",
    )
    parser.add_argument("--no-steps", action="store_true", help="skip the step sweep")
    parser.add_argument("--jumps", action="store_true", help="only the one-cell jump sweep")
    parser.add_argument("--timestep", type=float, help="integration step in seconds")
    args = parser.parse_args()
    configure(args.settle, args.timestep)
    if args.jumps:
        print_jumps()
        print(f"machine: {machine_summary()}")
        return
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
