"""The MuJoCo scene: a terrain height field and the robot, generated from their specs.

The model is generated as MJCF text from :class:`~mtrmap.robot.RobotSpec` and
:class:`~mtrmap.sim.config.PhysicsConfig` (never a hand-edited file), compiled once per
terrain, and re-used for every sample on that terrain.

Collision filtering (contype / conaffinity bits): wheels touch the terrain height field; the
chassis touches it too (or, with ``chassis_pool > 1``, a coarse max-pooled copy); the robot's
parts never collide with each other.

Two scenes come from one builder. The *labelling* scene (``steering=None``, what rollouts use)
holds the front wheels straight, as the labelling protocol drives straight. A *drive* scene
(``steering=SteeringSpec``) adds a steering hinge with a position servo above each front
wheel; :meth:`TerrainScene.drive_command` turns one (speed, steering angle) command into the
two Ackermann wheel angles and the two rear-wheel speeds. The labelling scene's MJCF text does
not depend on the steering code (a test pins its compiled content).

A skid-steer robot (:data:`mtrmap.drives.SKID`) has a speed loop on every wheel and no
steering: its labelling and drive scenes are one, and :meth:`TerrainScene.drive_command`
reads its second value as a yaw rate, run as one speed per side.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import maximum_filter

from mtrmap.errors import missing_extra
from mtrmap.grid import ElevationMap
from mtrmap.robot import BOGIE_MASS_KG, RobotSpec, SteeringSpec
from mtrmap.sim.config import PhysicsConfig

STEER_JOINTS = ("front_left_steer", "front_right_steer")
# [est] drive scene only: each steering knuckle weighs 0.1 kg (added to the 46 kg; MuJoCo wants
# mass on a jointed body), and the steering joint carries the steering motor's inertia seen
# through its reduction, which also keeps the stiff servo stable at the 8 ms step.
_KNUCKLE_MASS_KG = 0.1
_STEER_ARMATURE_KG_M2 = 0.05
# A bogie (its mass: mtrmap.robot.BOGIE_MASS_KG) tilts within +-20 deg, MRover's bogie limit.
_BOGIE_RANGE_RAD = math.radians(20)


def import_mujoco():
    try:
        import mujoco
    except ImportError as err:  # pragma: no cover - mujoco is a core dependency
        raise missing_extra("mujoco", "sim") from err
    return mujoco


@dataclass(frozen=True)
class HeightField:
    """Terrain heights laid out for MuJoCo: vertices at cell centres, row 0 at the lowest y.

    Attributes:
        heights: (rows, cols) metres, NaN-free.
        centre: map-frame (x, y) of the field's centre (m); half_size: (rx, ry) (m).
        z_min, z_range: the field spans z_min .. z_min + z_range (m).
    """

    heights: np.ndarray
    centre: tuple[float, float]
    half_size: tuple[float, float]
    z_min: float
    z_range: float

    @classmethod
    def from_map(cls, emap: ElevationMap, pool: int = 1) -> HeightField:
        """The field of ``emap``, optionally max-pooled by ``pool`` (a conservative copy)."""
        h = np.asarray(emap.heights, np.float64)
        if pool > 1:
            # Vertices sit every `pool` cells; each takes the max over the `pool + 1` cells
            # around it, so a peak between two vertices is in both windows and the
            # interpolated coarse surface is never below it.
            h = maximum_filter(h, size=pool + 1, mode="nearest")[
                pool // 2 :: pool, pool // 2 :: pool
            ]
        rows, cols = h.shape
        step = emap.resolution * pool
        x0, x1, y0, y1 = emap.extent
        first = emap.resolution * (pool // 2 + 0.5)
        cx = x0 + first + (cols - 1) * step / 2
        cy = y0 + first + (rows - 1) * step / 2
        z_min = float(h.min())
        z_range = max(float(h.max()) - z_min, 1e-3)
        return cls(h, (cx, cy), ((cols - 1) * step / 2, (rows - 1) * step / 2), z_min, z_range)

    def normalised(self) -> np.ndarray:
        """Row-major data in [0, 1], as MuJoCo's ``hfield_data`` expects."""
        return ((self.heights - self.z_min) / self.z_range).astype(np.float32).ravel()


def _box_inertia(mass: float, sx: float, sy: float, sz: float) -> np.ndarray:
    return mass / 12 * np.array([sy**2 + sz**2, sx**2 + sz**2, sx**2 + sy**2])


def body_inertial(robot: RobotSpec) -> tuple[np.ndarray, float, np.ndarray]:
    """(COM in body frame, mass, diagonal inertia) of chassis + sensor payload.

    Body frame origin is at axle height, so heights above ground are shifted by the wheel radius.
    """
    r = robot.wheel_radius_m
    m_body = robot.body_mass_kg - robot.bogie_mass_kg  # the bogies are bodies of their own
    m_sensor = robot.sensor_mass_kg
    body_com = np.array([robot.com_offset_x_m, 0.0, robot.com_height_m - r])
    sensor_com = np.array([0.0, 0.0, robot.sensor_height_m - r])
    mass = m_body + m_sensor
    com = (m_body * body_com + m_sensor * sensor_com) / mass
    chassis_h = robot.chassis_height_m - robot.ground_clearance_m
    inertia = _box_inertia(m_body, robot.length_m, robot.chassis_width_m, chassis_h)
    for m, p in ((m_body, body_com), (m_sensor, sensor_com)):
        d = p - com
        inertia = inertia + m * np.array(
            [d[1] ** 2 + d[2] ** 2, d[0] ** 2 + d[2] ** 2, d[0] ** 2 + d[1] ** 2]
        )
    return com, mass, inertia


def _wheel_xml(robot: RobotSpec, physics: PhysicsConfig, name: str, pos: str | None = None) -> str:
    """One wheel body at its axle position, or at ``pos`` (its parent's frame) when given."""
    front = name.startswith("front")
    left = name.endswith("left")
    damping = 0.0 if name in robot.driven_wheels else 0.02  # free wheels roll with a little drag
    x = robot.axle_x_m(name)
    y = (1 if left else -1) * robot.track_m / 2
    r, w = robot.wheel_radius_m, robot.wheel_width_m
    mass = robot.front_wheel_mass_kg if front else robot.rear_wheel_mass_kg
    inertia = mass * np.array([(3 * r**2 + w**2) / 12, r**2 / 2, (3 * r**2 + w**2) / 12])
    if physics.wheel_geom == "cylinder":
        geom = f'type="cylinder" size="{r} {w / 2}" euler="{math.pi / 2} 0 0"'
    elif physics.wheel_geom == "ellipsoid":
        geom = f'type="ellipsoid" size="{r} {w / 2} {r}"'
    else:
        geom = f'type="sphere" size="{r}"'
    pos = pos or f"{x} {y} 0"
    # a driven wheel's reflected drive inertia; absent at 0 (and on a free wheel), so that the
    # labelling scenes' MJCF stays what the datasets were made with
    driven = name in robot.driven_wheels
    armature = physics.wheel_armature_mass_ratio * robot.mass_kg / len(robot.wheels) * r**2
    armature_attr = f' armature="{armature}"' if driven and armature > 0 else ""
    return f"""
      <body name="{name}" pos="{pos}">
        <joint name="{name}" type="hinge" axis="0 1 0" damping="{damping}"{armature_attr}/>
        <inertial pos="0 0 0" mass="{mass}" diaginertia="{inertia[0]} {inertia[1]} {inertia[2]}"/>
        <geom name="{name}" {geom} contype="0" conaffinity="1" condim="3"
              friction="{robot.tyre_friction} 0.005 0.0001" margin="{physics.contact_margin_m}"/>
      </body>"""


def _steered_wheel_xml(
    robot: RobotSpec, physics: PhysicsConfig, steering: SteeringSpec, name: str
) -> str:
    """A front wheel on a steering knuckle that turns about the vertical through its centre."""
    x = robot.wheelbase_m / 2
    y = (1 if name.endswith("left") else -1) * robot.track_m / 2
    # The inner wheel turns furthest: its angle at full lock bounds the joint (plus a margin).
    limit = max(abs(a) for a in steering.wheel_angles(steering.max_steer_rad, robot)) + 0.05
    wheel = _wheel_xml(robot, physics, name, pos="0 0 0").replace("\n      ", "\n        ")
    i = 1e-4  # kg m^2, a small hub
    return f"""
      <body name="{name}_steer" pos="{x} {y} 0">
        <joint name="{name}_steer" type="hinge" axis="0 0 1" range="{-limit} {limit}"
               armature="{_STEER_ARMATURE_KG_M2}"/>
        <inertial pos="0 0 0" mass="{_KNUCKLE_MASS_KG}" diaginertia="{i} {i} {i}"/>{wheel}
      </body>"""


def _bogie_xml(robot: RobotSpec, physics: PhysicsConfig, side: str) -> str:
    """One side's bogie: a beam pivoted about y midway between the front and middle axles,
    at axle height, carrying those two wheels."""
    x, y = robot.wheelbase_m / 4, (1 if side == "left" else -1) * robot.track_m / 2
    wheels = "".join(
        _wheel_xml(robot, physics, f"{axle}_{side}", pos=f"{sign * x} 0 0")
        for axle, sign in (("front", 1), ("middle", -1))
    ).replace("\n      ", "\n        ")
    i = BOGIE_MASS_KG * (robot.wheelbase_m / 2) ** 2 / 12  # a thin beam, kg m^2
    return f"""
      <body name="bogie_{side}" pos="{x} {y} 0">
        <joint name="bogie_{side}" type="hinge" axis="0 1 0"
               range="{-_BOGIE_RANGE_RAD} {_BOGIE_RANGE_RAD}" damping="1"/>
        <inertial pos="0 0 0" mass="{BOGIE_MASS_KG}" diaginertia="{i} {i} {i}"/>{wheels}
      </body>"""


def _steering_actuators_xml(steering: SteeringSpec) -> str:
    kp, kv = steering.steer_stiffness_nm_per_rad, steering.steer_damping_nm_s
    limit = steering.max_steer_torque_nm
    return "".join(
        f'<position name="{j}" joint="{j}" kp="{kp}" kv="{kv}" forcerange="{-limit} {limit}"/>'
        for j in STEER_JOINTS
    )


def _chassis_xml(robot: RobotSpec, physics: PhysicsConfig, affinity: int) -> str:
    """The chassis as a grid of boxes.

    One box would do geometrically, but a height field tests every prism under a geom's
    bounding box, and a tilted 0.82 m box has a large one; a few smaller boxes cover the same
    volume with far fewer prism tests.
    """
    nx, ny = physics.chassis_segments
    h = robot.chassis_height_m - robot.ground_clearance_m
    z = robot.ground_clearance_m - robot.wheel_radius_m + h / 2
    sx, sy = robot.length_m / nx, robot.chassis_width_m / ny
    boxes = []
    for i in range(nx):
        for j in range(ny):
            x = -robot.length_m / 2 + (i + 0.5) * sx
            y = -robot.chassis_width_m / 2 + (j + 0.5) * sy
            boxes.append(
                f'<geom name="chassis_{i}_{j}" type="box" pos="{x} {y} {z}" '
                f'size="{sx / 2} {sy / 2} {h / 2}" contype="0" conaffinity="{affinity}" '
                'condim="3" friction="0.5 0.005 0.0001"/>'
            )
    return "\n      ".join(boxes)


def scene_xml(
    robot: RobotSpec,
    physics: PhysicsConfig,
    fine: HeightField,
    coarse: HeightField | None,
    steering: SteeringSpec | None = None,
) -> str:
    """The MJCF text of terrain + robot. Height-field data is filled in after compiling.

    ``steering=None`` gives the labelling scene (front wheels held straight); a
    :class:`SteeringSpec` gives a drive scene with steerable front wheels."""
    com, mass, inertia = body_inertial(robot)
    rows, cols = fine.heights.shape
    chassis = _chassis_xml(robot, physics, affinity=1 if coarse is None else 2)
    coarse_asset = coarse_geom = ""
    if coarse is not None:
        crows, ccols = coarse.heights.shape
        coarse_asset = (
            f'<hfield name="coarse" nrow="{crows}" ncol="{ccols}" '
            f'size="{coarse.half_size[0]} {coarse.half_size[1]} {coarse.z_range} 0.5"/>'
        )
        coarse_geom = (
            f'<geom name="terrain_coarse" type="hfield" hfield="coarse" '
            f'pos="{coarse.centre[0]} {coarse.centre[1]} {coarse.z_min}" contype="2" '
            f'conaffinity="0" friction="{robot.tyre_friction} 0.005 0.0001"/>'
        )
    wheels = "".join(
        _steered_wheel_xml(robot, physics, steering, n)
        if steering is not None and n.startswith("front")
        else _wheel_xml(robot, physics, n)
        for n in robot.wheels
        if not (robot.bogie and n.startswith(("front", "middle")))
    )
    if robot.bogie:
        wheels += _bogie_xml(robot, physics, "left") + _bogie_xml(robot, physics, "right")
    # A PI wheel-speed loop: the actuator state integrates the speed command into a reference
    # angle, and the torque is kp (reference - angle) - kd speed, clipped to the motor limit.
    # With zero command it holds the wheel where it is (a brake, up to the torque limit).
    kp, kd = robot.drive_stiffness_nm_per_rad, robot.drive_damping_nm_s
    actuators = "".join(
        f'<general name="{n}" joint="{n}" dyntype="integrator" gainprm="{kp}" '
        f'biastype="affine" biasprm="0 {-kp} {-kd}" '
        f'forcerange="{-robot.max_wheel_torque_nm} {robot.max_wheel_torque_nm}"/>'
        for n in robot.wheels
        if n in robot.driven_wheels
    )
    if steering is not None:
        actuators += _steering_actuators_xml(steering)
    return f"""<mujoco model="mtrmap_{robot.name}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{physics.timestep_s}" integrator="{physics.integrator}"
          solver="{physics.solver}" cone="{physics.cone}" impratio="{physics.impratio}"
          iterations="{physics.iterations}"
          ls_iterations="{physics.ls_iterations}" gravity="0 0 -9.81"/>
  <size memory="8M"/>
  <asset>
    <hfield name="fine" nrow="{rows}" ncol="{cols}"
            size="{fine.half_size[0]} {fine.half_size[1]} {fine.z_range} 0.5"/>
    {coarse_asset}
  </asset>
  <worldbody>
    <geom name="terrain" type="hfield" hfield="fine"
          pos="{fine.centre[0]} {fine.centre[1]} {fine.z_min}" contype="1" conaffinity="0"
          friction="{robot.tyre_friction} 0.005 0.0001"/>
    {coarse_geom}
    <body name="base" pos="0 0 1">
      <freejoint name="root"/>
      <inertial pos="{com[0]} {com[1]} {com[2]}" mass="{mass}"
                diaginertia="{inertia[0]} {inertia[1]} {inertia[2]}"/>
      {chassis}
      <site name="front" pos="{robot.length_m / 2} 0 0"/>{wheels}
    </body>
  </worldbody>
  <actuator>{actuators}</actuator>
</mujoco>"""


class TerrainScene:
    """A compiled MuJoCo model of one terrain with the robot, plus its data buffer.

    Attributes:
        model, data: MuJoCo model and data. elevation: the terrain (map frame).
    """

    def __init__(
        self,
        elevation: ElevationMap,
        robot: RobotSpec,
        physics: PhysicsConfig,
        steering: SteeringSpec | None = None,
    ):
        mujoco = import_mujoco()
        if not np.isfinite(elevation.heights).all():
            elevation = elevation.replace(heights=np.nan_to_num(elevation.heights, nan=0.0))
        self.elevation, self.robot, self.physics = elevation, robot, physics
        self.fine = HeightField.from_map(elevation)
        pool = physics.chassis_pool
        self.coarse = HeightField.from_map(elevation, pool) if pool > 1 else None
        self.chassis_map = (
            _pooled_map(self.coarse, elevation.resolution * pool) if self.coarse else elevation
        )
        if not robot.drivetrain.steered:
            steering = None  # a skid robot steers with its wheel speeds
        if steering is not None:
            steering.check(robot)
        self.steering = steering
        self.model = mujoco.MjModel.from_xml_string(
            scene_xml(robot, physics, self.fine, self.coarse, steering)
        )
        self.model.hfield_data[: self.fine.heights.size] = self.fine.normalised()
        if self.coarse is not None:
            self.model.hfield_data[self.fine.heights.size :] = self.coarse.normalised()
        self.data = mujoco.MjData(self.model)
        self.base_body = self.model.body("base").id
        self.front_site = self.model.site("front").id
        self.steer_ref_rad = 0.0  # the steering servo's reference (centre angle), rad

    def drive_command(self, speed_mps: float, turn: float, dt_s: float) -> None:
        """Command a drive scene for ``dt_s`` seconds: ``speed_mps`` and ``turn``, a centre
        steering angle (rad, + = left) for an Ackermann robot, a yaw rate (rad/s, + = left)
        for a skid robot.

        Ackermann: the speed is the rear-axle centre's; the steering angle is clipped to the
        limit and slewed at the steering rate. The front wheels get their Ackermann angles;
        each rear wheel the speed of its own circle about the turn centre (an electronic
        differential [est]: the two rear hub motors have separate speed loops), fed to the PI
        speed loop of the labelling scene.

        Skid: the speed is the body centre's; each side's wheels run at speed -+ yaw rate x
        track / 2 (the differential-drive model; the wheels slip sideways as the robot turns,
        so the body turns slower than commanded, and the follower's feedback makes it up).
        """
        if not self.robot.drivetrain.steered:
            side = turn * self.robot.track_m / 2
            left = (speed_mps - side) / self.robot.wheel_radius_m
            right = (speed_mps + side) / self.robot.wheel_radius_m
            self.data.ctrl[:] = [left, right] * self.robot.wheels_per_side  # wheel order
            return
        self._ackermann_command(speed_mps, turn, dt_s)

    def _ackermann_command(self, speed_mps: float, steer_rad: float, dt_s: float) -> None:
        spec = self.steering
        if spec is None:
            raise ValueError("drive_command needs a scene built with a SteeringSpec")
        target = min(max(steer_rad, -spec.max_steer_rad), spec.max_steer_rad)
        step = math.radians(spec.steer_rate_deg_s) * dt_s
        self.steer_ref_rad += min(max(target - self.steer_ref_rad, -step), step)
        left, right = spec.wheel_angles(self.steer_ref_rad, self.robot)
        # Rear wheel i runs on radius R -+ track/2 about the turn centre, R = L / tan(steer).
        spread = self.robot.track_m / 2 * math.tan(self.steer_ref_rad) / self.robot.wheelbase_m
        wheel = speed_mps / self.robot.wheel_radius_m
        ctrl = self.data.ctrl
        ctrl[0], ctrl[1] = wheel * (1 - spread), wheel * (1 + spread)  # rear_left, rear_right
        ctrl[2], ctrl[3] = left, right


def _pooled_map(field: HeightField, resolution: float) -> ElevationMap:
    """The coarse height field as an ElevationMap (cell centres at its vertices)."""
    rows, cols = field.heights.shape
    origin = (
        field.centre[0] - field.half_size[0] - resolution / 2,
        field.centre[1] - field.half_size[1] - resolution / 2,
    )
    return ElevationMap.from_array(field.heights, resolution, origin)
