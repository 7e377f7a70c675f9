"""A robot file drawn: top and side views with wheels, chassis, footprint and clearance
(``mtrmap robot show``), and the figures derived from it."""

from __future__ import annotations

import math

import matplotlib.pyplot as plt
from matplotlib.patches import Rectangle

from mtrmap.drives import drive_of
from mtrmap.robot import (
    PRESET_TOKEN_PATCH,
    RobotSpec,
    SteeringSpec,
    receptive_field_for,
    sweep_reach,
    teacher_patch_for,
    uni_patch_extent,
)
from mtrmap.viz import save_figure


def derived_figures(robot: RobotSpec, steering: SteeringSpec, drive: str, res: float) -> dict:
    """What the rest of mtrmap derives from the robot (metres, degrees, cells at ``res``)."""
    u0, u1, v0, v1 = uni_patch_extent(robot, res)
    sweep = max(u1 - u0, v1 - v0)
    out = {
        "footprint_m": [robot.length_m, robot.width_m],
        "wheelbase_m": robot.wheelbase_m,
        "track_m": robot.track_m,
        "ground_clearance_m": robot.ground_clearance_m,
        "wheel_diameter_m": 2 * robot.wheel_radius_m,
        "body_mass_kg": round(robot.body_mass_kg, 3),
        "drive": drive,
        "wheels": len(robot.wheels),
        "sweep_cells": math.ceil(sweep / res),
        # the teacher patch the pipeline gives it (the presets' 5 x 5 token patches)
        "teacher_patch_cells": teacher_patch_for(robot, res, PRESET_TOKEN_PATCH),
        "student_field_cells_needed": receptive_field_for(robot, res),
        "sweep_reach_m": round(sweep_reach(robot, res), 3),
    }
    if drive_of(drive).steered:
        out["max_steer_deg"] = steering.max_steer_deg
        out["centre_turning_radius_m"] = round(steering.centre_turning_radius_m(robot), 3)
    return out


def draw_robot(robot: RobotSpec, steering: SteeringSpec, drive: str, out) -> None:
    """Top view (x forward, y left) and side view (x forward, z up, ground at 0) of ``robot``,
    to ``out``."""
    fig, (top, side) = plt.subplots(1, 2, figsize=(10, 4.2), dpi=110)
    half_l, half_w, r = robot.length_m / 2, robot.width_m / 2, robot.wheel_radius_m
    axles = sorted({robot.axle_x_m(n) for n in robot.wheels}, reverse=True)
    top.add_patch(Rectangle((-half_l, -half_w), robot.length_m, robot.width_m, fill=False,
                            ls="--", ec="tab:gray", label="footprint"))  # fmt: skip
    cw = robot.chassis_width_m
    top.add_patch(Rectangle((-half_l, -cw / 2), robot.length_m, cw, fc="tab:blue", alpha=0.25,
                            label="chassis"))  # fmt: skip
    for x in axles:
        for y in (robot.track_m / 2, -robot.track_m / 2):
            top.add_patch(Rectangle((x - r, y - robot.wheel_width_m / 2), 2 * r,
                                    robot.wheel_width_m, fc="black"))  # fmt: skip
    top.plot([robot.com_offset_x_m], [0], "r+", ms=12, label="centre of mass")
    top.set(xlim=(-half_l - 0.2, half_l + 0.2), ylim=(-half_w - 0.2, half_w + 0.2), aspect="equal",
            xlabel="x (m, forward)", ylabel="y (m, left)", title="top")  # fmt: skip
    top.legend(fontsize="x-small", loc="upper right")
    clearance, height = robot.ground_clearance_m, robot.chassis_height_m
    side.add_patch(Rectangle((-half_l, clearance), robot.length_m, height - clearance,
                             fc="tab:blue", alpha=0.25))  # fmt: skip
    for x in axles:
        side.add_patch(plt.Circle((x, r), r, fc="black"))
    side.axhline(0, color="tab:brown")
    side.annotate("", (0, clearance), (0, 0), arrowprops={"arrowstyle": "<->", "color": "tab:red"})
    side.text(0.02, clearance / 2, f"clearance {100 * clearance:.1f} cm", fontsize="small",
              color="tab:red")  # fmt: skip
    side.plot([robot.com_offset_x_m], [robot.com_height_m], "r+", ms=12)
    side.set(xlim=(-half_l - 0.2, half_l + 0.2), ylim=(-0.05, max(robot.height_m, height) + 0.15),
             aspect="equal", xlabel="x (m, forward)", ylabel="z (m, up)", title="side")  # fmt: skip
    turn = ""
    if drive_of(drive).steered:
        turn = f", turns on {steering.centre_turning_radius_m(robot):.2f} m"
    fig.suptitle(f"{robot.name}: {robot.length_m:.2f} x {robot.width_m:.2f} m, {robot.mass_kg:g} "
                 f"kg, {len(robot.wheels)} wheels, {drive}{turn}", fontsize="medium")  # fmt: skip
    fig.tight_layout()
    save_figure(fig, out)
