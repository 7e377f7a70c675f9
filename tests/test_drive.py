"""Driving in the simulation (issue 11): steering, the path follower, ``mtrmap drive``, and the
labelling scene left exactly as it was."""

import dataclasses
import json
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from mtrmap.cli import main
from mtrmap.errors import MtrmapError
from mtrmap.grid import ElevationMap
from mtrmap.io import save_elevation
from mtrmap.labels import label_of
from mtrmap.robot import HUNTER_SE_STEERING, RobotSpec, SteeringSpec
from mtrmap.sim.config import PhysicsConfig, SimConfig
from mtrmap.sim.drive import DriveConfig, drive_path, read_path_csv
from mtrmap.sim.mujoco_scene import HeightField, TerrainScene, scene_xml
from mtrmap.sim.rollout import OUTCOME_FIELDS, RawOutcome, Rollout
from mtrmap.terrain import probes as pt

ROBOT = RobotSpec()
STEERING = HUNTER_SE_STEERING
# Recorded from the code before steering existed (commit 0fe86d5): the raw outcomes of
# rollouts on probe terrains (MuJoCo 4.1.0 reproduces them exactly) and the compiled scene.
DATA = Path(__file__).parent / "data"
BASELINE = json.loads((DATA / "labelling_scene_baseline.json").read_text())
MODEL_BASELINE = json.loads((DATA / "labelling_scene_model.json").read_text())
PROBES = {
    "flat": pt.flat,
    "slope30_up": lambda: pt.slope(30.0),
    "slope30_down": lambda: pt.slope(30.0),
    "wall": lambda: pt.wall(math.pi / 2, 0.5),
    "step05": lambda: pt.step(0.05, offset_m=-0.1),
    "narrow_across": lambda: pt.narrow_path(17, 0.3, 0.0),
}


def flat(cols: int = 250, rows: int = 250, origin=(-5.0, -5.0)) -> ElevationMap:
    return ElevationMap.from_array(np.zeros((rows, cols), np.float32), 0.04, origin)


def along_x(heights_of_x, cols: int = 250, rows: int = 100) -> ElevationMap:
    """A map whose height depends on x only (x from 0, y centred on 0)."""
    x = (np.arange(cols) + 0.5) * 0.04
    h = np.tile(heights_of_x(x), (rows, 1)).astype(np.float32)
    return ElevationMap.from_array(h, 0.04, (0.0, -rows * 0.04 / 2))


def line(x0: float, x1: float, y: float = 0.0) -> np.ndarray:
    n = int(round((x1 - x0) / 0.05)) + 1
    return np.c_[np.linspace(x0, x1, n), np.full(n, y), np.zeros(n)]


def fitted_radius(xy: np.ndarray) -> float:
    """Radius of the least-squares circle through (N, 2) points."""
    x, y = xy.T
    a = np.c_[2 * x, 2 * y, np.ones_like(x)]
    cx, cy, c = np.linalg.lstsq(a, x**2 + y**2, rcond=None)[0]
    return math.sqrt(c + cx**2 + cy**2)


# --- the labelling scene is unchanged --------------------------------------------------------

# The compiled model's physical content: what the physics reads. Names, sizes, masses,
# inertias, frames, contact and actuator parameters, and the options of the solver.
MODEL_FIELDS = (
    "body_mass",
    "body_inertia",
    "body_pos",
    "body_quat",
    "body_ipos",
    "body_iquat",
    "body_parentid",
    "geom_type",
    "geom_size",
    "geom_pos",
    "geom_quat",
    "geom_bodyid",
    "geom_friction",
    "geom_solref",
    "geom_solimp",
    "geom_margin",
    "geom_gap",
    "geom_condim",
    "geom_contype",
    "geom_conaffinity",
    "geom_priority",
    "jnt_type",
    "jnt_axis",
    "jnt_pos",
    "jnt_range",
    "jnt_limited",
    "dof_damping",
    "dof_armature",
    "dof_frictionloss",
    "actuator_trntype",
    "actuator_trnid",
    "actuator_gainprm",
    "actuator_biasprm",
    "actuator_ctrlrange",
    "actuator_forcerange",
    "actuator_gear",
    "hfield_size",
    "hfield_nrow",
    "hfield_ncol",
)
OPTION_FIELDS = (
    "timestep",
    "gravity",
    "integrator",
    "cone",
    "jacobian",
    "solver",
    "iterations",
    "tolerance",
    "noslip_iterations",
    "impratio",
    "o_margin",
)


def model_content(model) -> dict:
    """{field: value as JSON data} of a compiled MjModel's physical content."""
    out = {f: np.asarray(getattr(model, f)).tolist() for f in MODEL_FIELDS}
    out.update({f"opt.{f}": np.asarray(getattr(model.opt, f)).tolist() for f in OPTION_FIELDS})
    out["names"] = model.names.decode().split("\x00")
    return out


def differences(got: dict, want: dict) -> list[str]:
    """The fields of two :func:`model_content` records that differ (floats to 1e-12)."""
    out = []
    for name in sorted(set(got) | set(want)):
        a, b = got.get(name), want.get(name)
        if a is None or b is None or np.shape(a) != np.shape(b):
            out.append(f"{name}: {a!r} != {b!r}")
        elif name != "names" and not np.allclose(a, b, rtol=1e-12, atol=0):
            out.append(f"{name}: {a} != {b}")
        elif name == "names" and a != b:
            out.append(f"names: {a} != {b}")
    return out


def test_labelling_scene_compiles_to_the_same_physics_as_before_steering():
    """The scene's compiled content, field by field, is the one recorded from the code before
    steering existed (its MJCF text was then byte-identical to commit 0fe86d5's): a change
    that does not touch the physics (attribute order, a comment) passes, and one that does
    names the field. No steering joint or actuator is in it."""
    emap, cfg = pt.flat(), SimConfig()
    fine = HeightField.from_map(emap)
    cases = {
        "flat": scene_xml(cfg.robot, cfg.physics, fine, None),
        "flat_pool3": scene_xml(
            cfg.robot, PhysicsConfig(chassis_pool=3), fine, HeightField.from_map(emap, 3)
        ),
    }
    for name, xml in cases.items():
        got = model_content(mujoco.MjModel.from_xml_string(xml))
        assert differences(got, MODEL_BASELINE[name]) == [], name
    names = TerrainScene(emap, ROBOT, cfg.physics).model.names.decode()
    assert "steer" not in cases["flat"] and "steer" not in names
    finer = scene_xml(cfg.robot, PhysicsConfig(timestep_s=0.002), fine, None)
    changed = differences(
        model_content(mujoco.MjModel.from_xml_string(finer)), MODEL_BASELINE["flat"]
    )
    assert [c.split(":")[0] for c in changed] == ["opt.timestep"]  # a real change is named


def test_labelling_rollouts_keep_their_labels():
    """The probe rollouts' labels, under any MuJoCo the package allows: each case has a wide
    physical margin (flat ground and a 5 cm step pass in 0.32-0.40 s of the 0.8 s allowed; a
    30 deg climb, a wall and a path across a 0.3 m ridge never pass), and the raw outcomes of
    MuJoCo 4.1.0 and 4.2.0 differ by at most 2 cm of settle displacement and 0.13 rad of pitch
    on them (the ridge, where the robot tips off the path either way)."""
    for case in BASELINE["rollouts"]:
        got = _probe_rollout(case)
        assert label_of(got) == label_of(RawOutcome(**case["outcome"])), case["terrain"]


@pytest.mark.skipif(
    mujoco.__version__ != BASELINE["mujoco"],
    reason=f"the raw outcomes are pinned for MuJoCo {BASELINE['mujoco']} (constraints.txt); "
    f"this is {mujoco.__version__}",
)
def test_labelling_rollouts_give_the_same_raw_outcomes_as_before_steering():
    """With the pinned MuJoCo the raw outcomes are those recorded before steering existed, to
    rel 1e-6. Measured across CPUs they agree to the last digit (recorded on an AMX Xeon,
    reproduced exactly on an AVX2 EPYC and an AVX-512 BF16 EPYC: MuJoCo's library has no
    CPU dispatch of its own; docs/bench/label_agreement.txt). Across MuJoCo releases they do
    not (4.2.0 moves the flat settle by 6e-5 m), hence the pin."""
    for case in BASELINE["rollouts"]:
        got = _probe_rollout(case).as_dict()
        want = case["outcome"]
        assert set(got) == set(OUTCOME_FIELDS) == set(want)
        for name, value in want.items():
            if isinstance(value, float):
                assert got[name] == pytest.approx(value, rel=1e-6, abs=1e-9, nan_ok=True), (
                    case,
                    name,
                )
            else:
                assert got[name] == value, (case, name)


def _probe_rollout(case: dict) -> RawOutcome:
    emap = PROBES[case["terrain"]]()
    x, y = emap.cell_to_world(*pt.centre_cell(emap))
    return Rollout(emap, SimConfig()).run(float(x), float(y), case["heading_rad"])


# --- steering ------------------------------------------------------------------------------


def test_steering_spec_agrees_with_the_wheelbase_and_refuses_one_that_does_not():
    STEERING.check(ROBOT)
    assert ROBOT.wheelbase_m / math.tan(STEERING.max_steer_rad) == pytest.approx(
        STEERING.min_turning_radius_m, rel=0.01
    )
    with pytest.raises(MtrmapError, match="turns on"):
        SteeringSpec(max_steer_deg=30.0).check(ROBOT)
    with pytest.raises(MtrmapError, match="max_steer_deg"):
        SteeringSpec(max_steer_deg=0.0)


@pytest.mark.parametrize("sign", [1, -1])
def test_ackermann_wheels_turn_about_one_point_on_the_rear_axle_line(sign):
    steer = sign * STEERING.max_steer_rad
    left, right = STEERING.wheel_angles(steer, ROBOT)
    inner, outer = (left, right) if sign > 0 else (right, left)
    assert abs(inner) > abs(steer) > abs(outer) > 0
    # each wheel's axle line meets the rear-axle line (x = -L/2) at the same lateral offset
    centre_y = [
        y + ROBOT.wheelbase_m / math.tan(a)
        for y, a in ((ROBOT.track_m / 2, left), (-ROBOT.track_m / 2, right))
    ]
    assert centre_y[0] == pytest.approx(centre_y[1])
    assert centre_y[0] == pytest.approx(sign * STEERING.min_turning_radius_m, rel=0.01)
    assert STEERING.wheel_angles(5 * steer, ROBOT) == (left, right)  # clipped at the limit


@pytest.mark.parametrize("sign", [1, -1])
def test_full_lock_turns_the_simulated_robot_on_the_spec_radius(sign):
    scene = TerrainScene(flat(), ROBOT, PhysicsConfig(), STEERING)
    m, d = scene.model, scene.data
    d.qpos[:3] = (0.0, 0.0, ROBOT.wheel_radius_m + 0.005)
    mujoco.mj_forward(m, d)
    centre = []
    for i in range(int(10.0 / 0.016)):
        scene.drive_command(0.5, sign * 1.0, 0.016)  # beyond the limit: clipped
        mujoco.mj_step(m, d, nstep=2)
        if i * 0.016 > 2.0:
            centre.append(d.xpos[scene.base_body][:2].copy())
    rear_axle = math.sqrt(fitted_radius(np.array(centre)) ** 2 - (ROBOT.wheelbase_m / 2) ** 2)
    assert rear_axle == pytest.approx(STEERING.min_turning_radius_m, rel=0.03)
    assert float(np.linalg.norm(d.qvel[:2])) == pytest.approx(0.5, rel=0.05)


# --- the follower --------------------------------------------------------------------------


def test_a_straight_path_on_flat_ground_is_driven_to_the_goal():
    result = drive_path(flat(), line(-3.0, 3.0), DriveConfig(), ROBOT, STEERING)
    assert result.success and result.reason == "reached the goal", result.reason
    assert result.goal_distance_m < 0.1
    assert result.max_offset_m < 0.01
    assert result.distance_m == pytest.approx(6.0, abs=0.1)
    assert 12.0 <= result.time_s < 15.0  # 6 m at 0.5 m/s, slowing over the last 0.5 m
    assert max(result.max_roll_deg, result.max_pitch_deg) < 1.0


def test_an_arc_at_the_minimum_turning_radius_is_followed():
    radius = STEERING.centre_turning_radius_m(ROBOT)  # the centre's path at full lock
    theta = np.linspace(0.0, math.pi, 100)
    arc = np.c_[radius * np.sin(theta), radius * (1 - np.cos(theta)), theta]
    result = drive_path(flat(), arc, DriveConfig(), ROBOT, STEERING)
    assert result.success, result.reason
    assert result.max_offset_m < 0.06  # measured: 3.7 cm
    turning = result.track[result.track[:, 0] > 1.0, 1:3]
    assert fitted_radius(turning) == pytest.approx(radius, rel=0.03)


def test_a_closed_loop_is_driven_all_the_way_round():
    theta = np.linspace(0.0, 2 * math.pi, 200)
    loop = np.c_[2.0 * np.sin(theta), 2.0 * (1 - np.cos(theta)) - 2.0, theta]  # ends at its start
    result = drive_path(flat(), loop, DriveConfig(), ROBOT, STEERING)
    assert result.success, result.reason
    assert result.distance_m == pytest.approx(4 * math.pi, rel=0.02)


def test_unknown_cells_on_the_way_are_driven_over_and_counted():
    emap = flat()
    heights = emap.heights.copy()
    heights[:, 125:135] = np.nan  # a 0.4 m stripe across the path at x = 0 .. 0.4 m
    result = drive_path(
        emap.replace(heights=heights), line(-3.0, 2.0), DriveConfig(), ROBOT, STEERING
    )
    assert result.success, result.reason
    assert result.unknown_distance_m == pytest.approx(0.4, abs=0.06)


def test_the_goal_heading_is_checked_when_given():
    emap, path = flat(), line(-2.0, 1.0)
    assert drive_path(emap, path, DriveConfig(), ROBOT, STEERING, goal_yaw_rad=0.2).success
    missed = drive_path(emap, path, DriveConfig(), ROBOT, STEERING, goal_yaw_rad=math.pi / 2)
    assert not missed.success and "heading 90° off" in missed.reason


@pytest.mark.parametrize(
    "terrain, path, failure",
    [
        # 35 deg: beyond what the rear wheels can climb (30 deg is climbed at 0.5 m/s)
        (lambda x: np.clip((x - 3.0) * math.tan(math.radians(35)), 0, None), (1.0, 7.0), "stalled"),
        (lambda x: 0.5 * ((x >= 3.0) & (x < 3.2)), (1.0, 5.0), "stalled"),  # a 0.5 m wall
        (lambda x: np.where(x < 4.0, 1.0, 0.0), (1.5, 6.5), "tipped over: pitch"),  # 1 m cliff
    ],
    ids=["ramp_35deg", "wall_0.5m", "cliff_1m"],
)
def test_a_path_the_robot_cannot_drive_fails_with_the_physical_reason(terrain, path, failure):
    result = drive_path(along_x(terrain), line(*path), DriveConfig(), ROBOT, STEERING)
    assert not result.success
    assert result.reason.startswith(failure), result.reason
    assert result.goal_distance_m > 1.0


def test_a_hairpin_the_robot_cannot_turn_is_left_as_such_with_its_offset():
    """A 0.5 m radius U-turn for a robot that turns no tighter than 1.4 m: it strays wide and
    the drive ends "left the path" at the 1 m limit, its progress where it left, not the
    whole path's length (the projection once ran along the path to its end)."""
    turn = np.linspace(0, math.pi, 40)
    out = np.c_[np.linspace(-4, 1, 100), np.full(100, -0.5), np.zeros(100)]
    bend = np.c_[1 + 0.5 * np.sin(turn), -0.5 * np.cos(turn), turn]
    back = np.c_[np.linspace(1, -4, 100), np.full(100, 0.5), np.full(100, math.pi)]
    path = np.concatenate([out, bend[1:], back[1:]])
    result = drive_path(flat(300, 300, (-6.0, -6.0)), path, DriveConfig(), ROBOT, STEERING)
    assert not result.success and result.reason.startswith("left the path at"), result.reason
    assert "1.00 m from it (limit 1 m)" in result.reason
    assert result.progress_m < 5.0 + math.pi * 0.5 + 0.5 < result.path_length_m
    assert result.track[:, 6].max() == pytest.approx(result.progress_m, abs=0.05)


def test_progress_stays_where_a_robot_far_from_its_path_stands():
    """Standing 8 m off an L-shaped path, beside its far leg, a robot's projection must not
    walk along it: each window's far end is nearer, and an unbounded projection went round the
    corner to the point abreast of the robot (13 m along)."""
    from mtrmap.follower import PathTrack

    up = np.c_[np.zeros(50), np.linspace(0, 5, 50)]
    east = np.c_[np.linspace(0, 10, 100), np.full(100, 5.0)]
    robot = np.array([8.0, 6.0])
    bounded = PathTrack(np.vstack([up, east[1:]]), extend_m=0.5)
    free = PathTrack(np.vstack([up, east[1:]]), extend_m=0.5)
    for _ in range(200):
        s, offset = bounded.project(robot)
        s_free, _ = free.project(robot, bounded=False)
    assert s == pytest.approx(1.5, abs=0.2)  # the first projection's: its window's end
    assert abs(offset) == pytest.approx(math.hypot(8.0, 6.0 - s), abs=0.01)
    assert s_free == pytest.approx(13.0, abs=0.11)  # what it did before: never driven


def test_a_path_that_leaves_the_map_fails_instead_of_crashing():
    result = drive_path(flat(150, 100, (0.0, -2.0)), line(1.0, 8.0), DriveConfig(), ROBOT, STEERING)
    assert not result.success and result.reason.startswith("left the map"), result.reason


def test_a_start_off_the_map_or_on_unknown_terrain_is_refused():
    emap = flat()
    with pytest.raises(MtrmapError, match="off the map"):
        drive_path(emap, line(-5.5, 0.0), DriveConfig(), ROBOT, STEERING)
    heights = emap.heights.copy()
    heights[120:130, 120:130] = np.nan  # under the robot at (0, 0)
    with pytest.raises(MtrmapError, match="unknown terrain"):
        drive_path(emap.replace(heights=heights), line(0.0, 2.0), DriveConfig(), ROBOT, STEERING)


def test_drive_config_is_validated():
    with pytest.raises(MtrmapError, match="speed_mps"):
        DriveConfig(speed_mps=0.0)
    with pytest.raises(MtrmapError, match="time_limit_s"):
        DriveConfig(time_limit_s=-1.0)
    assert DriveConfig(time_limit_s=None).time_limit_for(5.0) == pytest.approx(25.0)


# --- path files ----------------------------------------------------------------------------


def test_read_path_csv_reads_degrees_and_ignores_extra_columns(tmp_path):
    f = tmp_path / "p.csv"
    f.write_text("s, x, y, yaw_deg\n0, 1.0, 2.0, 90\n0.1, 1.0, 2.1, 90\n")
    assert read_path_csv(f) == pytest.approx(np.array([[1, 2, math.pi / 2], [1, 2.1, math.pi / 2]]))


@pytest.mark.parametrize(
    "text, message",
    [
        (None, "does not exist"),
        ("x,y\n1,2\n3,4\n", "lacks the column"),
        ("x,y,yaw_deg\n1,2,0\n", "at least 2"),
        ("x,y,yaw_deg\n1,2,0\n3,inf,0\n", "line 3: y must be a finite number"),
        ("x,y,yaw_deg\n1,2,0\n3,4,north\n", "line 3: yaw_deg"),
        ("", "lacks the column"),
    ],
    ids=["missing", "no_yaw", "one_row", "infinite", "not_a_number", "empty"],
)
def test_bad_path_files_are_refused_naming_the_problem(tmp_path, text, message):
    f = tmp_path / "p.csv"
    if text is not None:
        f.write_text(text)
    with pytest.raises(MtrmapError, match=message):
        read_path_csv(f)


# --- mtrmap drive ----------------------------------------------------------------------------


@pytest.fixture
def ramp_files(tmp_path):
    """A 12 m map, flat to x = 6 m and then a 35 deg ramp, and paths on it."""
    x = (np.arange(300) + 0.5) * 0.04
    h = np.tile(np.clip((x - 6.0) * math.tan(math.radians(35)), 0, None), (100, 1))
    save_elevation(ElevationMap.from_array(h.astype(np.float32), 0.04, (0, -2)), tmp_path / "m.npz")
    (tmp_path / "flat.csv").write_text(
        "x,y,yaw_deg\n" + "".join(f"{1 + 0.1 * i:.1f},0,0\n" for i in range(31))
    )
    (tmp_path / "up.csv").write_text(
        "x,y,yaw_deg\n" + "".join(f"{2 + 0.1 * i:.1f},0,0\n" for i in range(81))
    )
    return tmp_path


RESULT_KEYS = {
    "success",
    "reason",
    "final_x",
    "final_y",
    "final_yaw_deg",
    "time_s",
    "distance_m",
    "max_roll_deg",
    "max_pitch_deg",
}


def test_drive_cli_writes_the_result_and_the_plot(ramp_files):
    out, fig = ramp_files / "r.json", ramp_files / "r.png"
    args = ["drive", str(ramp_files / "m.npz"), "--path", str(ramp_files / "flat.csv")]
    assert main([*args, "--out", str(out), "--plot", str(fig), "--goal-yaw", "0"]) == 0
    result = json.loads(out.read_text())
    assert RESULT_KEYS <= set(result)
    assert result["success"] is True and result["reason"] == "reached the goal"
    assert result["final_x"] == pytest.approx(4.0, abs=0.1)
    assert result["config"]["speed_mps"] == 0.5
    assert len(result["track"]) > 100 and len(result["track"][0]) == len(result["track_columns"])
    assert fig.stat().st_size > 10_000


def test_drive_cli_exits_0_for_a_failed_drive_and_says_why(ramp_files):
    out = ramp_files / "r.json"
    args = ["drive", str(ramp_files / "m.npz"), "--path", str(ramp_files / "up.csv")]
    assert main([*args, "--out", str(out), "--speed", "0.4"]) == 0
    result = json.loads(out.read_text())
    assert result["success"] is False and result["reason"].startswith("stalled")
    assert result["config"]["speed_mps"] == 0.4


@pytest.mark.parametrize(
    "path_text", ["x,y\n1,0\n2,0\n", "x,y,yaw_deg\n1,0,0\n", "x,y,yaw_deg\n1,0,0\n2,nan,0\n"]
)
def test_drive_cli_exits_2_for_a_bad_path_and_writes_nothing(ramp_files, path_text, capsys):
    (ramp_files / "bad.csv").write_text(path_text)
    out = ramp_files / "r.json"
    args = ["drive", str(ramp_files / "m.npz"), "--path", str(ramp_files / "bad.csv")]
    assert main([*args, "--out", str(out)]) == 2
    assert not out.exists()
    assert capsys.readouterr().err.count("\n") == 1


@pytest.mark.parametrize("speed", ["0", "-0.5", "fast", "nan"])
def test_drive_cli_exits_2_for_a_bad_speed(ramp_files, speed):
    out = ramp_files / "r.json"
    args = ["drive", str(ramp_files / "m.npz"), "--path", str(ramp_files / "flat.csv")]
    with pytest.raises(SystemExit) as exit_info:
        main([*args, "--out", str(out), "--speed", speed])
    assert exit_info.value.code == 2 and not out.exists()


def test_drive_cli_exits_2_for_a_start_off_the_map(ramp_files):
    (ramp_files / "off.csv").write_text("x,y,yaw_deg\n-3,0,0\n1,0,0\n")
    out = ramp_files / "r.json"
    args = ["drive", str(ramp_files / "m.npz"), "--path", str(ramp_files / "off.csv")]
    assert main([*args, "--out", str(out)]) == 2
    assert not out.exists()


# --- skid-steer robots (issue 31) -------------------------------------------------------------

SKID = dataclasses.replace(RobotSpec(), name="hunter_skid", drive="skid")


def test_a_skid_robot_drives_every_wheel_and_has_no_steering():
    fine = HeightField.from_map(flat(60, 60, (-1.2, -1.2)))
    model = mujoco.MjModel.from_xml_string(scene_xml(SKID, PhysicsConfig(), fine, None))
    driven = {model.actuator(i).name for i in range(model.nu)}
    assert driven == {"front_left", "front_right", "rear_left", "rear_right"}
    car = mujoco.MjModel.from_xml_string(scene_xml(RobotSpec(), PhysicsConfig(), fine, None))
    assert {car.actuator(i).name for i in range(car.nu)} == {"rear_left", "rear_right"}
    scene = TerrainScene(flat(60, 60, (-1.2, -1.2)), SKID, PhysicsConfig(), HUNTER_SE_STEERING)
    assert scene.steering is None and scene.model.nu == 4  # the steering spec is ignored


def test_a_skid_robot_turns_on_the_spot_where_its_path_does():
    """2 m east, a quarter turn on the spot (rows at one place), 1.5 m north: it arrives, and it
    turned where it stood: while its heading was between 10 and 80 deg it was within 20 cm of
    the corner (it walks ~15 cm as it turns: its rear-heavy body slips more at the front; an
    arc of the planner's 1.75 m radius would stray 0.5 m from the corner)."""
    east = np.column_stack([np.linspace(-2, 0, 41), np.zeros(41), np.zeros(41)])
    turn = np.array([[0.0, 0.0, math.pi / 4], [0.0, 0.0, math.pi / 2]])
    north = np.column_stack([np.zeros(30), np.linspace(0.05, 1.5, 30), np.full(30, math.pi / 2)])
    result = drive_path(
        flat(), np.vstack([east, turn, north]), DriveConfig(), SKID, HUNTER_SE_STEERING
    )
    assert result.success, result.reason
    yaw = np.degrees(result.track[:, 3])
    turning = result.track[(yaw > 10) & (yaw < 80)]
    assert len(turning) > 5 and np.hypot(turning[:, 1], turning[:, 2]).max() < 0.2
    assert abs(result.final_yaw_deg - 90) < 10


def _spot_turn_rate(robot: RobotSpec, physics: PhysicsConfig) -> float:
    """Yaw rate (rad/s) over 1.5 s of turning on the spot asked for 1 rad/s, after a settle."""
    scene = TerrainScene(flat(60, 60, (-1.2, -1.2)), robot, physics)
    m, d = scene.model, scene.data
    d.qpos[2] = robot.wheel_radius_m + 0.005
    dt = m.opt.timestep
    yaws = []
    for step in range(int(round(2.0 / dt))):
        scene.drive_command(0.0, 0.0 if step * dt < 0.5 else 1.0, dt)
        mujoco.mj_step(m, d)
        if step * dt >= 0.5:
            yaws.append(math.atan2(d.xmat[scene.base_body][3], d.xmat[scene.base_body][0]))
    return float(np.unwrap(yaws)[-1] - np.unwrap(yaws)[0]) / (len(yaws) * dt)


def test_a_skid_robots_drive_turns_it_as_friction_does_where_bare_wheels_barely_turn_it():
    """MuJoCo stops a light wheel's slip by slowing the wheel, so the Scout Mini on bare wheels
    (the labelling physics) turns on the spot at a tenth of what Coulomb friction gives (54 %
    of u / b for its layout); a drive's geared wheels (armature) bring it near. The labelling
    scene's MJCF has no wheel armature, as when the shipped datasets were made."""
    from mtrmap.robots import HUNTER_SE_FILE, load_robot
    from mtrmap.sim.drive import drive_physics

    mini = load_robot(HUNTER_SE_FILE.parent / "scout_mini.yaml").robot
    asked = 1.0  # rad/s: each side at u = asked x track / 2, and u / b = asked
    bare, geared = (_spot_turn_rate(mini, p) for p in (PhysicsConfig(), drive_physics(mini)))
    assert bare < 0.15 * asked and geared > 0.3 * asked
    assert drive_physics(RobotSpec()) == PhysicsConfig()  # an Ackermann robot: as labelled
    fine = HeightField.from_map(flat(60, 60, (-1.2, -1.2)))
    assert "armature" not in scene_xml(mini, PhysicsConfig(), fine, None)
    assert 'armature="' in scene_xml(mini, drive_physics(mini), fine, None)


def test_drives_give_a_skid_robot_geared_wheels_unless_told_the_physics():
    """The follower's scene (mtrmap drive, navigate) has the drive physics' armature on a skid
    robot's wheels, ratio x mass / wheels x r^2, none on a car's; given physics is kept."""
    from mtrmap.robots import HUNTER_SE_FILE, load_robot
    from mtrmap.sim.drive import SKID_DRIVE_ARMATURE, Vehicle

    mini = load_robot(HUNTER_SE_FILE.parent / "scout_mini.yaml").robot
    ground = flat(60, 60, (-1.2, -1.2))

    def armature(robot, physics=None):
        model = Vehicle(
            ground, DriveConfig(), robot, HUNTER_SE_STEERING, physics
        )._drive.scene.model
        return model.dof_armature[[model.joint(w).dofadr[0] for w in robot.wheels]]

    expected = SKID_DRIVE_ARMATURE * mini.mass_kg / 4 * mini.wheel_radius_m**2
    assert armature(mini) == pytest.approx(np.full(4, expected))
    assert not armature(mini, PhysicsConfig()).any()
    assert not armature(RobotSpec()).any()  # an Ackermann robot drives as it was labelled


def test_a_car_is_refused_a_path_that_turns_on_the_spot():
    path = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, math.pi / 2], [0, 1.0, 1.6]])
    with pytest.raises(MtrmapError, match="turns on the spot at \\(0.00, 0.00\\).*ackermann"):
        drive_path(flat(), path, DriveConfig(), RobotSpec(), HUNTER_SE_STEERING)
