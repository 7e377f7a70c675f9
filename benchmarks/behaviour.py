"""The shipped (or any) model against the simulation on purpose-built scenes, heading by heading.

    python benchmarks/behaviour.py [--model STUDENT] [--teacher TEACHER] [--json OUT]
    python benchmarks/behaviour.py --raised-paths [...]

Every scene's centre cell is driven in MuJoCo in all 8 headings (the labels the model was
trained to reproduce) and classified by the student (one MTrMap of the scene) and the teacher
(8 uni-directional patches). Scenes: flat ground, walls, slopes around the climb limit, steps,
and raised paths from 0.68 m (1 cm spare each side of the wheels) to 1.0 m wide, along x and
along the diagonal. Prints P(traversable) and the simulated label per heading, and how many of
the scene-headings each model gets right. ``--raised-paths`` drives the raised paths instead,
0.68-1.0 m wide and 0.3, 0.6 and 1.0 m high, along x and the diagonal (24 scenes).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from mtrmap.config import from_dict
from mtrmap.data.patches import uni_patches
from mtrmap.grid import HEADINGS_RAD, NUM_DIRECTIONS
from mtrmap.hardware import machine_summary
from mtrmap.labels import LabelThresholds
from mtrmap.mapping.mtrmapper import MTrMapper
from mtrmap.models.checkpoint import read_meta
from mtrmap.models.registry import load_model
from mtrmap.models.unitrat import predict_traversable
from mtrmap.pretrained import pretrained_student, pretrained_teacher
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
    return predict_traversable(teacher, patches, "cpu", NUM_DIRECTIONS)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--model", help="student checkpoint (default: the shipped one)")
    parser.add_argument("--teacher", help="teacher checkpoint (default: the shipped one)")
    parser.add_argument("--json", help="also write the table here")
    parser.add_argument(
        "--raised-paths", action="store_true", help="the raised paths up to 1 m high instead"
    )
    args = parser.parse_args()
    student_path = Path(args.model) if args.model else pretrained_student()
    teacher_path = Path(args.teacher) if args.teacher else pretrained_teacher()
    robot = from_dict(RobotSpec, read_meta(student_path)["robot"], where="student robot")
    mapper = MTrMapper.from_checkpoint(student_path, precision="fp32")
    teacher = load_model(teacher_path)
    sim_cfg, rows, right = SimConfig(robot=robot), [], {"student": 0, "teacher": 0}
    scenes = raised_path_scenes() if args.raised_paths else behaviour_scenes()
    for name, emap in scenes.items():
        x, y = emap.cell_to_world(*probe_terrains.centre_cell(emap))
        poses = [(x, y, math.degrees(h)) for h in HEADINGS_RAD]
        sim = np.array([lab for _, lab in simulate_poses(emap, poses, sim_cfg, LabelThresholds())])
        student = mapper(emap).trav[(slice(None), *probe_terrains.centre_cell(emap))]
        teach = teacher_probabilities(teacher, emap, robot)
        right["student"] += int(((student > 0.5) == (sim == 1)).sum())
        right["teacher"] += int(((teach > 0.5) == (sim == 1)).sum())
        rows.append(
            {"scene": name, "sim": sim.tolist(), "student": student.round(2).tolist(),
             "teacher": teach.round(2).tolist()}
        )  # fmt: skip
        print(f"{name:36s} sim     {' '.join(f'{v:4d}' for v in sim)}")
        print(f"{'':36s} student {' '.join(f'{v:4.2f}' for v in student)}")
        print(f"{'':36s} teacher {' '.join(f'{v:4.2f}' for v in teach)}")
    total = len(rows) * NUM_DIRECTIONS
    print(
        f"right (P > 0.5 vs simulated label) on {total} scene-headings: student "
        f"{right['student']}, teacher {right['teacher']}  ({student_path}, {teacher_path})"
    )
    print(f"machine: {machine_summary()}")
    if args.json:
        Path(args.json).write_text(json.dumps({"rows": rows, "right": right, "total": total}))


if __name__ == "__main__":
    main()
