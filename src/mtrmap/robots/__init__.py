"""Robot description files: ``robot.yaml``, written by hand or imported from a URDF (issue 31).

A robot file holds what mtrmap needs of a robot, in these sections:

- ``robot``: the body (:class:`~mtrmap.robot.RobotSpec`: sizes, masses, wheels, drive torque,
  and its ``drive``: ``ackermann``, front steering and rear drive, or ``skid``, every wheel
  driven and turning on the spot; ``differential``, one driven axle on castors, is recorded
  but not simulated yet), metres, kilograms, newton metres;
- ``steering``: the front-wheel steering of an Ackermann robot
  (:class:`~mtrmap.robot.SteeringSpec`: angle limit, turning radius, servo), degrees and
  metres; only an Ackermann robot has one;
- ``sensors``: the lidar, a preset or a file, and where it sits on the body
  (:class:`SensorSpec`); a file without it has its lidar on top of the body centre
  (:func:`default_sensors`). The lidar simulation, ``scan``,
  ``navigate``, the training's lidar views and the ROS 2 sim read it;
- ``motion``: the follower's speeds, and for a robot that turns on the spot its yaw rate and
  the radius it drives arcs on (:class:`MotionSpec`); a file without it has the stated
  default (:func:`default_motion`);
- ``source``: where the numbers came from (the URDF's path and what was defaulted).

A file is complete or refused (:func:`load_robot`): a field it leaves out would be the Hunter
SE's, so it is an error naming it, but for the layout's stated defaults and the sensors'. An
unknown field, a value of the wrong type or out of range is refused with the field named
(:func:`mtrmap.config.from_dict`). The Hunter SE's own file is shipped:
:data:`HUNTER_SE_FILE`, and reading it gives exactly the defaults the simulation has always
used.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import warnings
from dataclasses import dataclass, field, fields
from pathlib import Path

import yaml

from mtrmap.config import from_dict, read_config_file, require, save_config, to_dict
from mtrmap.drives import DRIVES
from mtrmap.errors import MtrmapError
from mtrmap.fsutil import atomic_write_bytes
from mtrmap.robot import RobotSpec, SteeringSpec, robot_record_dict

HUNTER_SE_FILE = Path(__file__).with_name("hunter_se.yaml")
_HUNTER_WHEELBASE = RobotSpec().wheelbase_m
# A robot file without a sensors section: one lidar on top of the body centre, its optical
# centre half a housing (a VLP-16's sits 37.7 mm above the base of its 71.7 mm housing) under
# the robot's overall height where that includes the lidar (the Hunter SE's 0.68 m: 0.645 m),
# and never lower than half a housing above the chassis top (the Scout Mini's height is its
# chassis': 0.286 m).
LIDAR_BELOW_TOP_M = 0.035


@dataclass(frozen=True)
class SensorSpec:
    """The robot's lidar: its model and where it sits on the body (the ``sensors`` section).

    Attributes:
        lidar: a preset (``vlp16``, ``os1-32``) or a YAML/JSON file of
            :class:`~mtrmap.sensing.lidar.SpinningLidar` fields (a relative path is the
            robot file's folder's).
        x_m, y_m: the optical centre ahead of and left of the robot centre (body frame, m).
        z_m: the optical centre above the ground under the robot centre (m).
        roll_deg, pitch_deg: the sensor's tilt on the body (deg).
    """

    lidar: str = "vlp16"
    x_m: float = 0.0
    y_m: float = 0.0
    z_m: float = 0.645
    roll_deg: float = 0.0
    pitch_deg: float = 0.0

    def __post_init__(self) -> None:
        require(self, x_m="(-inf, inf)", y_m="(-inf, inf)", roll_deg="[-90, 90]",
                pitch_deg="[-90, 90]")  # fmt: skip
        if not (math.isfinite(self.z_m) and self.z_m > 0):
            raise MtrmapError(
                f"robot file sensors.z_m is {self.z_m:g} m: the lidar must sit above the "
                "ground (z_m > 0, its optical centre's height above the ground under the "
                "robot centre)"
            )

    def check(self, robot: RobotSpec) -> None:
        """Refuse a lidar inside the chassis (a box of the robot's length and chassis width
        from its ground clearance to its chassis height), where it would see only the
        chassis."""
        inside = (abs(self.x_m) < robot.length_m / 2 and abs(self.y_m) < robot.chassis_width_m / 2
                  and robot.ground_clearance_m < self.z_m < robot.chassis_height_m)  # fmt: skip
        if inside:
            raise MtrmapError(
                f"robot file sensors: the lidar at x {self.x_m:g}, y {self.y_m:g}, z "
                f"{self.z_m:g} m is inside the chassis (x within +-{robot.length_m / 2:g}, y "
                f"within +-{robot.chassis_width_m / 2:g}, z between ground_clearance_m "
                f"{robot.ground_clearance_m:g} and chassis_height_m {robot.chassis_height_m:g}):"
                " mount it on top (z_m above chassis_height_m) or outside the body"
            )


def default_sensors(robot: RobotSpec) -> SensorSpec:
    """The sensors of a robot file that has none (:data:`LIDAR_BELOW_TOP_M`)."""
    top = max(robot.height_m - LIDAR_BELOW_TOP_M, robot.chassis_height_m + LIDAR_BELOW_TOP_M)
    return SensorSpec(z_m=round(top, 6))


# A robot file without a motion section: the cruise speed the loop was built and measured at
# (0.5 m/s), backward at the labelling protocol's 0.2 m/s (the speed its labels were driven at);
# a robot that turns on the spot asks for at most the yaw rate at which each side runs 10 %
# faster than the cruise speed across its track, and plans its arcs no tighter than twice its
# track (the inner side then at a quarter of the outer's speed: a skid robot's wheels slip
# less the wider the arc) [est].
DEFAULT_SPEED_MPS, DEFAULT_REVERSE_SPEED_MPS = 0.5, 0.2
# Plans turn no tighter than this times the robot's smallest turn, so that a path follower
# that lags a little (pure pursuit cuts corners) still has steering left to stay on the path.
TURNING_MARGIN = 1.25
SIDE_SPEED_OVER_CRUISE, ARC_RADIUS_OVER_TRACK = 1.1, 2.0


@dataclass(frozen=True)
class MotionSpec:
    """How fast the follower drives the robot and how it turns (the ``motion`` section).

    Attributes:
        speed_mps: cruise speed forward (m/s), the follower's (mtrmap drive, navigate, the
            ROS 2 follower); the loop and its labels were measured at 0.5 m/s.
        reverse_speed_mps: speed backward (m/s), on a path's reversing parts.
        yaw_rate_deg_s: robots that turn on the spot (skid, differential): the largest yaw
            rate the follower asks for, driving or turning on the spot (deg/s); none for an
            Ackermann robot, whose steering limits its turns.
        turning_radius_m: robots that turn on the spot: the smallest radius the chassis
            centre turns on while driving, which plans are drawn with (times the planner's
            margin); none for an Ackermann robot (its steering section gives it).
    """

    speed_mps: float = DEFAULT_SPEED_MPS
    reverse_speed_mps: float = DEFAULT_REVERSE_SPEED_MPS
    yaw_rate_deg_s: float | None = None
    turning_radius_m: float | None = None

    def __post_init__(self) -> None:
        require(self, speed_mps="(0, 5]", reverse_speed_mps="(0, 5]")
        if self.yaw_rate_deg_s is not None:
            require(self, yaw_rate_deg_s="(0, 360]")
        if self.turning_radius_m is not None:
            require(self, turning_radius_m="(0, 100]")

    def check(self, robot: RobotSpec) -> None:
        """Refuse the turning fields on an Ackermann robot, or without them on another."""
        turning = {"yaw_rate_deg_s": self.yaw_rate_deg_s, "turning_radius_m": self.turning_radius_m}
        if robot.drivetrain.steered:
            given = [k for k, v in turning.items() if v is not None]
            if given:
                raise MtrmapError(
                    f"robot file motion: {', '.join(given)} are for robots that turn on the "
                    f"spot; robot {robot.name!r} has {robot.drive} steering, whose steering "
                    "section sets its turns: drop them"
                )
            return
        missing = [k for k, v in turning.items() if v is None]
        if missing:
            raise MtrmapError(
                f"robot file motion leaves out {', '.join(missing)}: a {robot.drive} robot "
                "turns on the spot and needs its yaw rate (deg/s) and the smallest radius it "
                "drives arcs on (m)"
            )


def default_motion(robot: RobotSpec) -> MotionSpec:
    """The motion of a robot file that has none (:data:`DEFAULT_SPEED_MPS` and the rule above
    it)."""
    if robot.drivetrain.steered:
        return MotionSpec()
    side = SIDE_SPEED_OVER_CRUISE * DEFAULT_SPEED_MPS
    return MotionSpec(
        yaw_rate_deg_s=round(math.degrees(2 * side / robot.track_m), 1),
        turning_radius_m=round(ARC_RADIUS_OVER_TRACK * robot.track_m, 4),
    )


@dataclass(frozen=True)
class RobotFile:
    """A robot as a ``robot.yaml`` holds it (module docstring)."""

    robot: RobotSpec = field(default_factory=RobotSpec)
    steering: SteeringSpec = field(default_factory=SteeringSpec)
    sensors: SensorSpec | None = None  # None: default_sensors(robot), a lidar on top
    motion: MotionSpec | None = None  # None: default_motion(robot)
    source: str = ""

    def __post_init__(self) -> None:
        self.lidar_mount().check(self.robot)
        self.motion_limits().check(self.robot)
        if self.robot.drivetrain.steered:
            if self.steering == SteeringSpec() and self.robot.wheelbase_m != _HUNTER_WHEELBASE:
                # steering left at the Hunter SE's: its angle, the turning radius of this body
                radius = self.robot.wheelbase_m / math.tan(self.steering.max_steer_rad)
                steering = dataclasses.replace(self.steering, min_turning_radius_m=radius)
                object.__setattr__(self, "steering", steering)
            self.steering.check(self.robot)

    @property
    def drive(self) -> str:
        return self.robot.drive

    def lidar_mount(self) -> SensorSpec:
        """The robot's lidar and its mount: the file's ``sensors``, or the stated default."""
        return self.sensors if self.sensors is not None else default_sensors(self.robot)

    def motion_limits(self) -> MotionSpec:
        """The robot's speeds and turns: the file's ``motion``, or the stated default."""
        return self.motion if self.motion is not None else default_motion(self.robot)

    @property
    def centre_turning_radius_m(self) -> float:
        """The smallest radius (m) the chassis centre turns on while driving: an Ackermann
        robot's steering's, another's ``motion.turning_radius_m``."""
        if self.robot.drivetrain.steered:
            return self.steering.centre_turning_radius_m(self.robot)
        return float(self.motion_limits().turning_radius_m)

    @property
    def planning_radius_m(self) -> float:
        """The turning radius paths are planned with: :attr:`centre_turning_radius_m` times
        :data:`TURNING_MARGIN`."""
        return TURNING_MARGIN * self.centre_turning_radius_m

    def require_simulated(self) -> None:
        self.robot.require_simulated()

    def same_robot(self, other: RobotFile) -> bool:
        """Whether ``other`` describes the same robot: every number of the body, its drive
        and (for an Ackermann robot) its steering; the ``source`` text does not count."""
        if to_dict(self.robot) != to_dict(other.robot):
            return False
        steered = self.robot.drivetrain.steered
        return not steered or to_dict(self.steering) == to_dict(other.steering)


def robot_from_dict(values: dict, where: str) -> RobotFile:
    """A :class:`RobotFile` from its dict. A top-level ``drive`` (files of mtrmap 0.5's
    ``robot import``) is read as the robot's."""
    values = dict(values)
    if "drive" in values:
        if not isinstance(values.get("robot", {}), dict):
            raise MtrmapError(f"{where}: robot must be a mapping of RobotSpec fields")
        values["robot"] = {**values.get("robot", {}), "drive": values.pop("drive")}
    return from_dict(RobotFile, values, where=where)


SECTIONS = ("robot", "steering", "sensors", "motion", "source")  # none: a bare RobotSpec file


# RobotSpec fields a file may leave out: the body's layout, whose defaults are stated (two axles,
# no bogies) and are nobody's numbers. Every other field is the robot's own.
LAYOUT_DEFAULTS = ("wheels_per_side", "bogie")


def load_robot(path: str | Path) -> RobotFile:
    """Read a ``robot.yaml`` (or JSON), or a bare ``RobotSpec`` file (its fields at the top,
    as ``mtrmap simulate --robot`` took before robot files); MtrmapError naming the file and
    field if it is wrong.

    A file is complete or refused: a ``RobotSpec`` field it leaves out (but the layout's,
    :data:`LAYOUT_DEFAULTS`), or a steered robot's ``SteeringSpec`` field, would silently be
    the Hunter SE's, so it is an error that names them.
    """
    if not Path(path).is_file():
        raise MtrmapError(f"robot file {path} does not exist (make one with mtrmap robot import)")
    values = read_config_file(path)
    bare = bool(values) and not set(values) & set(SECTIONS)
    if bare:
        values = {"robot": values}
    _refuse_partial_motion(values, path)
    robot = robot_from_dict(values, where=str(path))  # unknown or bad fields first
    _refuse_missing(_given_sections(values), robot, path, bare)
    return robot


def _refuse_partial_motion(values: dict, path) -> None:
    """A motion section is whole: both speeds, and for a robot that turns on the spot its yaw
    rate and arc radius (an unknown drive is left to the robot section's check)."""
    motion = values.get("motion")
    if not isinstance(motion, dict):
        return
    drive = DRIVES.get(str((values.get("robot") or {}).get("drive", values.get("drive"))))
    needed = ["speed_mps", "reverse_speed_mps"]
    if drive is not None and not drive.steered:
        needed += ["yaw_rate_deg_s", "turning_radius_m"]
    missing = [f"motion.{n}" for n in needed if n not in motion]
    if missing:
        turns = "" if drive is None or drive.steered else " (it turns on the spot)"
        raise MtrmapError(
            f"robot file {path} leaves out {', '.join(missing)}: a motion section gives "
            f"{', '.join(needed)}{turns}; leave the section out for the stated default "
            f"(mtrmap.robots.default_motion)"
        )


def _given_sections(values: dict) -> dict:
    """The robot and steering sections a file gave, a top-level ``drive`` moved in."""
    robot = dict(values.get("robot") or {})
    if "drive" in values:
        robot["drive"] = values["drive"]
    sensors, motion = values.get("sensors"), values.get("motion")
    return {"robot": robot, "steering": values.get("steering"),
            "sensors": None if sensors is None else dict(sensors),
            "motion": None if motion is None else dict(motion)}  # fmt: skip


def _refuse_missing(given: dict, robot: RobotFile, path, bare: bool) -> None:
    needed = [f.name for f in fields(RobotSpec) if f.name not in LAYOUT_DEFAULTS]
    missing = [f"robot.{n}" for n in needed if n not in given["robot"]]
    if robot.robot.drivetrain.steered:
        missing += [f"steering.{f.name}" for f in fields(SteeringSpec)
                    if f.name not in (given["steering"] or {})]  # fmt: skip
    elif given["steering"] is not None:
        raise MtrmapError(
            f"robot file {path} gives a {robot.drive} robot a steering section: only an "
            "Ackermann robot steers. Drop it; the radius it drives arcs on and its yaw rate are "
            "motion.turning_radius_m and motion.yaw_rate_deg_s (without a motion section: "
            f"{motion_text(default_motion(robot.robot))})"
        )

    if given["sensors"] is not None:  # a sensors section is whole: only the tilt defaults to 0
        missing += [f"sensors.{n}" for n in ("lidar", "x_m", "y_m", "z_m")
                    if n not in given["sensors"]]  # fmt: skip
    if missing:
        sections = (
            " A bare RobotSpec file has no steering section: write a robot file with robot: "
            "and steering: sections."
            if bare and any(m.startswith("steering.") for m in missing)
            else ""
        )
        raise MtrmapError(
            f"robot file {path} leaves out {', '.join(missing)}: they would be the Hunter SE's. "
            "Give every field (mtrmap robot import writes them all from a URDF; "
            f"{HUNTER_SE_FILE} is a complete example), with the units in their names.{sections}"
        )


def motion_text(m: MotionSpec) -> str:
    """One line of a motion: speeds, and the turns of a robot that turns on the spot."""
    turns = (f", yaw rate {m.yaw_rate_deg_s:g} deg/s, arcs of {m.turning_radius_m:g} m"
             if m.turning_radius_m is not None else "")  # fmt: skip
    return f"{m.speed_mps:g} m/s, {m.reverse_speed_mps:g} m/s backward{turns}"


ROBOT_FILE = "robot.yaml"  # the robot file a dataset or a pipeline run keeps beside its data


def dataset_robot(root: Path, spec: RobotSpec) -> RobotFile:
    """The robot file of the dataset in ``root`` simulated with ``spec``: its ``robot.yaml``
    (written by ``mtrmap simulate --robot``), or the Hunter SE's steering around ``spec``.

    Raises:
        MtrmapError: the ``robot.yaml`` describes another body than the one simulated.
    """
    path = Path(root) / ROBOT_FILE
    if not path.is_file():
        return RobotFile(robot=spec)
    robot = load_robot(path)
    if to_dict(robot.robot) != to_dict(spec):
        raise MtrmapError(
            f"{path} is not the robot {root} was simulated with; remove it or simulate again"
        )
    return robot


HEADER = """\
# An mtrmap robot file (mtrmap.robots.RobotFile). Sections: robot (mtrmap.robot.RobotSpec; its
# drive: ackermann, skid or differential), steering (mtrmap.robot.SteeringSpec, Ackermann only),
# sensors (mtrmap.robots.SensorSpec: the lidar and its mount; none: on top of the body), motion
# (mtrmap.robots.MotionSpec: the follower's speeds and turns; none: the stated default), source.
# Units are in the field names: _m metres, _kg kilograms, _nm newton metres, _deg degrees,
# _s seconds. Every field is required but wheels_per_side (2) and bogie (false); `mtrmap robot
# show` draws the robot.
"""


def save_robot(robot: RobotFile, path: str | Path) -> None:
    """Write ``robot`` as YAML with a header naming its sections and units (JSON for a
    ``.json`` suffix), atomically; no ``sensors`` section where it has none (the stated
    default, a lidar on top)."""
    path = Path(path)
    if path.suffix == ".json":
        save_config(robot, path)
        return
    values = to_dict(robot)
    for section in ("sensors", "motion"):
        if values.get(section) is None:
            values.pop(section, None)
    if not robot.robot.drivetrain.steered:
        values.pop("steering")
    elif values.get("motion"):  # an Ackermann robot's turns are its steering's
        values["motion"] = {k: v for k, v in values["motion"].items() if v is not None}
    text = HEADER + yaml.safe_dump(values, sort_keys=False)
    atomic_write_bytes(path, text.encode())


# --- the robot a model was made for -----------------------------------------------------------


def robot_record(robot: RobotFile) -> dict:
    """What a dataset or checkpoint records of its robot: the file's content as a dict and
    the SHA-256 of its canonical JSON (``source`` left out: two imports of one robot match)."""
    content = {**to_dict(robot), "robot": robot_record_dict(robot.robot)}
    if robot.sensors is None:  # the default mount: as records made before sensors read
        content.pop("sensors")
    if robot.motion is None:  # the default motion: as records made before motion read
        content.pop("motion")
    body = {k: v for k, v in content.items() if k != "source"}
    digest = hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()
    return {"file": content, "sha256": digest}


def model_robot(meta: dict, where: str) -> RobotFile:
    """The robot a checkpoint's ``meta`` says its model was made for: its ``robot_file``, or
    for a model made before robot files (mtrmap <= 0.5) its ``robot`` with the Hunter SE's
    steering."""
    record = meta.get("robot_file")
    if record is not None:
        robot = robot_from_dict(record["file"], where=f"{where} robot file")
        return with_recorded_motion(robot, record["file"])
    return RobotFile(robot=from_dict(RobotSpec, meta.get("robot", {}), where=f"{where} robot"))


# What a robot that turns on the spot was driven with before robot files had a motion section.
LEGACY_YAW_RATE_DEG_S = 120.0


def with_recorded_motion(robot: RobotFile, record: dict) -> RobotFile:
    """``robot`` read from a record made before motion sections: a robot that turns on the
    spot gets the motion it was planned and driven with then (the cruise speeds, 120 deg/s,
    arcs of its steering section's centre radius), not today's default rule; any other robot
    as it is."""
    if robot.motion is not None or robot.robot.drivetrain.steered or "steering" not in record:
        return robot
    legacy = MotionSpec(
        yaw_rate_deg_s=LEGACY_YAW_RATE_DEG_S,
        turning_radius_m=round(robot.steering.centre_turning_radius_m(robot.robot), 4),
    )
    return dataclasses.replace(robot, motion=legacy)


def robot_for_model(
    meta: dict, where: str, given: RobotFile | None = None, any_robot: bool = False
) -> RobotFile:
    """The robot to plan and drive with a model: the model's own when none is ``given``; the
    ``given`` one when it is the same robot (:meth:`RobotFile.same_robot`) or ``any_robot``.

    Raises:
        MtrmapError: ``given`` is another robot than the model's and ``any_robot`` is False.
    """
    own = model_robot(meta, where)
    if given is None or given.same_robot(own):
        return given or own
    if any_robot:
        warnings.warn(
            f"{where} was made for {own.robot.name!r}, used for {given.robot.name!r} "
            f"(--any-robot): its maps say what {own.robot.name} can cross, not "
            f"{given.robot.name}",
            stacklevel=2,
        )
        return given
    differ = [k for k, v in to_dict(given.robot).items() if to_dict(own.robot).get(k) != v] or [
        "steering"
    ]
    raise MtrmapError(
        f"{where} was made for the robot {own.robot.name!r} "
        f"(sha256 {robot_record(own)['sha256'][:12]}), not {given.robot.name!r} "
        f"(sha256 {robot_record(given)['sha256'][:12]}; differs in {', '.join(differ[:6])}). "
        "Train a model for it (mtrmap pipeline --preset robot --robot FILE), or pass "
        "--any-robot to use this one anyway"
    )


# The Hunter SE's label limits that scale with the robot's size: a sideways drift or a slide
# is judged against the robot's width and length (docs/design.md §5).
_LABEL_SCALES = {"lateral_m": "width_m", "displacement_m": "length_m"}


def label_overrides(robot: RobotSpec, labels=None) -> dict:
    """The label thresholds that depend on size, scaled from the paper's (set for the Hunter
    SE) in proportion to ``robot``'s width and length; the Hunter SE gets the paper's exactly.
    A threshold of ``labels`` (a LabelThresholds) that is not the paper's was chosen by the
    user and is kept."""
    from mtrmap.labels import LabelThresholds

    paper, hunter = LabelThresholds(), RobotSpec()
    out = {}
    for name, size in _LABEL_SCALES.items():
        if labels is None or getattr(labels, name) == getattr(paper, name):
            out[name] = getattr(paper, name) * (getattr(robot, size) / getattr(hunter, size))
    return out


def simulate_with_robot(cfg, robot: RobotFile):
    """``cfg`` (a SimulateConfig) simulating and labelling ``robot`` (:func:`label_overrides`)."""
    import dataclasses

    labels = dataclasses.replace(cfg.labels, **label_overrides(robot.robot, cfg.labels))
    return dataclasses.replace(
        cfg, sim=dataclasses.replace(cfg.sim, robot=robot.robot), labels=labels
    )
