"""The model against the simulation on purpose-built scenes, heading by heading
(``mtrmap behaviour``).

Every scene's centre cell is driven in MuJoCo in all 8 headings (the labels the model was
trained to reproduce) and classified by the student (one MTrMap of the scene) and, where one
is given, the teacher (8 uni-directional patches). Scenes: flat ground, walls, slopes around
the climb limit, steps, and raised paths from 0.68 m (1 cm spare each side of the wheels) to
1.0 m wide, along x and along the diagonal; or (``raised``) the raised paths 0.68-1.0 m wide and
0.3, 0.6 and 1.0 m high. A user who retrains for another robot runs it on the new model.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from mtrmap.config import from_dict
from mtrmap.data.patches import uni_patches
from mtrmap.grid import HEADINGS_RAD, NUM_DIRECTIONS
from mtrmap.labels import LabelThresholds
from mtrmap.mapping.mtrmapper import MTrMapper
from mtrmap.models.checkpoint import read_meta
from mtrmap.robot import RobotSpec
from mtrmap.sim.config import SimConfig
from mtrmap.sim.poses import simulate_poses
from mtrmap.terrain import probes as probe_terrains


def behaviour_scenes() -> dict:
    """name -> ElevationMap whose centre cell is the case."""
    out = {"flat": probe_terrains.flat()}
    for deg in (0, 45):
        out[f"wall 0.5 m, facing {deg} deg"] = probe_terrains.wall(math.radians(deg), 0.5)
    for angle in (20, 32, 38):
        for deg in (0, 45):
            out[f"slope {angle} deg rising {deg} deg"] = probe_terrains.slope(
                angle, math.radians(deg)
            )
    for height in (0.05, 0.2, 0.35):
        out[f"step {100 * height:.0f} cm up toward 0 deg"] = probe_terrains.step(height, 0.0)
    for cells in (17, 19, 21, 25):
        for deg in (0, 45):
            emap = probe_terrains.narrow_path(cells, 0.3, math.radians(deg))
            out[f"path {cells * probe_terrains.RES:.2f} m along {deg} deg"] = emap
    return out


def raised_path_scenes() -> dict:
    """name -> ElevationMap: raised paths 0.68-1.0 m wide, 0.3-1.0 m high, along x and 45 deg
    (the simulation calls the centre cell traversable lengthwise only, or not at all)."""
    out = {}
    for height in (0.3, 0.6, 1.0):
        for cells in (17, 19, 21, 25):
            for deg in (0, 45):
                emap = probe_terrains.narrow_path(cells, height, math.radians(deg))
                name = f"path {cells * probe_terrains.RES:.2f} m, {height:.1f} m high, {deg} deg"
                out[name] = emap
    return out


def teacher_probabilities(teacher, emap, robot: RobotSpec) -> np.ndarray:
    """(8,) teacher P(traversable) of the centre cell."""
    x, y = emap.cell_to_world(
        *(np.full(NUM_DIRECTIONS, v) for v in probe_terrains.centre_cell(emap))
    )
    patches = uni_patches(
        emap, x, y, HEADINGS_RAD, teacher.cfg.patch_cells, robot.uni_patch_centre_u_m
    )
    from mtrmap.models.unitrat import predict_traversable

    return predict_traversable(teacher, patches, "cpu", NUM_DIRECTIONS)


def run_behaviour(student: Path, teacher: Path | None = None, raised: bool = False) -> dict:
    """{"rows": [{scene, sim (8 labels), student (8 P), teacher (8 P or absent)}], "right":
    {model: scene-headings where P > 0.5 matches the simulated label}, "total": scene-headings}."""
    robot = from_dict(RobotSpec, read_meta(student)["robot"], where="student robot")
    mapper = MTrMapper.from_checkpoint(student, precision="fp32")
    net = None
    if teacher is not None:
        from mtrmap.models.registry import load_model

        net = load_model(teacher)
    sim_cfg, rows = SimConfig(robot=robot), []
    right = {"student": 0, **({"teacher": 0} if net is not None else {})}
    for name, emap in (raised_path_scenes() if raised else behaviour_scenes()).items():
        x, y = emap.cell_to_world(*probe_terrains.centre_cell(emap))
        poses = [(x, y, math.degrees(h)) for h in HEADINGS_RAD]
        sim = np.array([lab for _, lab in simulate_poses(emap, poses, sim_cfg, LabelThresholds())])
        row = {"scene": name, "sim": sim.tolist()}
        row["student"] = mapper(emap).trav[(slice(None), *probe_terrains.centre_cell(emap))]
        if net is not None:
            row["teacher"] = teacher_probabilities(net, emap, robot)
        for model in right:
            right[model] += int(((row[model] > 0.5) == (sim == 1)).sum())
            row[model] = row[model].round(2).tolist()
        rows.append(row)
    return {"rows": rows, "right": right, "total": len(rows) * NUM_DIRECTIONS}


def print_table(result: dict) -> None:
    """The simulated labels and each model's P per scene and heading, and the counts."""
    for row in result["rows"]:
        print(f"{row['scene']:36s} sim     {' '.join(f'{v:4d}' for v in row['sim'])}")
        for model in result["right"]:
            print(f"{'':36s} {model:7s} {' '.join(f'{v:4.2f}' for v in row[model])}")
    counts = ", ".join(f"{m} {n}" for m, n in result["right"].items())
    print(f"right (P > 0.5 vs simulated label) on {result['total']} scene-headings: {counts}")
