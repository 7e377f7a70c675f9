"""Robot files and their import from a URDF (issue 31): the shipped Hunter SE file is the
simulation's robot exactly; a URDF's wheels, steering, chassis and masses become the file's
numbers; bad URDFs and bad files are refused by name, and nothing is written."""

from __future__ import annotations

import dataclasses
import json
import math
import re
import struct

import numpy as np
import pytest
import yaml

from mtrmap.cli import main
from mtrmap.config import to_dict
from mtrmap.errors import MtrmapError
from mtrmap.labels import LabelThresholds
from mtrmap.robot import HUNTER_SE_STEERING, RobotSpec
from mtrmap.robots import (
    HUNTER_SE_FILE,
    MotionSpec,
    RobotFile,
    label_overrides,
    load_robot,
    robot_for_model,
    robot_record,
    save_robot,
)
from mtrmap.robots.urdf import import_urdf


def test_the_shipped_hunter_se_file_is_the_simulations_robot_exactly():
    robot = load_robot(HUNTER_SE_FILE)
    assert robot.robot == RobotSpec() and robot.steering == HUNTER_SE_STEERING
    assert robot.drive == "ackermann"


def test_a_robot_file_saves_and_reloads_and_refuses_unknown_or_bad_fields(tmp_path):
    path = tmp_path / "robot.yaml"
    save_robot(RobotFile(), path)
    assert load_robot(path) == RobotFile()
    assert path.read_text().startswith("# An mtrmap robot file")
    path.write_text("robot:\n  wheel_radius: 0.2\n")
    with pytest.raises(MtrmapError, match="wheel_radius"):
        load_robot(path)
    path.write_text("robot:\n  mass_kg: -3\n")
    with pytest.raises(MtrmapError, match="mass_kg must be positive"):
        load_robot(path)
    path.write_text("drive: tracked\n")
    with pytest.raises(MtrmapError, match="drive must be one of"):
        load_robot(path)


# --- URDF import --------------------------------------------------------------------------------


def wheel(name: str, parent: str, x: float, y: float, z: float, radius=0.1375, width=0.15,
          mass=4.5, geometry: str | None = None) -> str:  # fmt: skip
    """A wheel link and its continuous joint (axis y), a cylinder rotated onto y by default."""
    geometry = geometry or f'<cylinder radius="{radius}" length="{width}"/>'
    return f"""
  <link name="{name}">
    <inertial><mass value="{mass}"/>
      <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin rpy="1.5708 0 0"/><geometry>{geometry}</geometry></collision>
  </link>
  <joint name="{name}_joint" type="continuous">
    <parent link="{parent}"/><child link="{name}"/><origin xyz="{x} {y} {z}"/><axis xyz="0 1 0"/>
  </joint>"""


def hunter_like(steering: bool = True, body_mass: float = 28.0, extra: str = "") -> str:
    """A URDF with the Hunter SE's geometry: root at the ground (base_footprint), the chassis
    box from 12 to 31 cm, wheels of radius 0.1375 m on a 0.55 m base and a 0.52 m track."""
    z = 0.1375
    parts = [wheel("rear_left", "base_link", -0.275, 0.26, 0.0),
             wheel("rear_right", "base_link", -0.275, -0.26, 0.0)]  # fmt: skip
    for side, y in (("left", 0.26), ("right", -0.26)):
        if steering:
            parts.append(f"""
  <link name="knuckle_{side}"/>
  <joint name="steer_{side}" type="revolute">
    <parent link="base_link"/><child link="knuckle_{side}"/><origin xyz="0.275 {y} 0"/>
    <axis xyz="0 0 1"/><limit lower="-0.384" upper="0.384" effort="30" velocity="2"/>
  </joint>""")
            parts.append(wheel(f"front_{side}", f"knuckle_{side}", 0, 0, 0, mass=2.5))
        else:
            parts.append(wheel(f"front_{side}", "base_link", 0.275, y, 0, mass=2.5))
    return f"""<?xml version="1.0"?>
<robot name="hunter_like">
  <link name="base_footprint"/>
  <joint name="base_joint" type="fixed">
    <parent link="base_footprint"/><child link="base_link"/><origin xyz="0 0 {z}"/>
  </joint>
  <link name="base_link">
    <inertial><origin xyz="-0.05 0 0.0625"/><mass value="{body_mass}"/>
      <inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 {0.215 - z}"/>
      <geometry><box size="0.82 0.64 0.19"/></geometry></collision>
  </link>{"".join(parts)}{extra}
</robot>
"""


def write(tmp_path, text: str, name: str = "robot.urdf"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_a_hunter_like_urdf_imports_to_the_hunter_se_s_numbers(tmp_path):
    robot = import_urdf(write(tmp_path, hunter_like()))
    r = robot.robot
    assert robot.drive == "ackermann" and r.name == "hunter_like"
    for field, value in (("wheelbase_m", 0.55), ("track_m", 0.52), ("wheel_radius_m", 0.1375),
                         ("wheel_width_m", 0.15), ("ground_clearance_m", 0.12),
                         ("chassis_height_m", 0.31), ("chassis_width_m", 0.64),
                         ("mass_kg", 42.0), ("rear_wheel_mass_kg", 4.5),
                         ("front_wheel_mass_kg", 2.5)):  # fmt: skip
        assert getattr(r, field) == pytest.approx(value, abs=1e-3), field
    assert r.length_m == pytest.approx(0.825, abs=1e-3)  # the wheels stick out 2.5 mm
    assert r.width_m == pytest.approx(0.67, abs=1e-3)  # track + one tyre width
    # centre of mass: the body's 5 cm behind the middle, 6.25 cm above the axles; wheels at 0
    assert r.com_offset_x_m == pytest.approx(28 * -0.05 / 42 + 2 * (4.5 - 2.5) * -0.275 / 42,
                                             abs=1e-3)  # fmt: skip
    assert r.com_height_m == pytest.approx(0.1375 + 28 * 0.0625 / 42, abs=1e-3)
    assert robot.steering.max_steer_deg == pytest.approx(22.0, abs=0.01)
    assert robot.steering.min_turning_radius_m == pytest.approx(0.55 / math.tan(0.384), abs=1e-3)
    assert "tyre_friction" in robot.source  # defaulted, and said so


def test_a_urdf_without_steering_joints_is_a_skid_steer(tmp_path):
    robot = import_urdf(write(tmp_path, hunter_like(steering=False)))
    assert robot.drive == "skid" and robot.robot.wheelbase_m == pytest.approx(0.55)
    robot.require_simulated()  # skid robots are simulated; castor robots not yet
    castors = dataclasses.replace(robot.robot, drive="differential")
    with pytest.raises(MtrmapError, match="differential drive"):
        castors.require_simulated()


def binary_stl(path, radius: float, width: float, n: int = 24) -> None:
    """A closed cylinder about z (radius, width along z) as a binary STL."""
    angles = np.linspace(0, 2 * np.pi, n, endpoint=False)
    ring = np.c_[radius * np.cos(angles), radius * np.sin(angles)]
    tris = []
    for i in range(n):
        a, b = ring[i], ring[(i + 1) % n]
        lo, hi = -width / 2, width / 2
        tris += [((*a, lo), (*b, lo), (*b, hi)), ((*a, lo), (*b, hi), (*a, hi)),
                 ((0, 0, lo), (*b, lo), (*a, lo)), ((0, 0, hi), (*a, hi), (*b, hi))]  # fmt: skip
    with open(path, "wb") as f:
        f.write(b"\0" * 80 + struct.pack("<I", len(tris)))
        for tri in tris:
            f.write(struct.pack("<12fH", 0, 0, 0, *np.ravel(tri), 0))


def test_mesh_wheels_are_measured_and_package_uris_resolved(tmp_path):
    meshes = tmp_path / "pkgs" / "my_robot" / "meshes"
    meshes.mkdir(parents=True)
    binary_stl(meshes / "wheel.stl", 0.165, 0.1)
    mesh = '<mesh filename="package://my_robot/meshes/wheel.stl"/>'
    text = hunter_like(steering=False).replace('<cylinder radius="0.1375" length="0.15"/>', mesh)
    path = write(tmp_path, text)
    with pytest.raises(MtrmapError, match="wheel.stl.*not found.*--package-path"):
        import_urdf(path)
    robot = import_urdf(path, (tmp_path / "pkgs",))
    assert robot.robot.wheel_radius_m == pytest.approx(0.165, abs=1e-3)
    assert robot.robot.wheel_width_m == pytest.approx(0.1, abs=1e-3)


def collada(path, radius: float, width: float, n: int = 24) -> None:
    """A cylinder's vertices about z as a COLLADA file in centimetres (<unit meter=0.01>)."""
    angles = np.linspace(0, 2 * np.pi, n, endpoint=False)
    ring = np.c_[radius * np.cos(angles), radius * np.sin(angles)] * 100
    points = [(*p, z) for p in ring for z in (-50 * width, 50 * width)]
    text = " ".join(f"{v:.4f}" for p in points for v in p)
    path.write_text(f"""<?xml version="1.0"?>
<COLLADA xmlns="http://www.collada.org/2005/11/COLLADASchema" version="1.4.1">
  <asset><unit meter="0.01" name="centimeter"/></asset>
  <library_geometries><geometry id="w"><mesh>
    <source id="w-pos">
      <float_array id="w-pos-array" count="{3 * len(points)}">{text}</float_array>
    </source>
    <vertices id="w-vtx"><input semantic="POSITION" source="#w-pos"/></vertices>
  </mesh></geometry></library_geometries>
</COLLADA>
""")


def test_collada_wheels_are_read_in_their_units(tmp_path):
    collada(tmp_path / "wheel.dae", 0.08, 0.06)
    text = hunter_like(steering=False).replace(
        '<cylinder radius="0.1375" length="0.15"/>', '<mesh filename="wheel.dae"/>'
    )
    robot = import_urdf(write(tmp_path, text))  # a relative mesh path: beside the URDF
    assert robot.robot.wheel_radius_m == pytest.approx(0.08, abs=1e-3)
    assert robot.robot.wheel_width_m == pytest.approx(0.06, abs=1e-3)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda t: t.replace('type="continuous"', 'type="fixed"'), "no wheels found"),
        (lambda t: t.replace('radius="0.1375"', 'radius="0"', 1), "rear_left_joint.*radius 0"),
        (lambda t: t.replace('<mass value="28.0"/>', '<mass value="0"/>'), "base_link.*mass 0"),
        (lambda t: t.replace("</robot>", "<bad"), "not valid XML"),
    ],
)
def test_a_bad_urdf_is_refused_by_name_and_nothing_is_written(tmp_path, capsys, edit, message):
    path = write(tmp_path, edit(hunter_like()))
    out = tmp_path / "robot.yaml"
    assert main(["robot", "import", str(path), "--out", str(out)]) == 2
    assert not out.exists()
    err = capsys.readouterr().err
    assert re.search(message, err), err


def test_robot_import_then_show_writes_the_file_and_draws_it(tmp_path, capsys):
    urdf, out, png = write(tmp_path, hunter_like()), tmp_path / "r.yaml", tmp_path / "r.png"
    assert main(["robot", "import", str(urdf), "--out", str(out)]) == 0
    assert load_robot(out).robot.wheelbase_m == pytest.approx(0.55)
    assert main(["robot", "show", str(out), "--png", str(png)]) == 0
    text = capsys.readouterr().out
    assert '"centre_turning_radius_m"' in text and png.stat().st_size > 10_000
    assert '"from": "none given: on top of the body"' in text and '"source": "imported' in text
    assert main(["robot", "show", str(HUNTER_SE_FILE)]) == 0


# --- six wheels ------------------------------------------------------------------------------


def six_wheeler(bogies: bool = True, axles=(0.45, 0.0, -0.45)) -> str:
    """A URDF of a six-wheeled rover: wheels of radius 0.13 m on a 0.9 m base and a 0.9 m
    track, its chassis box from 0.30 to 0.50 m. With ``bogies`` each side's front and middle
    wheels hang from a beam pivoted midway between them, its rear wheel from a rocker that
    carries the bogie (a rocker-bogie); an arm reaches 1 m ahead of the chassis."""
    front, middle, rear = axles
    parts = []
    for side, y in (("left", 0.45), ("right", -0.45)):
        if not bogies:
            names = (f"f_{side}", f"m_{side}", f"r_{side}")
            parts += [wheel(n, "base_link", x, y, 0.0, 0.13, 0.08, 3.0) for n, x in
                      zip(names, axles, strict=True)]  # fmt: skip
            continue
        pivot = (front + middle) / 2
        parts.append(f"""
  <link name="rocker_{side}"><collision><geometry><box size="0.6 0.02 0.02"/></geometry>
    </collision><inertial><mass value="2"/><inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0"
    ixz="0" iyz="0"/></inertial></link>
  <joint name="rocker_{side}" type="revolute"><parent link="base_link"/>
    <child link="rocker_{side}"/><origin xyz="0 {y} 0.1"/><axis xyz="0 1 0"/>
    <limit lower="-0.3" upper="0.3" effort="0" velocity="0"/></joint>
  <link name="bogie_{side}"><inertial><mass value="1"/><inertia ixx="0.1" iyy="0.1" izz="0.1"
    ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="bogie_{side}" type="revolute"><parent link="rocker_{side}"/>
    <child link="bogie_{side}"/><origin xyz="{pivot} 0 -0.1"/><axis xyz="0 1 0"/>
    <limit lower="-0.35" upper="0.35" effort="0" velocity="0"/></joint>""")
        parts += [
            wheel(f"f_{side}", f"bogie_{side}", front - pivot, 0, 0, 0.13, 0.08, 3.0),
            wheel(f"m_{side}", f"bogie_{side}", middle - pivot, 0, 0, 0.13, 0.08, 3.0),
            wheel(f"r_{side}", f"rocker_{side}", rear, 0, -0.1, 0.13, 0.08, 3.0),
        ]
    return f"""<?xml version="1.0"?>
<robot name="six">
  <link name="base_link">
    <inertial><origin xyz="0 0 0.27"/><mass value="30"/>
      <inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.27"/><geometry><box size="0.6 0.6 0.2"/></geometry></collision>
  </link>
  <link name="arm"><collision><origin xyz="0.8 0 0"/><geometry><box size="0.6 0.05 0.05"/>
    </geometry></collision></link>
  <joint name="arm" type="revolute"><parent link="base_link"/><child link="arm"/>
    <origin xyz="0.3 0 0.4"/><axis xyz="0 1 0"/><limit lower="0" upper="1" effort="0"
    velocity="0"/></joint>{"".join(parts)}
</robot>
"""


def test_a_six_wheeled_rocker_bogie_imports_as_three_axles_with_bogies(tmp_path):
    path = write(tmp_path, six_wheeler())
    leave_out = ("rocker_left", "rocker_right", "arm")
    robot = import_urdf(path, exclude_links=leave_out).robot
    assert robot.drive == "skid" and robot.wheels_per_side == 3 and robot.bogie
    assert len(robot.wheels) == 6 and robot.driven_wheels == robot.wheels
    assert robot.wheelbase_m == pytest.approx(0.9) and robot.track_m == pytest.approx(0.9)
    assert robot.ground_clearance_m == pytest.approx(0.30, abs=1e-3)  # the chassis box's floor
    assert robot.length_m == pytest.approx(0.9 + 0.26)  # wheel to wheel: the arm is left out
    assert robot.mass_kg == pytest.approx(30 + 6 * 3 + 2 * 2 + 2 * 1)  # left-out links weigh
    assert robot.body_mass_kg == pytest.approx(robot.mass_kg - 18)
    kept = import_urdf(path).robot  # the rocker links hang lower than the chassis
    assert kept.ground_clearance_m < 0.25 and kept.length_m > 1.5  # and the arm reaches ahead
    camera = """
  <link name="camera"/>
  <joint name="camera_mount" type="fixed"><parent link="base_link"/><child link="camera"/>
    <origin xyz="0.3 0 0.5"/><axis xyz="0 0 0"/></joint>
</robot>"""  # exporters write a zero axis on fixed joints
    text = six_wheeler(bogies=False).replace("</robot>", camera)
    rigid = import_urdf(write(tmp_path, text, "rigid.urdf")).robot
    assert rigid.wheels_per_side == 3 and not rigid.bogie
    offset = import_urdf(write(tmp_path, six_wheeler(axles=(0.45, 0.05, -0.45)), "o.urdf"))
    assert "middle axle +0.050 m from midway" in offset.source


@pytest.mark.parametrize(
    ("text", "args", "message"),
    [
        (six_wheeler(), ["--exclude-link", "nowhere"], "no link named 'nowhere'"),
        (six_wheeler(bogies=False, axles=(0.6, 0.2, -0.2)).replace(
            "</robot>", wheel("x", "base_link", -0.6, 0.45, 0, 0.13, 0.08, 3) + "\n</robot>"),
         [], r"4 axles \(2 \+ 2 \+ 2 \+ 1 wheels"),
        (six_wheeler(axles=(0.45, -0.3, -0.45)), [], r"middle axle sits -0.300 m from midway"),
    ],
)  # fmt: skip
def test_an_unknown_link_or_a_fourth_axle_is_refused_by_name(tmp_path, capsys, text, args, message):
    out = tmp_path / "robot.yaml"
    assert main(["robot", "import", str(write(tmp_path, text)), "--out", str(out), *args]) == 2
    assert not out.exists()
    assert re.search(message, capsys.readouterr().err)


def test_a_robot_file_refuses_a_drive_its_wheels_cannot_have():
    with pytest.raises(MtrmapError, match="wheels_per_side must be 2 or 3"):
        RobotSpec(wheels_per_side=4)
    with pytest.raises(MtrmapError, match="needs drive skid"):
        RobotSpec(wheels_per_side=3)  # the Hunter SE's Ackermann drive
    with pytest.raises(MtrmapError, match="bogie needs wheels_per_side 3"):
        RobotSpec(drive="skid", bogie=True)
    light = {"drive": "skid", "wheels_per_side": 3, "mass_kg": 6.0}
    wheels = {"front_wheel_mass_kg": 0.9, "rear_wheel_mass_kg": 0.9}
    assert RobotSpec(**light, **wheels).body_mass_kg == pytest.approx(0.6)
    with pytest.raises(MtrmapError, match="mass_kg 6.0 leaves no mass.*two 0.5 kg bogies"):
        RobotSpec(**light, **wheels, bogie=True)


def test_records_of_four_wheeled_robots_read_as_before_six_wheels_existed():
    """A dataset's plan and a model's robot record leave the six-wheel fields out at their
    defaults, so the datasets and models made before them resume and match."""
    from mtrmap.robot import robot_record_dict
    from mtrmap.sim.shard import SimulateConfig, plan_record

    mini, rover = load_robot(ROBOTS / "scout_mini.yaml"), load_robot(ROBOTS / "mrover.yaml")
    for old in (RobotSpec(), mini.robot):
        sim = dataclasses.replace(SimulateConfig().sim, robot=old)
        record = plan_record(SimulateConfig(sim=sim))
        assert not {"wheels_per_side", "bogie"} & set(record["sim"]["robot"])
        assert "wheels_per_side" not in robot_record(RobotFile(robot=old))["file"]["robot"]
    # models/scout_mini's record, made before robot files had a motion section: the same
    # robot less that section, so the model still matches its file
    assert robot_record(dataclasses.replace(mini, motion=None))["sha256"].startswith(
        "98aa467646811cf2"
    )
    assert robot_record(mini)["sha256"] != robot_record(dataclasses.replace(mini, motion=None))[
        "sha256"
    ]
    assert robot_record_dict(rover.robot)["wheels_per_side"] == 3
    assert robot_record_dict(rover.robot)["bogie"] is True


def test_the_six_wheeled_scene_has_its_bogies_six_motors_and_the_robots_mass():
    from mtrmap.grid import ElevationMap
    from mtrmap.sim.config import PhysicsConfig
    from mtrmap.sim.mujoco_scene import TerrainScene

    robot = load_robot(ROBOTS / "mrover.yaml").robot
    flat = ElevationMap.from_array(np.zeros((100, 100), np.float32), 0.04, (-2.0, -2.0))
    scene = TerrainScene(flat, robot, PhysicsConfig())
    model = scene.model
    assert model.nu == 6 and [model.actuator(i).name for i in range(6)] == list(robot.wheels)
    assert model.joint("bogie_left").type == 3 and model.joint("bogie_right").type == 3
    assert model.body("front_left").parentid == model.body("bogie_left").id
    assert model.body("rear_left").parentid == model.body("base").id
    assert sum(model.body_mass) == pytest.approx(robot.mass_kg)


def test_a_ridge_between_the_wheels_stops_a_low_chassis_not_a_high_one():
    """A ridge 0.15 m high and 0.25 m wide along the path fits between every robot's wheels:
    the Hunter SE's chassis (0.12 m up) runs into it, MRover's (0.32 m) passes over it."""
    from mtrmap.grid import ElevationMap
    from mtrmap.sim.drive import DriveConfig, drive_path

    x = -5 + (np.arange(250) + 0.5) * 0.04
    y = -1.5 + (np.arange(75) + 0.5) * 0.04
    ridge = (x[None, :] >= 0) & (x[None, :] < 2) & (np.abs(y[:, None]) <= 0.125)
    emap = ElevationMap.from_array(np.where(ridge, 0.15, 0.0).astype(np.float32), 0.04, (-5, -1.5))
    path = np.column_stack([np.linspace(-3, 3, 121), np.zeros(121), np.zeros(121)])
    cfg = DriveConfig(speed_mps=0.2, min_speed_mps=0.2)
    for name, passes in (("mrover", True), ("hunter_se", False)):
        robot = load_robot(ROBOTS / f"{name}.yaml")
        assert drive_path(emap, path, cfg, robot.robot, robot.steering).success is passes, name


def test_bogies_carry_six_wheels_over_a_step_where_a_rigid_chassis_teeters():
    """A 4 cm step: rigid, MRover's middle wheels reach the edge with the front ones already
    up and the chassis balances on them (their load near the whole weight), short of torque;
    on bogies the front and middle wheels share the load and it drives on."""
    step = lambda x: 0.04 * (x >= 0)  # noqa: E731
    assert crossing(step, "mrover")
    assert not crossing(step, "mrover", rigid=True)


def test_a_larger_robot_gets_a_larger_teacher_patch_and_samples_farther_from_the_edge():
    from mtrmap.robot import teacher_patch_for, uni_patch_reach
    from mtrmap.workflows.pipeline import pipeline_config, with_robot

    assert teacher_patch_for(RobotSpec(), 0.04) == 27 == teacher_patch_for(RobotSpec(), 0.04, 5)
    rover = load_robot(ROBOTS / "mrover.yaml")
    cfg = with_robot(pipeline_config("robot"), rover)
    patch = cfg.teacher.model.patch_cells
    assert patch == 37 and (patch - 2) % cfg.teacher.model.token_patch == 0
    assert cfg.simulate.plan.edge_margin_m >= uni_patch_reach(rover.robot, patch, 0.04) > 1.2
    assert cfg.student.model.receptive_field == 61
    hunter = with_robot(pipeline_config("robot"), load_robot(HUNTER_SE_FILE))
    assert (
        hunter == dataclasses.replace(pipeline_config("robot"), simulate=hunter.simulate)
        and hunter.simulate.plan == pipeline_config("robot").simulate.plan
    )


# --- the robot a model was made for ---------------------------------------------------------


def test_a_model_is_used_with_its_own_robot_and_refuses_another_unless_told():
    hunter_meta = {"robot": to_dict(RobotSpec())}  # a model of mtrmap <= 0.5: no robot file
    own = robot_for_model(hunter_meta, "m")
    assert own.robot == RobotSpec() and own.steering == HUNTER_SE_STEERING
    assert robot_for_model(hunter_meta, "m", load_robot(HUNTER_SE_FILE)).robot == RobotSpec()
    small = RobotFile(robot=dataclasses.replace(RobotSpec(), name="small", wheel_radius_m=0.09))
    with pytest.raises(
        MtrmapError, match="made for the robot 'hunter_se'.*wheel_radius_m.*--any-robot"
    ):
        robot_for_model(hunter_meta, "m", small)
    with pytest.warns(UserWarning, match="--any-robot"):
        assert robot_for_model(hunter_meta, "m", small, any_robot=True) is small
    record = robot_record(small)
    assert robot_for_model({"robot_file": record}, "m", small) == small  # content, not bytes
    assert (
        robot_record(dataclasses.replace(small, source="elsewhere"))["sha256"] == record["sha256"]
    )


def test_the_label_limits_scale_with_the_robot_and_the_hunter_se_keeps_the_papers():
    paper = LabelThresholds()
    assert label_overrides(RobotSpec()) == {"lateral_m": paper.lateral_m,
                                           "displacement_m": paper.displacement_m}  # fmt: skip
    half = dataclasses.replace(RobotSpec(), length_m=0.41, width_m=0.345, wheelbase_m=0.3,
                               track_m=0.2, chassis_width_m=0.3, wheel_width_m=0.1)  # fmt: skip
    assert label_overrides(half) == pytest.approx({"lateral_m": 0.03, "displacement_m": 0.25})
    chosen = dataclasses.replace(paper, lateral_m=0.1)  # a user's own limit is kept
    assert "lateral_m" not in label_overrides(half, chosen)


def test_plan_refuses_a_robot_file_the_model_was_not_made_for(tmp_path, capsys):
    from mtrmap.grid import ElevationMap
    from mtrmap.io import save_elevation

    other = tmp_path / "other.yaml"
    save_robot(RobotFile(robot=dataclasses.replace(RobotSpec(), name="other", mass_kg=60)), other)
    save_elevation(ElevationMap.from_array(np.zeros((120, 120)), 0.04), tmp_path / "map.npz")
    args = ["plan", str(tmp_path / "map.npz"), "--start", "1,1,0", "--goal", "3,3",
            "--out", str(tmp_path / "p.csv"), "--robot", str(other)]  # fmt: skip
    assert main(args) == 2
    assert "not 'other'" in capsys.readouterr().err
    assert not (tmp_path / "p.csv").exists()


# --- robots that differ (docs/experiments/robot_scenes.md) ------------------------------------

ROBOTS = HUNTER_SE_FILE.parent


def crossing(heights_of_x, robot_name: str, rigid: bool = False) -> bool:
    """Whether the robot file ``robot_name`` (``rigid``: without its bogies) drives a straight
    6 m path (x -3 .. 3 m, at the labelling speed) across a feature at x = 0 whose heights are
    ``heights_of_x(x)``."""
    from mtrmap.grid import ElevationMap
    from mtrmap.sim.drive import DriveConfig, drive_path

    x = -5 + (np.arange(250) + 0.5) * 0.04
    h = np.repeat(heights_of_x(x)[None, :], 75, axis=0).astype(np.float32)
    emap = ElevationMap.from_array(h, 0.04, (-5.0, -1.5))
    path = np.column_stack([np.linspace(-3, 3, 121), np.zeros(121), np.zeros(121)])
    robot = load_robot(ROBOTS / f"{robot_name}.yaml")
    body = dataclasses.replace(robot.robot, bogie=False) if rigid else robot.robot
    cfg = DriveConfig(speed_mps=0.2, min_speed_mps=0.2)
    return drive_path(emap, path, cfg, body, robot.steering).success


def test_four_driven_small_wheels_climb_a_step_that_two_driven_big_ones_do_not():
    """A 4 cm step (a 45 degree edge in 4 cm cells): the Hunter SE's free front wheels are
    pushed up it, but its driven rear wheels then meet it alone (tan 45 > grip 0.8) and stall;
    the Scout Mini, wheels of 0.0875 m but all four driven, gets over."""
    step = lambda x: 0.04 * (x >= 0)  # noqa: E731
    assert crossing(step, "scout_mini")
    assert not crossing(step, "hunter_se")


def test_a_trench_that_swallows_small_wheels_is_bridged_by_big_ones():
    """0.2 m wide, 0.3 m deep: the Scout Mini's 0.175 m wheels drop in against a 0.3 m wall;
    the Scout 2.0's 0.33 m wheels dip 3.4 cm and drive on."""
    trench = lambda x: np.where((x >= 0) & (x < 0.2), -0.3, 0.0)  # noqa: E731
    assert crossing(trench, "scout_v2")
    assert not crossing(trench, "scout_mini")


def test_the_students_field_covers_each_robot_with_the_hunter_ses_margin():
    """45 cells for the Hunter SE at 0.04 m (the shipped student's), more for the larger Scout
    2.0, whose sweep reaches 0.95 m; the pipeline grows only the last dilation, and grows the
    teacher's patch for a robot whose sweep the preset's does not hold."""
    from mtrmap.robot import check_patch_sizes, receptive_field_for, sweep_reach, teacher_patch_for
    from mtrmap.workflows.pipeline import pipeline_config, with_robot

    assert receptive_field_for(RobotSpec(), 0.04) == 45
    v2 = load_robot(ROBOTS / "scout_v2.yaml")
    field = receptive_field_for(v2.robot, 0.04)
    assert field == 51 and field / 2 * 0.04 >= sweep_reach(v2.robot, 0.04) + 0.05
    cfg = with_robot(pipeline_config("robot"), v2)
    assert cfg.student.model.hdc_dilations == (3, 5, 13)
    assert cfg.simulate.sim.robot == v2.robot and cfg.simulate.labels.lateral_m > 0.06
    mini = with_robot(pipeline_config("robot"), load_robot(ROBOTS / "scout_mini.yaml"))
    assert mini.student.model == pipeline_config("robot").student.model  # 45 covers it
    body = dataclasses.replace(RobotSpec(), length_m=1.3, wheelbase_m=0.9, drive="skid")
    long = RobotFile(robot=body)
    grown = with_robot(pipeline_config("robot"), long).teacher.model.patch_cells
    assert grown == teacher_patch_for(body, 0.04, 5) > 27  # the preset's 27 cannot hold it
    with pytest.raises(MtrmapError, match="uni-directional patch of 27 cells"):
        check_patch_sizes(body, 0.04, uni=27)  # what training checks again


@pytest.mark.parametrize("name", ["hunter_se", "scout_v2", "mrover"])
def test_a_baseline_refit_without_a_teacher_uses_the_patch_the_pipeline_gives_the_robot(name):
    """`mtrmap evaluate --baseline-fit` with no teacher to copy its patch from fits on the
    patch the robot preset trains the robot's teacher on (27 cells only for a small robot)."""
    from mtrmap.evaluation.baseline import default_patch_cells
    from mtrmap.workflows.pipeline import pipeline_config, with_robot

    robot = load_robot(ROBOTS / f"{name}.yaml")
    trained = with_robot(pipeline_config("robot"), robot).teacher.model.patch_cells
    assert default_patch_cells(robot.robot, 0.04) == trained
    assert trained == {"hunter_se": 27, "scout_v2": 32, "mrover": 37}[name]


def test_a_run_folder_made_for_one_robot_is_refused_for_another(tmp_path):
    from mtrmap.robots import ROBOT_FILE
    from mtrmap.workflows.pipeline import pipeline_config, run_pipeline, with_robot

    mini = load_robot(ROBOTS / "scout_mini.yaml")
    save_robot(mini, tmp_path / ROBOT_FILE)
    with pytest.raises(MtrmapError, match="was made for the robot in"):
        run_pipeline(tmp_path, pipeline_config("tiny"))  # the Hunter SE, in Scout Mini's run
    cfg = pipeline_config("tiny")
    with pytest.raises(MtrmapError, match="simulates another robot than --robot's"):
        run_pipeline(tmp_path, cfg, robot=mini)  # a config not made with with_robot
    assert not (tmp_path / "pipeline.yaml").exists()  # nothing written
    assert with_robot(cfg, mini).simulate.sim.robot == mini.robot


def test_a_robot_file_that_leaves_fields_out_is_refused_naming_them(tmp_path, capsys):
    """No silent Hunter SE: a field left out would be the Hunter SE's, so it is an error that
    names it, for a robot file and for a bare RobotSpec file (mtrmap simulate --robot's older
    format) alike, and a command exits 2 writing nothing. The layout fields (wheels_per_side,
    bogie) keep their stated defaults, and a skid robot needs no steering section."""
    path = tmp_path / "spec.yaml"
    path.write_text("name: small\nwheelbase_m: 0.4\nlength_m: 0.6\ndrive: ackermann\n")
    with pytest.raises(MtrmapError, match=r"leaves out robot\.width_m, .*steering\.max_steer_deg"):
        load_robot(path)
    assert main(["robot", "show", str(path), "--png", str(tmp_path / "r.png")]) == 2
    err = capsys.readouterr().err
    assert "they would be the Hunter SE's" in err and "with robot: and steering: sections" in err
    assert not (tmp_path / "r.png").exists()
    skid = dataclasses.replace(RobotSpec(), name="small_skid", drive="skid")
    body = {k: v for k, v in to_dict(skid).items() if k not in ("wheels_per_side", "bogie")}
    path.write_text(yaml.safe_dump(body))
    robot = load_robot(path)
    assert robot.robot == skid and robot.robot.wheels_per_side == 2
    del body["tyre_friction"]
    path.write_text(yaml.safe_dump({"robot": body}))
    with pytest.raises(MtrmapError, match=r"leaves out robot\.tyre_friction: they"):
        load_robot(path)


@pytest.mark.parametrize(
    ("name", "drive"),
    [("hunter_se", "ackermann"), ("scout_mini", "skid"), ("scout_v2", "skid"),
     ("pioneer3at", "skid"), ("mrover", "skid")],
)  # fmt: skip
def test_every_shipped_robot_file_loads_is_simulated_and_names_its_source(name, drive):
    robot = load_robot(ROBOTS / f"{name}.yaml")
    assert robot.drive == drive and robot.robot.name.replace("_", "") in name.replace("_", "")
    robot.require_simulated()
    assert robot.source and robot.robot.mass_kg > 10


@pytest.fixture(scope="module")
def scout_v2_run(tmp_path_factory):
    """The tiny pipeline for the Scout 2.0 (a skid robot whose sweep needs a 51-cell field)."""
    from mtrmap.workflows.pipeline import pipeline_config, run_pipeline, with_robot

    out = tmp_path_factory.mktemp("scout_v2") / "run"
    robot = load_robot(ROBOTS / "scout_v2.yaml")
    run_pipeline(out, with_robot(pipeline_config("tiny"), robot), workers=2, robot=robot)
    return out, robot


def test_a_pipeline_for_another_robot_records_it_and_its_models_refuse_the_hunter_se(
    scout_v2_run, tmp_path, capsys
):
    from mtrmap.grid import ElevationMap
    from mtrmap.io import save_elevation
    from mtrmap.mapping.mtrmapper import MTrMapper
    from mtrmap.models.checkpoint import read_meta
    from mtrmap.robots import ROBOT_FILE
    from mtrmap.workflows.pipeline import STAGES, TIMINGS

    run, robot = scout_v2_run
    assert load_robot(run / ROBOT_FILE).same_robot(robot)
    assert load_robot(run / "data" / ROBOT_FILE).same_robot(robot)
    assert set(json.loads((run / TIMINGS).read_text())) == set(STAGES)
    student = run / "student" / "best"
    meta = read_meta(student)
    assert meta["robot_file"]["sha256"] == robot_record(robot)["sha256"]
    assert meta["receptive_field"] == 51 and meta["model"]["hdc_dilations"][-1] == 8
    assert MTrMapper.from_checkpoint(student).receptive_field == 51
    assert read_meta(run / "teacher" / "best")["model"]["patch_cells"] == 32  # its sweep + 20 cm
    save_elevation(ElevationMap.from_array(np.zeros((80, 80)), 0.04), tmp_path / "m.npz")
    args = ["map", str(tmp_path / "m.npz"), "--model", str(student), "--out"]
    assert main([*args, str(tmp_path / "own.npz")]) == 0  # its own robot by default
    hunter = ["--robot", str(HUNTER_SE_FILE)]
    assert main([*args, str(tmp_path / "other.npz"), *hunter]) == 2
    assert "made for the robot 'scout_v2'" in capsys.readouterr().err
    assert not (tmp_path / "other.npz").exists()


# --- sensors in the robot file (issue 40) ----------------------------------------------------


def robot_lidar(robot, override=None):
    from mtrmap.sensing.lidar import robot_lidar as lidar_of

    return lidar_of(robot, override)


def _with_sensors(tmp_path, sensors: dict | None, base: str = "scout_mini.yaml"):
    from mtrmap.robots import HUNTER_SE_FILE

    values = yaml.safe_load(HUNTER_SE_FILE.with_name(base).read_text())
    if sensors is not None:
        values["sensors"] = sensors
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(values))
    return path


def flat_map():
    from mtrmap.grid import ElevationMap

    return ElevationMap.from_array(np.zeros((150, 150), np.float32), 0.04, (-3.0, -3.0))


LOW_LIDAR = {"lidar": "os1-32", "x_m": 0.1, "y_m": 0.0, "z_m": 0.35, "pitch_deg": 5.0}


def test_a_robot_file_s_lidar_is_the_one_every_part_uses(tmp_path):
    """The Scout Mini with an OS1-32 0.35 m up, 10 cm ahead, pitched 5 deg: the loop's lidar is
    that one and its scans come from that height; --sensor changes the model, not the mount."""
    from mtrmap.navigation.loop import Navigator
    from mtrmap.robots import load_robot

    robot = load_robot(_with_sensors(tmp_path, LOW_LIDAR))
    lidar = robot_lidar(robot)
    assert (lidar.name, lidar.mount_x_m, lidar.mount_z_m, lidar.mount_pitch_deg) == (
        "os1-32", 0.1, 0.35, 5.0)  # fmt: skip
    other = robot_lidar(robot, "vlp16")
    assert other.name == "vlp16" and other.mount_z_m == 0.35
    from mtrmap.pretrained import pretrained_student

    nav = Navigator(flat_map(), pretrained_student(), None, robot=robot, any_robot=True)
    assert nav.lidar.mount_z_m == 0.35 and nav.lidar.name == "os1-32"
    nav._start((0.0, 0.0, 0.0))
    _, origin = nav.sense()
    assert origin[2] == pytest.approx(0.35, abs=0.02)  # above the flat ground at z = 0
    assert origin[0] == pytest.approx(0.1, abs=0.01)


def test_a_robot_file_without_sensors_has_its_lidar_on_top():
    from mtrmap.robots import HUNTER_SE_FILE, LIDAR_BELOW_TOP_M, load_robot

    hunter = load_robot(HUNTER_SE_FILE)
    assert hunter.sensors is None and robot_lidar(hunter).mount_z_m == 0.645  # as always
    scout = load_robot(HUNTER_SE_FILE.with_name("scout_mini.yaml"))
    # its height is its chassis': the lidar half a housing above the chassis top
    assert robot_lidar(scout).mount_z_m == pytest.approx(
        scout.robot.chassis_height_m + LIDAR_BELOW_TOP_M)  # fmt: skip
    assert robot_lidar(scout).mount_z_m != 0.645


@pytest.mark.parametrize(
    ("sensors", "message"),
    [
        ({**LOW_LIDAR, "z_m": -0.1}, "sensors.z_m is -0.1 m: the lidar must sit above the ground"),
        ({**LOW_LIDAR, "z_m": 0.15, "x_m": 0.0}, "is inside the chassis"),
        ({"lidar": "vlp16", "z_m": 0.5}, "leaves out sensors.x_m, sensors.y_m"),
        ({**LOW_LIDAR, "lidar": "no_such_lidar"}, "neither a preset"),
        ({**LOW_LIDAR, "height_m": 1.0}, "height_m"),
    ],
)
def test_a_bad_sensors_section_is_refused_naming_the_field(tmp_path, capsys, sensors, message):
    from mtrmap.io import save_elevation

    path, terrain, out = _with_sensors(tmp_path, sensors), tmp_path / "t.npz", tmp_path / "s.npz"
    save_elevation(flat_map(), terrain)
    assert main(["scan", str(terrain), "--robot", str(path), "--out", str(out)]) == 2
    assert message in capsys.readouterr().err and not out.exists()


LIDAR_LINK = """
  <link name="{name}"><collision><geometry><cylinder radius="0.05" length="0.07"/></geometry>
    </collision><inertial><mass value="0.8"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0"
    ixz="0" iyz="0"/></inertial></link>
  <joint name="{name}_joint" type="fixed"><parent link="base_link"/><child link="{name}"/>
    <origin xyz="0.12 0.03 0.45" rpy="0 0.1 0"/></joint>"""


def test_robot_import_finds_the_lidar_link_and_writes_its_mount(tmp_path, capsys):
    """A Hunter-like URDF with a Velodyne 0.45 m above base_link (itself 0.1375 m up), 12 cm
    ahead and 3 cm left of the axles' middle, pitched 0.1 rad: the sensors section says so;
    --sensor-link names another; a URDF with no lidar link gets none and says why."""
    from mtrmap.robots import load_robot

    urdf = write(tmp_path, hunter_like(extra=LIDAR_LINK.format(name="velodyne")))
    out = tmp_path / "r.yaml"
    assert main(["robot", "import", str(urdf), "--out", str(out)]) == 0
    robot = load_robot(out)
    s = robot.sensors
    assert (s.lidar, s.x_m, s.y_m) == ("vlp16", pytest.approx(0.12), pytest.approx(0.03))
    assert s.z_m == pytest.approx(0.45 + 0.1375) and s.pitch_deg == pytest.approx(5.73, abs=0.01)
    assert "lidar: link velodyne (found by name)" in robot.source
    assert robot_lidar(robot).mount_z_m == pytest.approx(0.5875)
    two = write(tmp_path, hunter_like(extra=LIDAR_LINK.format(name="top_sensor")), "two.urdf")
    named = import_urdf(two, sensor_link="top_sensor")
    assert named.sensors.z_m == pytest.approx(0.5875) and "(given)" in named.source
    bare = import_urdf(write(tmp_path, hunter_like(), "bare.urdf"))
    assert bare.sensors is None and "no link named as a lidar" in bare.source
    with pytest.raises(MtrmapError, match="--sensor-link 'laser' is not a link"):
        import_urdf(two, sensor_link="laser")


def test_a_urdf_xacro_is_expanded_with_its_args_and_packages(tmp_path, capsys):
    """The Hunter-like robot as a xacro: a wheel macro in a package's include (found by
    $(find) through --package-path), the wheel radius an argument: the import reads it."""
    pkg = tmp_path / "ws" / "src" / "hunter_like_description"
    (pkg / "urdf").mkdir(parents=True)
    (pkg / "package.xml").write_text(
        "<package format='3'><name>hunter_like_description</name></package>")
    (pkg / "urdf" / "wheel.xacro").write_text("""<?xml version="1.0"?>
<robot xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:macro name="wheel" params="name x y r">
    <link name="${name}"><inertial><mass value="4.5"/>
      <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
      <collision><origin rpy="1.5708 0 0"/><geometry><cylinder radius="${r}" length="0.15"/>
      </geometry></collision></link>
    <joint name="${name}_joint" type="continuous"><parent link="base_link"/>
      <child link="${name}"/><origin xyz="${x} ${y} 0"/><axis xyz="0 1 0"/></joint>
  </xacro:macro>
</robot>""")
    text = """<?xml version="1.0"?>
<robot name="hunter_xacro" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:arg name="radius" default="0.1"/>
  <xacro:property name="r" value="$(arg radius)"/>
  <xacro:include filename="$(find hunter_like_description)/urdf/wheel.xacro"/>
  <link name="base_link"><inertial><mass value="28"/>
    <inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.0875"/><geometry><box size="0.82 0.64 0.19"/></geometry>
    </collision></link>
  <xacro:wheel name="fl" x="0.275" y="0.26" r="${r}"/>
  <xacro:wheel name="fr" x="0.275" y="-0.26" r="${r}"/>
  <xacro:wheel name="rl" x="-0.275" y="0.26" r="${r}"/>
  <xacro:wheel name="rr" x="-0.275" y="-0.26" r="${r}"/>
</robot>"""
    path = write(tmp_path, text, "robot.urdf.xacro")
    out = tmp_path / "r.yaml"
    ws = str(tmp_path / "ws")
    assert main(["robot", "import", str(path), "--out", str(out), "--package-path", ws,
                 "--xacro-arg", "radius:=0.1375"]) == 0  # fmt: skip
    from mtrmap.robots import load_robot

    robot = load_robot(out)
    assert robot.robot.wheel_radius_m == pytest.approx(0.1375) and robot.drive == "skid"
    assert robot.robot.wheelbase_m == pytest.approx(0.55)
    assert main(["robot", "import", str(path), "--out", str(tmp_path / "x.yaml")]) == 2
    assert "ROS package 'hunter_like_description' not found" in capsys.readouterr().err
    assert main(["robot", "import", str(path), "--out", str(tmp_path / "y.yaml"),
                 "--xacro-arg", "radius=1"]) == 2  # fmt: skip
    assert "NAME:=VALUE" in capsys.readouterr().err
    assert not (tmp_path / "x.yaml").exists() and not (tmp_path / "y.yaml").exists()


SLOW_TURNS = {"speed_mps": 0.3, "reverse_speed_mps": 0.15, "yaw_rate_deg_s": 90.0,
              "turning_radius_m": 0.8}  # fmt: skip


def _with_motion(tmp_path, motion: dict | None, base: str = "scout_mini.yaml", **extra):
    values = yaml.safe_load(HUNTER_SE_FILE.with_name(base).read_text())
    values.pop("motion", None)
    if motion is not None:
        values["motion"] = motion
    values.update(extra)
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(values))
    return path


def test_a_robot_file_s_motion_is_what_the_follower_drives_and_the_planner_turns(tmp_path):
    """The Scout Mini at 0.3 m/s, 90 deg/s, arcs of 0.8 m: the follower of mtrmap drive, the
    loop and the ROS 2 follower cruise at 0.3 m/s (the drive's track shows it), the planner's
    radius is 1.25 x 0.8 m; --speed still wins. Nothing of the Hunter SE's 0.5 m/s, 120 deg/s or
    1.7 m is left."""
    from mtrmap.io import save_elevation
    from mtrmap.navigation.loop import NavigateConfig, Navigator, loop_replanner
    from mtrmap.pretrained import pretrained_student
    from mtrmap.robots import TURNING_MARGIN
    from mtrmap.sim.drive import DriveConfig

    path = _with_motion(tmp_path, SLOW_TURNS)
    robot = load_robot(path)
    cfg = DriveConfig.for_robot(robot)
    assert (cfg.speed_mps, cfg.reverse_speed_mps, cfg.max_yaw_rate_deg_s) == (0.3, 0.15, 90.0)
    assert cfg.curve_speed_mps == 0.3  # bends not slowed unless asked
    assert cfg.curve_radius_m == pytest.approx(TURNING_MARGIN * 0.8)
    assert DriveConfig.for_robot(robot, speed_mps=0.4).speed_mps == 0.4
    _, replanner = loop_replanner(robot, NavigateConfig(), 0.04)
    assert replanner.cfg.turning_radius_m == pytest.approx(1.0)
    nav = Navigator(flat_map(), pretrained_student(), None, robot=robot, any_robot=True)
    assert nav.speed_mps == 0.3 and nav.vehicle.follower.cfg.speed_mps == 0.3
    terrain, csv, out = tmp_path / "flat.npz", tmp_path / "path.csv", tmp_path / "drive.json"
    save_elevation(flat_map(), terrain)
    csv.write_text("x,y,yaw_deg\n" + "".join(f"{x / 10:.1f},0,0\n" for x in range(-20, 21)))
    argv = ["drive", str(terrain), "--path", str(csv), "--robot", str(path), "--out", str(out)]
    assert main(argv) == 0
    record = json.loads(out.read_text())
    track = np.array(record["track"])
    t, x = track[:, 0], track[:, 1]
    cruise = (x > -1.0) & (x < 0.8)  # past the start, before the end's slowing
    speed = np.diff(x[cruise]) / np.diff(t[cruise])
    assert np.median(speed) == pytest.approx(0.3, abs=0.03), np.median(speed)
    assert record["config"]["speed_mps"] == 0.3


def test_a_robot_file_without_motion_has_the_stated_default():
    from mtrmap.robots import (
        ARC_RADIUS_OVER_TRACK,
        DEFAULT_SPEED_MPS,
        SIDE_SPEED_OVER_CRUISE,
        default_motion,
    )

    hunter = load_robot(HUNTER_SE_FILE)  # an Ackermann robot: its steering sets its turns
    assert hunter.motion is None and hunter.motion_limits() == MotionSpec()
    assert hunter.planning_radius_m == pytest.approx(1.25 * math.hypot(1.36, 0.275))
    scout = dataclasses.replace(load_robot(ROBOTS / "scout_mini.yaml"), motion=None)
    m = scout.motion_limits()
    track = scout.robot.track_m
    side = SIDE_SPEED_OVER_CRUISE * DEFAULT_SPEED_MPS
    assert m.yaw_rate_deg_s == pytest.approx(math.degrees(2 * side / track), abs=0.05)
    assert m.turning_radius_m == pytest.approx(ARC_RADIUS_OVER_TRACK * track)
    assert m == default_motion(scout.robot) and scout.planning_radius_m < 1.5


def test_the_importer_writes_a_motion_section_that_reads_back(tmp_path):
    robot = import_urdf(write(tmp_path, hunter_like(steering=False)))
    assert robot.motion is not None and robot.motion.turning_radius_m is not None
    assert "motion estimated by the stated rule" in robot.source
    save_robot(robot, tmp_path / "r.yaml")
    text = (tmp_path / "r.yaml").read_text()
    assert "steering:" not in text and "motion:" in text  # a skid robot does not steer
    assert load_robot(tmp_path / "r.yaml").motion == robot.motion
    steered = import_urdf(write(tmp_path, hunter_like()))
    save_robot(steered, tmp_path / "s.yaml")
    back = load_robot(tmp_path / "s.yaml")
    assert back.motion == MotionSpec() and "yaw_rate_deg_s" not in (tmp_path / "s.yaml").read_text()


@pytest.mark.parametrize(
    ("motion", "extra", "message"),
    [
        ({"speed_mps": 0.3}, {}, "leaves out motion.reverse_speed_mps, motion.yaw_rate_deg_s, "
         "motion.turning_radius_m"),
        ({**SLOW_TURNS, "speed_mps": 9.0}, {}, "speed_mps must be in (0, 5]"),
        ({**SLOW_TURNS, "turning_radius_m": None}, {}, "motion leaves out turning_radius_m"),
        (None, {"steering": HUNTER_SE_FILE}, "gives a skid robot a steering section"),
    ],
)
def test_a_bad_motion_section_is_refused_naming_the_field(tmp_path, capsys, motion, extra, message):
    from mtrmap.io import save_elevation

    if "steering" in extra:
        extra = {"steering": yaml.safe_load(HUNTER_SE_FILE.read_text())["steering"]}
    path = _with_motion(tmp_path, motion, **extra)
    terrain, out = tmp_path / "t.npz", tmp_path / "d.json"
    save_elevation(flat_map(), terrain)
    (tmp_path / "p.csv").write_text("x,y,yaw_deg\n0,0,0\n1,0,0\n")
    argv = ["drive", str(terrain), "--path", str(tmp_path / "p.csv"), "--robot", str(path)]
    assert main([*argv, "--out", str(out)]) == 2
    assert message in capsys.readouterr().err and not out.exists()


def test_an_ackermann_robot_s_motion_has_no_turns_of_its_own(tmp_path):
    path = _with_motion(tmp_path, SLOW_TURNS, base="hunter_se.yaml")
    with pytest.raises(MtrmapError, match="yaw_rate_deg_s, turning_radius_m are for robots that"):
        load_robot(path)
    path = _with_motion(tmp_path, {"speed_mps": 0.8, "reverse_speed_mps": 0.3}, "hunter_se.yaml")
    from mtrmap.sim.drive import DriveConfig

    cfg = DriveConfig.for_robot(load_robot(path))
    assert (cfg.speed_mps, cfg.reverse_speed_mps) == (0.8, 0.3)


def test_a_model_made_before_motion_sections_drives_as_it_did():
    """models/scout_mini and models/mrover recorded their robot with the Hunter SE's steering
    and no motion: read back, they turn as they were planned and driven then, which is what
    the shipped files now state."""
    from mtrmap.models.checkpoint import read_meta
    from mtrmap.robots import model_robot

    for name in ("scout_mini", "mrover"):
        model = HUNTER_SE_FILE.parents[3] / "models" / name
        if not model.is_dir():
            pytest.skip(f"{model} is not in this checkout")
        meta = read_meta(model)
        assert "motion" not in meta["robot_file"]["file"]
        robot, shipped = model_robot(meta, str(model)), load_robot(ROBOTS / f"{name}.yaml")
        assert robot.motion == shipped.motion and robot.same_robot(shipped)


def test_the_importer_s_torque_turns_a_skid_robot_on_the_spot_where_a_climb_s_does_not():
    """estimated_wheel_torque: the climb rule reproduces the Hunter SE's 20 N m and the
    MRover's 7.6; on grippier tyres (friction 1.0) the Scout Mini's body needs more for a turn
    on the spot than for a 30 deg climb. In MuJoCo (the drive's geared wheels) the turn starts
    near that need: at 0.6 of it the robot does not turn, at the estimate (1.43 x) it turns at a
    third of the asked 1 rad/s, as the shipped skid robots do. (The climb rule's 3.4 N m sits
    on the edge there: 0.18-0.27 rad/s as its rounding moves.)"""
    from mtrmap.robots.urdf import (
        CLIMB_DEG,
        TORQUE_MARGIN,
        G,
        estimated_wheel_torque,
        with_estimated_drive,
    )
    from mtrmap.sim.drive import drive_physics
    from test_drive import _spot_turn_rate

    assert estimated_wheel_torque(RobotSpec())[0] == pytest.approx(20.0, abs=0.3)
    assert estimated_wheel_torque(load_robot(ROBOTS / "mrover.yaml").robot)[0] == pytest.approx(
        7.6, abs=0.05
    )
    grippy = dataclasses.replace(load_robot(ROBOTS / "scout_mini.yaml").robot, tyre_friction=1.0)
    robot, note = with_estimated_drive(grippy)
    assert "a turn on the spot at tyre_friction 1" in note
    climb = grippy.mass_kg * G * math.sin(math.radians(CLIMB_DEG)) * grippy.wheel_radius_m / 4
    need = robot.max_wheel_torque_nm / TORQUE_MARGIN
    assert need > 1.5 * climb

    def with_torque(torque):
        scale = torque / robot.max_wheel_torque_nm
        return dataclasses.replace(
            robot,
            max_wheel_torque_nm=torque,
            drive_stiffness_nm_per_rad=robot.drive_stiffness_nm_per_rad * scale,
            drive_damping_nm_s=robot.drive_damping_nm_s * scale,
        )

    weak = with_torque(0.6 * need)
    assert _spot_turn_rate(weak, drive_physics(weak)) < 0.05
    assert _spot_turn_rate(robot, drive_physics(robot)) > 0.3


def test_an_imported_robot_s_torque_is_estimated_and_said_so(tmp_path):
    robot = import_urdf(write(tmp_path, hunter_like(steering=False)))
    from mtrmap.robots.urdf import estimated_wheel_torque

    assert robot.robot.max_wheel_torque_nm == pytest.approx(
        estimated_wheel_torque(robot.robot)[0], abs=0.01
    )
    assert robot.robot.drive_stiffness_nm_per_rad == pytest.approx(
        300.0 * robot.robot.max_wheel_torque_nm / 20.0, abs=0.05
    )
    assert "max_wheel_torque_nm" in robot.source and "estimated [est]" in robot.source
    kept = robot.source.split("defaults (the Hunter SE's) for")[1].split(";")[0]
    assert "max_wheel_torque_nm" not in kept and "tyre_friction" in kept
