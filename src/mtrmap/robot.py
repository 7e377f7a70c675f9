"""The robot as plain data, and the perception geometry that follows from it (docs/design.md §3).

The default is an AgileX Hunter SE. Every number says where it comes from:

- [spec]   AgileX Hunter SE spec sheet: chassis 820 x 640 x 310 mm, 42 kg, 50 kg payload,
           120 mm ground clearance, climbs 30 deg and 50 mm obstacles unloaded.
- [ros]    AgileX's ROS driver (hunter_ros): wheelbase 0.55 m, track 0.52 m, wheel radius
           0.1375 m, 1:4 drive reduction.
- [paper]  the MTrMap paper: 0.82 x 0.69 x 0.68 m overall with sensors.
- [gazebo] AgileX's Gazebo model of the related Hunter 2.0: tyre friction 0.8.
- [est]    an estimate; the reasoning is in the field's comment.

Another robot is another ``RobotSpec`` (a JSON/YAML file loaded with
:func:`mtrmap.config.load_config`), not new code.

Steering is a separate :class:`SteeringSpec`: the labelling protocol drives straight, and a
``RobotSpec`` is hashed into every dataset and checkpoint, so steering numbers stay out of it.
The drive type is in the ``RobotSpec``: which wheels are driven changes what a robot climbs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mtrmap.drives import DEFAULT_DRIVE, DRIVES, Drive, drive_of
from mtrmap.errors import MtrmapError

# ackermann: front steering, rear-wheel drive (the Hunter SE). skid: every wheel driven, each
# side at its own speed, no steering: it turns by skidding, on the spot if need be (Husky,
# Scout, Jackal, Pioneer 3-AT; ROS's diff_drive_controller drives these too). differential:
# one driven axle and castors: recorded by the importer, not simulated yet. What each means
# for the planner, the follower and the simulation: mtrmap.drives.
# [est] each bogie beam of a six-wheeled robot weighs 0.5 kg, taken from its chassis mass
# (MuJoCo wants mass on a jointed body).
BOGIE_MASS_KG = 0.5


@dataclass(frozen=True)
class RobotSpec:
    """A four- or six-wheeled ground robot: rear-wheel drive with front steering (``drive``
    ackermann, held straight while labelling) or every wheel driven (skid).

    Body frame: x forward, y left, z up, origin at the chassis centre at axle height.
    """

    name: str = "hunter_se"
    length_m: float = 0.82  # [spec][paper] overall length = chassis length
    width_m: float = 0.69  # [paper] overall width, wheels included
    height_m: float = 0.68  # [paper] with sensors
    chassis_width_m: float = 0.64  # [spec]
    chassis_height_m: float = 0.31  # [spec] chassis top above ground: 0.31 m
    ground_clearance_m: float = 0.12  # [spec]
    wheelbase_m: float = 0.55  # [ros]
    track_m: float = 0.52  # [ros]
    wheel_radius_m: float = 0.1375  # [ros]
    # [est] overall width 0.69 = track 0.52 + one tyre width: 0.17 m; tread width ~0.15 m.
    wheel_width_m: float = 0.15
    mass_kg: float = 42.0  # [spec] unloaded
    # [est] hub motors and tyres: rear (driven, with motor) 4.5 kg each, front 2.5 kg each.
    rear_wheel_mass_kg: float = 4.5
    front_wheel_mass_kg: float = 2.5
    # [est] lidar + computer + mount that make the paper's robot 0.68 m tall; mass 4 kg at
    # 0.5 m above ground, on top of the 42 kg.
    sensor_mass_kg: float = 4.0
    sensor_height_m: float = 0.50
    # [est] battery and drive electronics sit behind the centre: body COM 5 cm behind the
    # middle, 0.2 m above ground.
    com_offset_x_m: float = -0.05
    com_height_m: float = 0.20
    tyre_friction: float = 0.8  # [gazebo]
    # [est] per rear wheel, after the 1:4 reduction: enough for the spec's 30 deg climb with
    # margin (42 kg x g x sin 30 x 0.1375 m / 2 wheels = 14 N m), i.e. ~5 N m at the motor.
    max_wheel_torque_nm: float = 20.0
    # [est] the rear hub motors run a PI speed loop, modelled as stiffness on the integrated
    # wheel angle plus damping on wheel speed. With zero command the loop holds the wheels
    # (a brake up to max_wheel_torque_nm); the unpowered front wheels roll freely. The
    # gains make the drive reach 0.2 m/s within ~0.1 s on flat ground.
    drive_stiffness_nm_per_rad: float = 300.0
    drive_damping_nm_s: float = 5.0
    drive: str = DEFAULT_DRIVE  # one of DRIVES (above); the Hunter SE steers its front wheels
    # 2: a front and a rear axle. 3: a middle axle too, midway between them, its wheels as
    # heavy as the rear ones (six-wheeled skid robots).
    wheels_per_side: int = 2
    # Three wheels a side only: each side's front and middle wheels ride on a bogie, a beam
    # pivoted midway between them (within +-20 deg), so both keep their load over an edge; a
    # rocker-bogie's rocker is held rigid. False: all six wheels on the rigid chassis.
    bogie: bool = False

    def __post_init__(self) -> None:
        drive_of(self.drive)  # a drive it knows
        if self.wheels_per_side not in (2, 3):
            raise MtrmapError(f"robot wheels_per_side must be 2 or 3, got {self.wheels_per_side}")
        if self.bogie and self.wheels_per_side != 3:
            raise MtrmapError("robot bogie needs wheels_per_side 3 (front and middle on it)")
        if self.wheels_per_side == 3 and self.drivetrain.steered:
            raise MtrmapError(
                "robot wheels_per_side 3 needs drive skid (or differential): an Ackermann "
                "robot has a steered front axle and a driven rear one"
            )
        positive = ("length_m", "width_m", "wheelbase_m", "track_m", "wheel_radius_m", "mass_kg")
        for name in positive:
            if not getattr(self, name) > 0:
                raise MtrmapError(f"robot {name} must be positive, got {getattr(self, name)}")
        if not self.body_mass_kg - self.bogie_mass_kg > 0:
            raise MtrmapError(
                f"robot mass_kg {self.mass_kg} leaves no mass for the chassis once its wheels "
                f"({len(self.wheels)}: front_wheel_mass_kg {self.front_wheel_mass_kg}, "
                f"rear_wheel_mass_kg {self.rear_wheel_mass_kg}"
                + (f", and two {BOGIE_MASS_KG} kg bogies" if self.bogie else "")
                + ") are taken out; give the whole robot's mass"
            )
        if self.wheelbase_m >= self.length_m:
            raise MtrmapError("robot wheelbase must be shorter than its length")
        if self.track_m + self.wheel_width_m > self.width_m + 1e-9:
            raise MtrmapError("robot track + wheel width must fit in its overall width")

    @property
    def drivetrain(self) -> Drive:
        """The drive's object (:mod:`mtrmap.drives`): what a planner, follower and simulation
        ask of the drive type, never compared by name."""
        return drive_of(self.drive)

    @property
    def wheels(self) -> tuple[str, ...]:
        """Every wheel's name, front to rear, left before right: the order of the MJCF's wheel
        actuators and so of ``data.ctrl``."""
        axles = ("front", "middle", "rear") if self.wheels_per_side == 3 else ("front", "rear")
        return tuple(f"{axle}_{side}" for axle in axles for side in ("left", "right"))

    @property
    def driven_wheels(self) -> tuple[str, ...]:
        """The wheels with a motor (of :attr:`wheels`): all of a skid robot's, else the rear."""
        return self.drivetrain.driven_wheels(self)

    def axle_x_m(self, wheel: str) -> float:
        """The body-frame x (m) of ``wheel``'s axle: +-wheelbase / 2, 0 for a middle one."""
        axle = wheel.split("_")[0]
        return {"front": 1.0, "middle": 0.0, "rear": -1.0}[axle] * self.wheelbase_m / 2

    def require_simulated(self) -> None:
        """Refuse a drive type the simulation cannot drive yet."""
        if not self.drivetrain.simulated:
            simulated = [d.name for d in DRIVES.values() if d.simulated]
            raise MtrmapError(
                f"robot {self.name!r} has a {self.drive} drive; the simulation drives "
                f"{' and '.join(simulated)} robots so far"
            )

    @property
    def uni_patch_centre_u_m(self) -> float:
        """Centre of the uni-directional (teacher) patch along the heading, metres: -L/2, where
        the robot's centre is when its front centre reaches the target cell (docs/design.md §3)."""
        return -self.length_m / 2

    @property
    def body_mass_kg(self) -> float:
        """Chassis mass without wheels (kg)."""
        rear = (self.wheels_per_side - 1) * self.rear_wheel_mass_kg  # a middle pair weighs as much
        return self.mass_kg - 2 * (rear + self.front_wheel_mass_kg)

    @property
    def bogie_mass_kg(self) -> float:
        """The two bogie beams' mass (kg), part of :attr:`body_mass_kg`; 0 without bogies."""
        return 2 * BOGIE_MASS_KG if self.bogie else 0.0


# Fields added after datasets and checkpoints were first made; at these values a record leaves
# them out (:func:`robot_record_dict`), so the records and checksums of older ones still match.
_LATER_FIELDS = {"wheels_per_side": 2, "bogie": False}


def robot_record_dict(robot: RobotSpec) -> dict:
    """``robot`` as a dict for a record that is compared or hashed (a dataset's plan, a model's
    robot file, a cache key): its fields, less those of :data:`_LATER_FIELDS` at their
    defaults. Reading it back (``from_dict``) gives ``robot`` again."""
    from mtrmap.config import to_dict

    record = to_dict(robot)
    for name, default in _LATER_FIELDS.items():
        if record.get(name) == default:
            del record[name]
    return record


def circumcircle_radius(resolution_m: float) -> float:
    """Radius r of a cell's circumcircle: res * sqrt(2) / 2 (docs/design.md §3)."""
    return resolution_m * math.sqrt(2) / 2


def uni_patch_extent(robot: RobotSpec, resolution_m: float) -> tuple[float, float, float, float]:
    """(u_min, u_max, v_min, v_max) in metres of the area swept while the front centre crosses
    the circumcircle, in the heading frame (u forward, v left, origin at the cell centre)."""
    r = circumcircle_radius(resolution_m)
    return -r - robot.length_m, r, -robot.width_m / 2, robot.width_m / 2


def sweep_reach(robot: RobotSpec, resolution_m: float) -> float:
    """The farthest |dx| or |dy| (m) from its cell that any of the 8 headings' sweeps
    (:func:`uni_patch_extent`) reaches: what the student's receptive field must cover."""
    u0, u1, v0, v1 = uni_patch_extent(robot, resolution_m)
    return max(
        max(abs(u * math.cos(t) - v * math.sin(t)), abs(u * math.sin(t) + v * math.cos(t)))
        for t in (k * math.pi / 4 for k in range(8))
        for u in (u0, u1)
        for v in (v0, v1)
    )


# The shipped student's receptive field (45 cells at 0.04 m: 0.9 m from a cell to its edge)
# covers the Hunter SE's farthest sweep (0.848 m) with this to spare; another robot's student
# gets at least the same (:func:`receptive_field_for`).
RECEPTIVE_MARGIN_M = 45 / 2 * 0.04 - 0.8482842712474619


def receptive_field_for(robot: RobotSpec, resolution_m: float) -> int:
    """The smallest odd receptive field (cells) whose half side reaches the robot's farthest
    sweep (:func:`sweep_reach`) plus :data:`RECEPTIVE_MARGIN_M`: 45 for the Hunter SE at 0.04 m."""
    cells = 2 * (sweep_reach(robot, resolution_m) + RECEPTIVE_MARGIN_M) / resolution_m
    n = math.ceil(cells - 1e-6)
    return n if n % 2 else n + 1


# The paper's teacher patch (27 cells at 0.04 m: 1.08 m) holds the Hunter SE's sweep (0.877 m
# along the heading) with this to spare; another robot's teacher gets the same
# (:func:`teacher_patch_for`).
TEACHER_MARGIN_M = 27 * 0.04 - (0.82 + 0.04 * math.sqrt(2))
# The token patch of the tiny, release and robot presets' teachers (5 x 5 cells a token).
PRESET_TOKEN_PATCH = 5


def teacher_patch_for(robot: RobotSpec, resolution_m: float, token_patch: int = 1) -> int:
    """The smallest teacher patch (cells) that holds the robot's sweep (:func:`uni_patch_extent`)
    plus :data:`TEACHER_MARGIN_M` and whose encoding (``patch - 2`` cells) ``token_patch``
    divides: 27 for the Hunter SE at 0.04 m."""
    u0, u1, v0, v1 = uni_patch_extent(robot, resolution_m)
    n = math.ceil((max(u1 - u0, v1 - v0) + TEACHER_MARGIN_M) / resolution_m - 1e-6)
    while (n - 2) % token_patch:
        n += 1
    return n


def uni_patch_reach(robot: RobotSpec, size: int, resolution_m: float) -> float:
    """Farthest distance (m) from a sample's cell centre that its uni-directional patch of
    ``size`` cells reaches, at any heading: the patch centre's offset plus its half diagonal."""
    return abs(robot.uni_patch_centre_u_m) + (size - 1) / 2 * resolution_m * math.sqrt(2)


def check_patch_sizes(
    robot: RobotSpec, resolution_m: float, uni: int | None = None, multi: int | None = None
) -> None:
    """Refuse patch sizes too small to hold the robot's sweep (docs/design.md §3); ``None``
    skips that patch.

    The uni patch (``uni`` x ``uni`` cells, the teacher's ``patch_cells``, centred at
    :attr:`RobotSpec.uni_patch_centre_u_m`) must span the sweep's length
    and width; the multi patch (``multi`` cells, the student's receptive field, centred on the
    cell) must reach the farthest
    point any of the 8 sweeps reaches behind the cell.
    """
    u0, u1, v0, v1 = uni_patch_extent(robot, resolution_m)
    side = math.inf if uni is None else uni * resolution_m
    if side < (u1 - u0) or side < (v1 - v0):
        raise MtrmapError(
            f"uni-directional patch of {uni} cells ({side:.2f} m) cannot hold the robot's "
            f"{u1 - u0:.2f} x {v1 - v0:.2f} m sweep at {resolution_m} m; use a larger patch"
        )
    if multi is None:
        return
    reach = sweep_reach(robot, resolution_m)
    half = (multi / 2) * resolution_m  # from the cell centre to the patch's outer edge
    if half < reach:
        raise MtrmapError(
            f"multi-directional patch of {multi} cells reaches {half:.2f} m but the sweeps "
            f"reach {reach:.2f} m from the cell; use a larger patch (a student's receptive "
            f"field of {receptive_field_for(robot, resolution_m)} cells covers this robot)"
        )


@dataclass(frozen=True)
class SteeringSpec:
    """Front-wheel Ackermann steering of a :class:`RobotSpec` (used by driving, not labelling).

    The steering angle is the *centre* (bicycle-model) angle: the angle of a virtual front wheel
    midway between the two real ones. The inner wheel turns more, the outer less, both
    derived from it by Ackermann geometry (:meth:`wheel_angles`). The turning radius
    is that of the rear-axle centre, R = wheelbase / tan(max_steer); the chassis centre (the
    body origin, the point a driven path describes) turns on hypot(R, wheelbase / 2).

    Sources, as in :class:`RobotSpec`:

    - [ros] AgileX's ROS 2 driver (agilexrobotics/hunter_ros2,
      hunter_base/include/hunter_base/hunter_params.hpp, ``HunterSEParams``):
      ``max_steer_angle_central = 0.384`` rad (22.0 deg), "max central angle", beside the
      same wheelbase 0.55 m and track 0.52 m as :class:`RobotSpec`. The same struct's
      ``max_steer_angle = 0.283`` rad carries the Hunter 2.0's comment ("0.75 for inner
      wheel") and cannot be an inner-wheel angle below a 0.384 rad centre angle, so it is not
      used. The Hunter SE spec sheet (as reproduced in TrossenRobotics/agilex_hunter_se_docs,
      specifications.rst) lists no steering angle or turning radius.
    - [est] steering rate: not published; a geared steering motor that reaches full lock
      from straight in ~0.4 s.
    """

    # [ros] centre angle at full lock: 0.384 rad.
    max_steer_deg: float = 22.0
    # [ros] derived: 0.55 m / tan(22.0 deg) = 1.361 m at the rear-axle centre.
    min_turning_radius_m: float = 1.36
    steer_rate_deg_s: float = 60.0  # [est] see above
    # [est] the steering servo: stiffness and damping on each wheel's steering angle, torque
    # limit. Measured at full lock on flat ground: each wheel within 0.05 deg of its angle.
    steer_stiffness_nm_per_rad: float = 100.0
    steer_damping_nm_s: float = 4.0
    max_steer_torque_nm: float = 30.0

    def __post_init__(self) -> None:
        if not 0 < self.max_steer_deg < 60:
            raise MtrmapError(
                f"steering max_steer_deg must be in (0, 60), got {self.max_steer_deg}"
            )
        positive = (
            "min_turning_radius_m",
            "steer_rate_deg_s",
            "steer_stiffness_nm_per_rad",
            "max_steer_torque_nm",
        )
        for name in positive:
            if not getattr(self, name) > 0:
                raise MtrmapError(f"steering {name} must be positive, got {getattr(self, name)}")

    @property
    def max_steer_rad(self) -> float:
        return math.radians(self.max_steer_deg)

    def check(self, robot: RobotSpec) -> None:
        """Refuse a steering spec whose turning radius does not follow from the robot's
        wheelbase (R = wheelbase / tan(max_steer), within 2 %)."""
        radius = robot.wheelbase_m / math.tan(self.max_steer_rad)
        if abs(radius - self.min_turning_radius_m) > 0.02 * radius:
            raise MtrmapError(
                f"steering: {self.max_steer_deg:g} deg on a {robot.wheelbase_m} m wheelbase "
                f"turns on {radius:.3f} m, not the {self.min_turning_radius_m} m given; fix "
                "one of them"
            )

    def centre_turning_radius_m(self, robot: RobotSpec) -> float:
        """Smallest radius (m) the chassis centre (body origin) turns on."""
        return math.hypot(self.min_turning_radius_m, robot.wheelbase_m / 2)

    def wheel_angles(self, steer_rad: float, robot: RobotSpec) -> tuple[float, float]:
        """(left, right) front-wheel angles (rad, + = left) for the centre angle ``steer_rad``
        (clipped to the limit), so that both wheels turn about one point on the rear-axle line."""
        limit = self.max_steer_rad
        t = math.tan(min(max(steer_rad, -limit), limit))
        length, half_track = robot.wheelbase_m, robot.track_m / 2
        return (
            math.atan2(length * t, length - half_track * t),
            math.atan2(length * t, length + half_track * t),
        )


HUNTER_SE_STEERING = SteeringSpec()
