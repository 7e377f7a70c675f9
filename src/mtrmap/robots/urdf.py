"""A robot file from a URDF: wheels, steering, chassis, masses (``mtrmap robot import``).

What is read (REP-103 frames: x forward, y left, z up; every link placed by chaining its
joints' origins from the root link):

- **wheels**: continuous joints whose child link has a cylinder or mesh collision (STL, OBJ
  or COLLADA; ``package://`` resolved through ``package_paths``); radius and width from the
  cylinder, or from the mesh's extent across and along the joint's axis;
- **steering**: revolute joints about the root frame's z whose child link carries a wheel
  joint; the steering limit is the smallest of their upper limits;
- **chassis**: the collision geometry (box, cylinder, sphere, mesh) of every other link, as
  its bounding box in the root frame;
- **masses**: every link's inertial mass and centre of mass;
- **axles**: wheels within half a radius of each other along x share one; two or three axles.
  With three, a revolute joint about the lateral axis that carries one side's front and middle
  wheels (and no others) is a bogie; both sides having one sets ``bogie``.

- **lidar**: the link ``sensor_link`` names, or else the one link whose name says lidar
  (:data:`LIDAR_WORDS`); its pose gives the ``sensors`` mount (the model: an OS1-32 for a
  name that says Ouster, else a VLP-16). No such link: no ``sensors`` section (the lidar on
  top of the body), which ``source`` says.

What the URDF does not hold is estimated by a stated rule or kept at the Hunter SE's value, and
the file's ``source`` says which: the wheel torque by :func:`estimated_wheel_torque` (a 30 deg
climb, and for a robot that turns on the spot a turn on the spot at its tyre friction, with
the Hunter SE's margin) and the drive servo scaled with it; the motion by
:func:`~mtrmap.robots.default_motion`; the steering rate, tyre friction and the label rules'
limits are the Hunter SE's. The body frame of :class:`~mtrmap.robot.RobotSpec` is centred
midway between the front and rear axles at axle height; the URDF's root frame is re-centred
there.
"""

from __future__ import annotations

import dataclasses
import math
import struct
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mtrmap.drives import ACKERMANN, SKID
from mtrmap.errors import MtrmapError
from mtrmap.robot import RobotSpec, SteeringSpec
from mtrmap.robots import RobotFile, SensorSpec, default_motion, motion_text

# words in a link's name that make it the lidar (lower case)
LIDAR_WORDS = ("lidar", "velodyne", "vlp", "ouster", "os1", "os0", "hesai", "livox", "rslidar")

# The wheel motors' torque: what a 30 deg climb, or (a robot that turns on the spot) a turn on
# the spot against its tyres' sideways friction, takes of each driven wheel, times the Hunter
# SE's margin (its 20 N m per rear motor over the 14 N m a 30 deg climb takes of it) [est].
CLIMB_DEG = 30.0
TORQUE_MARGIN = 1.43
G = 9.81
# the Hunter SE's drive servo per newton metre of torque (300 N m/rad and 5 N m s at 20 N m)
HUNTER_TORQUE_NM, HUNTER_STIFFNESS, HUNTER_DAMPING = 20.0, 300.0, 5.0

# RobotSpec fields a URDF gives; the rest keep the Hunter SE's (RobotFile.source names them)
FROM_URDF = (
    "name", "length_m", "width_m", "height_m", "chassis_width_m", "chassis_height_m",
    "ground_clearance_m", "wheelbase_m", "track_m", "wheel_radius_m", "wheel_width_m",
    "mass_kg", "rear_wheel_mass_kg", "front_wheel_mass_kg", "sensor_mass_kg",
    "com_offset_x_m", "com_height_m", "drive", "wheels_per_side", "bogie",
)  # fmt: skip


@dataclass(frozen=True)
class Wheel:
    """A wheel in the root frame: its joint, centre (3,) m, radius and width m, mass kg."""

    joint: str
    centre: np.ndarray
    radius_m: float
    width_m: float
    mass_kg: float


def import_urdf(
    path: str | Path,
    package_paths: tuple[Path, ...] = (),
    exclude_links: tuple[str, ...] = (),
    sensor_link: str | None = None,
    xacro_args: dict[str, str] | None = None,
) -> RobotFile:
    """The :class:`RobotFile` of the URDF at ``path`` (module docstring). The collisions of
    ``exclude_links`` and of every link below them are left out of the chassis (an arm, a
    suspension's links beside the wheels); their masses count.

    Raises:
        MtrmapError: an unreadable URDF; no wheels; a wheel of zero radius or width; wheels
            on one axle or on more than three; a mesh that cannot be found or read; a mass
            <= 0; an excluded link that does not exist; naming the link or joint.
    """
    path = Path(path)
    urdf = _Urdf(path, tuple(Path(p) for p in package_paths), xacro_args)
    wheels = urdf.wheels()
    axles = _axles(urdf, wheels)
    steer_deg = urdf.steering_limit_deg(wheels)
    lidar = _lidar_link(urdf, sensor_link)
    # the lidar is no part of the chassis a terrain can touch (its mass counts)
    left_out = (*exclude_links, lidar) if lidar else exclude_links
    boxes = urdf.chassis_boxes({w.joint for w in wheels}, left_out)
    drive = (ACKERMANN if steer_deg is not None else SKID).name
    robot = _robot_spec(urdf, wheels, axles, boxes, drive)
    if len(axles) == 3 and urdf.has_bogies(axles):
        robot = dataclasses.replace(robot, bogie=True)
    steering = SteeringSpec()
    if steer_deg is not None:
        steer_deg = min(steer_deg, 59.0)
        radius = robot.wheelbase_m / math.tan(math.radians(steer_deg))
        steering = dataclasses.replace(
            steering, max_steer_deg=round(steer_deg, 3), min_turning_radius_m=round(radius, 4)
        )
    robot, torque_note = with_estimated_drive(robot)
    estimated = ("max_wheel_torque_nm", "drive_stiffness_nm_per_rad", "drive_damping_nm_s")
    kept = [f.name for f in dataclasses.fields(RobotSpec)
            if f.name not in FROM_URDF and f.name not in estimated]  # fmt: skip
    notes = [] if steer_deg is not None else ["no steering joints: skid"]
    notes.append(torque_note)
    if len(axles) == 3:
        x = [_axle_x(axle) for axle in axles]
        offset = x[1] - (x[0] + x[2]) / 2
        if abs(offset) > robot.wheel_radius_m:
            raise MtrmapError(
                f"{path}: the middle axle sits {offset:+.3f} m from midway between the front "
                f"and rear ones, more than a wheel radius ({robot.wheel_radius_m:.3f} m); "
                "mtrmap simulates a six-wheeler's middle axle midway"
            )
        notes.append(f"middle axle {offset:+.3f} m from midway, simulated midway")
    if exclude_links:
        notes.append(f"collisions of {', '.join(exclude_links)} and below left out")
    sensors, note = _sensors(urdf, wheels, axles, lidar, sensor_link is not None)
    notes.append(note)
    motion = default_motion(robot)  # a URDF holds no cruise speed: the stated rule's
    notes.append(
        f"motion estimated by the stated rule (mtrmap.robots.default_motion): {motion_text(motion)}"
    )
    source = (
        f"imported from {path.name} by mtrmap robot import; defaults (the Hunter SE's) for "
        f"{', '.join(kept)}" + "".join(f"; {n}" for n in notes)
    )
    try:
        return RobotFile(robot=robot, steering=steering, sensors=sensors, motion=motion,
                         source=source)  # fmt: skip
    except MtrmapError as err:
        raise MtrmapError(f"{path}: {err}") from None


def estimated_wheel_torque(robot: RobotSpec) -> tuple[float, str]:
    """(N m per driven wheel, which need set it): the larger of a :data:`CLIMB_DEG` climb and,
    for a robot that turns on the spot, a turn on the spot, times :data:`TORQUE_MARGIN`.

    Climb: the driven wheels carry the weight's component along the slope, m g sin(30 deg) r / n
    for n driven wheels of radius r. Turn on the spot: the wheels roll along their own axis and
    slide sideways, so each wheel's sideways friction mu N (N = m g / wheels) at its axle's
    lever |x| resists, and the driven wheels' push at half the track turns: n (tau / r) t / 2 >=
    mu sum(N |x|). A skid robot needs far more for this than for climbing once its wheelbase
    nears its track.
    """
    driven = robot.driven_wheels
    r, n = robot.wheel_radius_m, len(driven)
    climb = robot.mass_kg * G * math.sin(math.radians(CLIMB_DEG)) * r / n
    need, why = climb, f"a {CLIMB_DEG:g} deg climb"
    if robot.drivetrain.turns_on_spot:
        load = robot.mass_kg * G / len(robot.wheels)
        resist = robot.tyre_friction * load * sum(abs(robot.axle_x_m(w)) for w in robot.wheels)
        turn = resist * r / (n * robot.track_m / 2)
        if turn > climb:
            need, why = turn, f"a turn on the spot at tyre_friction {robot.tyre_friction:g}"
    return TORQUE_MARGIN * need, why


def with_estimated_drive(robot: RobotSpec) -> tuple[RobotSpec, str]:
    """``robot`` with its wheel torque estimated (:func:`estimated_wheel_torque`) and its drive
    servo scaled from the Hunter SE's by the same torque ratio; and the note for ``source``."""
    torque, why = estimated_wheel_torque(robot)
    scale = torque / HUNTER_TORQUE_NM
    robot = dataclasses.replace(
        robot,
        max_wheel_torque_nm=round(torque, 2),
        drive_stiffness_nm_per_rad=round(HUNTER_STIFFNESS * scale, 2),
        drive_damping_nm_s=round(HUNTER_DAMPING * scale, 3),
    )
    return robot, (
        f"max_wheel_torque_nm {robot.max_wheel_torque_nm:g} estimated [est] ({why}, times "
        f"{TORQUE_MARGIN:g}; mtrmap.robots.urdf.estimated_wheel_torque), the drive servo scaled "
        "from the Hunter SE's by the same ratio"
    )


def _lidar_link(urdf: _Urdf, named: str | None) -> str | None:
    """The lidar's link: ``named``, or the one link whose name says lidar, or None."""
    if named is not None:
        if named not in urdf.links:
            raise MtrmapError(
                f"{urdf.path}: --sensor-link {named!r} is not a link of it; its links: "
                f"{', '.join(sorted(urdf.links))}"
            )
        return named
    found = [n for n in urdf.links if any(w in n.lower() for w in LIDAR_WORDS)]
    return found[0] if len(found) == 1 else None


def _sensors(urdf: _Urdf, wheels, axles, link: str | None, named: bool):
    """(the sensors section or None, a note for ``source``) from the lidar's link."""
    if link is None:
        found = sorted(n for n in urdf.links if any(w in n.lower() for w in LIDAR_WORDS))
        which = f"links {', '.join(found)} all" if found else "no link"
        return None, (f"{which} named as a lidar: no sensors section (the lidar on top; "
                      "give --sensor-link LINK)")  # fmt: skip
    origin, ground = _body_origin(wheels, axles)
    pose = urdf.poses[link]
    r = pose[:3, :3]
    roll = math.degrees(math.atan2(r[2, 1], r[2, 2]))
    pitch = math.degrees(-math.asin(max(-1.0, min(1.0, r[2, 0]))))
    model = "os1-32" if any(w in link.lower() for w in ("ouster", "os1", "os0")) else "vlp16"
    x, y, z = pose[:3, 3] - [origin[0], origin[1], ground]
    sensors = SensorSpec(lidar=model, x_m=round(float(x), 4), y_m=round(float(y), 4),
                         z_m=round(float(z), 4), roll_deg=round(roll, 3),
                         pitch_deg=round(pitch, 3))  # fmt: skip
    how = "given" if named else "found by name"
    return sensors, f"lidar: link {link} ({how}), its model taken as {model}"


def _body_origin(wheels, axles) -> tuple[np.ndarray, float]:
    """(the body frame's origin in the root frame: midway between the front and rear axles
    at axle height, the ground's z there)."""
    centres = np.array([w.centre for w in wheels])
    radius = float(np.median([w.radius_m for w in wheels]))
    front_x, rear_x = _axle_x(axles[0]), _axle_x(axles[-1])
    axle_z = float(np.mean(centres[:, 2]))
    origin = np.array([(front_x + rear_x) / 2, float(np.mean(centres[:, 1])), axle_z])
    return origin, axle_z - radius


def _robot_spec(
    urdf: _Urdf,
    wheels: list[Wheel],
    axles: list[list[Wheel]],
    boxes: list[np.ndarray],
    drive: str,
) -> RobotSpec:
    """The RobotSpec of the wheels, grouped by axle (:func:`_axles`), the chassis boxes
    ((2, 3) min / max corners, root frame) and the drive."""
    centres = np.array([w.centre for w in wheels])
    radius = float(np.median([w.radius_m for w in wheels]))
    width = float(np.median([w.width_m for w in wheels]))
    front, rear = axles[0], axles[-1]
    front_x, rear_x = _axle_x(front), _axle_x(rear)
    wheelbase = front_x - rear_x
    track = float(np.mean([abs(w.centre[1]) for w in wheels]) * 2)
    origin, ground = _body_origin(wheels, axles)
    wheel_lo = centres - [radius, width / 2, radius]
    wheel_hi = centres + [radius, width / 2, radius]
    chassis = np.array(boxes) if boxes else np.empty((0, 2, 3))
    lo = np.min([wheel_lo.min(axis=0), *chassis[:, 0]], axis=0)
    hi = np.max([wheel_hi.max(axis=0), *chassis[:, 1]], axis=0)
    chassis_lo = chassis[:, 0].min(axis=0) if len(chassis) else lo
    chassis_hi = chassis[:, 1].max(axis=0) if len(chassis) else hi
    mass, com = urdf.mass_and_centre()
    values = {
        "name": urdf.name,
        "length_m": float(hi[0] - lo[0]),
        "width_m": float(max(hi[1] - lo[1], track + width)),
        "height_m": float(hi[2] - ground),
        "chassis_width_m": float(chassis_hi[1] - chassis_lo[1]),
        "chassis_height_m": float(chassis_hi[2] - ground),
        "ground_clearance_m": float(max(chassis_lo[2] - ground, 0.0)),
        "wheelbase_m": wheelbase,
        "track_m": track,
        "wheel_radius_m": radius,
        "wheel_width_m": width,
        "mass_kg": mass,
        "rear_wheel_mass_kg": float(np.mean([w.mass_kg for w in rear])),
        "front_wheel_mass_kg": float(np.mean([w.mass_kg for w in front])),
        "sensor_mass_kg": 0.0,  # the URDF's links carry every mass
        "com_offset_x_m": float(com[0] - origin[0]),
        "com_height_m": float(com[2] - ground),
        "wheels_per_side": len(axles),
        "drive": drive,
    }
    values = {k: round(v, 4) if isinstance(v, float) else v for k, v in values.items()}
    try:
        return dataclasses.replace(RobotSpec(), **values)
    except MtrmapError as err:
        raise MtrmapError(f"{urdf.path}: the imported robot is not valid: {err}") from None


def _axle_x(axle: list[Wheel]) -> float:
    """The root-frame x (m) of an axle: its wheels' mean."""
    return float(np.mean([w.centre[0] for w in axle]))


def _axles(urdf: _Urdf, wheels: list[Wheel]) -> list[list[Wheel]]:
    """The wheels grouped by axle, front first: wheels whose centres lie within half a
    radius of each other along x share one. Two or three axles of two wheels each."""
    radius = float(np.median([w.radius_m for w in wheels]))
    order = sorted(wheels, key=lambda w: -w.centre[0])
    axles = [[order[0]]]
    for wheel in order[1:]:
        if axles[-1][-1].centre[0] - wheel.centre[0] > radius / 2:
            axles.append([])
        axles[-1].append(wheel)
    names = ", ".join(w.joint for w in wheels)
    if len(axles) == 1:
        raise MtrmapError(
            f"{urdf.path}: the wheels ({names}) all sit on one axle; mtrmap needs wheels "
            "ahead of and behind the centre"
        )
    if len(axles) > 3 or any(len(axle) != 2 for axle in axles):
        counts = " + ".join(str(len(axle)) for axle in axles)
        raise MtrmapError(
            f"{urdf.path}: the wheels ({names}) sit on {len(axles)} axles ({counts} wheels, "
            "front to rear); mtrmap simulates two or three axles of two wheels each"
        )
    return axles


class _Urdf:
    """A parsed URDF: links, joints, and each link's pose in the root frame."""

    def __init__(self, path: Path, package_paths: tuple[Path, ...], xacro_args=None):
        self.path, self.package_paths = path, package_paths
        if not path.is_file():
            raise MtrmapError(f"URDF {path} does not exist")
        try:
            if path.suffix == ".xacro" or xacro_args:
                root = ET.fromstring(expand_xacro(path, xacro_args or {}, package_paths))
            else:
                root = ET.parse(path).getroot()
        except ET.ParseError as err:
            raise MtrmapError(f"{path} is not valid XML: {err}") from None
        if root.tag != "robot":
            raise MtrmapError(f"{path} is not a URDF: its root element is <{root.tag}>")
        self.name = root.get("name") or path.stem
        self.links = {link.get("name"): link for link in root.findall("link")}
        self.joints = {joint.get("name"): joint for joint in root.findall("joint")}
        children = {j.find("child").get("link") for j in self.joints.values()}
        roots = [name for name in self.links if name not in children]
        if len(roots) != 1:
            raise MtrmapError(f"{path}: expected one root link, found {roots or 'none'}")
        self.root = roots[0]
        self.joints_below: dict[str, list] = {}  # {link: the joints whose parent it is}
        for joint in self.joints.values():
            self.joints_below.setdefault(joint.find("parent").get("link"), []).append(joint)
        self.poses = self._link_poses()

    # -- geometry --

    def _link_poses(self) -> dict[str, np.ndarray]:
        """{link: (4, 4) pose in the root frame}, chaining joint origins from the root."""
        poses, todo = {self.root: np.eye(4)}, [self.root]
        while todo:
            parent = todo.pop()
            for joint in self.joints_below.get(parent, []):
                child = joint.find("child").get("link")
                poses[child] = poses[parent] @ _origin(joint)
                todo.append(child)
        return poses

    def wheels(self) -> list[Wheel]:
        out = []
        for name, joint in self.joints.items():
            if joint.get("type") != "continuous":
                continue
            child = joint.find("child").get("link")
            found = self._wheel_geometry(self.links[child], joint)
            if found is None:
                continue
            centre, radius, width = found
            if not (radius > 1e-6 and width > 1e-6):
                raise MtrmapError(
                    f"{self.path}: wheel joint {name!r} (link {child!r}) has radius "
                    f"{radius:g} m and width {width:g} m; both must be positive"
                )
            out.append(Wheel(name, centre, radius, width, self._mass(child)))
        if not out:
            raise MtrmapError(
                f"{self.path}: no wheels found (a wheel is a continuous joint whose child "
                "link has a cylinder or mesh collision)"
            )
        return out

    def _wheel_geometry(self, link, joint):
        """(centre (3,), radius, width) of a wheel link's first cylinder or mesh collision."""
        pose = self.poses[link.get("name")]
        axis = _axis(joint)
        for collision in link.findall("collision"):
            geom = collision.find("geometry")
            local = _origin(collision)
            cylinder, mesh = geom.find("cylinder"), geom.find("mesh")
            if cylinder is not None:
                centre = (pose @ local)[:3, 3]
                return centre, float(cylinder.get("radius")), float(cylinder.get("length"))
            if mesh is not None:
                points = self._mesh_points(mesh, link.get("name"))
                points = (pose @ local @ np.c_[points, np.ones(len(points))].T).T[:, :3]
                world_axis = pose[:3, :3] @ axis
                centre = (points.min(axis=0) + points.max(axis=0)) / 2
                along = (points - centre) @ world_axis
                across = np.linalg.norm((points - centre) - np.outer(along, world_axis), axis=1)
                return centre, float(across.max()), float(along.max() - along.min())
        return None

    def steering_limit_deg(self, wheels: list[Wheel]) -> float | None:
        """The smallest upper limit (deg) of the revolute joints about the vertical (in the root
        frame) that carry a wheel, or None."""
        wheel_parents = {self.joints[w.joint].find("parent").get("link") for w in wheels}
        limits = []
        for name, joint in self.joints.items():
            child = joint.find("child").get("link")
            if joint.get("type") != "revolute" or child not in wheel_parents:
                continue
            if abs(abs(self._root_axis(joint)[2]) - 1) > 1e-3:
                continue  # not about the vertical: a suspension's or bogie's pivot
            limit = joint.find("limit")
            upper = float(limit.get("upper", "nan")) if limit is not None else math.nan
            if not math.isfinite(upper) or upper <= 0:
                raise MtrmapError(
                    f"{self.path}: steering joint {name!r} needs a positive upper limit (rad)"
                )
            limits.append(math.degrees(upper))
        return min(limits) if limits else None

    def _root_axis(self, joint) -> np.ndarray:
        """(3,) a joint's axis in the root frame."""
        return self.poses[joint.find("child").get("link")][:3, :3] @ _axis(joint)

    def has_bogies(self, axles: list[list[Wheel]]) -> bool:
        """Whether each side's front and middle wheels ride on a bogie: a revolute joint about
        the lateral axis (in the root frame) with those two wheels, and no other, below it."""
        pairs = {
            frozenset(w.joint for w in (front, middle))
            for front, middle in zip(
                sorted(axles[0], key=lambda w: w.centre[1]),
                sorted(axles[1], key=lambda w: w.centre[1]),
                strict=True,
            )
        }
        found = set()
        for joint in self.joints.values():
            if joint.get("type") != "revolute":
                continue
            if abs(abs(self._root_axis(joint)[1]) - 1) > 1e-3:
                continue
            below = self._subtrees((joint.find("child").get("link"),))
            carried = frozenset(
                j for j, jt in self.joints.items()
                if jt.get("type") == "continuous" and jt.find("child").get("link") in below
            )  # fmt: skip
            if carried in pairs:
                found.add(carried)
        return found == pairs

    def chassis_boxes(
        self, wheel_joints: set[str], exclude_links: tuple[str, ...] = ()
    ) -> list[np.ndarray]:
        """(2, 3) min / max corners in the root frame of every collision but the wheels' and
        those of ``exclude_links`` and their descendants."""
        skip = {self.joints[j].find("child").get("link") for j in wheel_joints}
        skip |= self._subtrees(exclude_links)
        boxes = []
        for name, link in self.links.items():
            if name in skip or name not in self.poses:
                continue
            for collision in link.findall("collision"):
                corners = self._corners(collision, name)
                pose = self.poses[name] @ _origin(collision)
                world = (pose @ np.c_[corners, np.ones(len(corners))].T).T[:, :3]
                boxes.append(np.array([world.min(axis=0), world.max(axis=0)]))
        return boxes

    def _subtrees(self, links: tuple[str, ...]) -> set[str]:
        """``links`` and every link below them."""
        unknown = [name for name in links if name not in self.links]
        if unknown:
            raise MtrmapError(
                f"{self.path}: no link named {', '.join(map(repr, unknown))} to leave out "
                f"(links: {', '.join(sorted(self.links))})"
            )
        out, todo = set(), list(links)
        while todo:
            name = todo.pop()
            out.add(name)
            todo += [j.find("child").get("link") for j in self.joints_below.get(name, [])]
        return out

    def _corners(self, collision, link: str) -> np.ndarray:
        """(N, 3) points bounding one collision geometry in its own frame."""
        geom = collision.find("geometry")
        for kind in ("box", "cylinder", "sphere", "mesh"):
            g = geom.find(kind)
            if g is None:
                continue
            if kind == "box":
                half = np.array([float(v) for v in g.get("size").split()]) / 2
            elif kind == "cylinder":
                r, h = float(g.get("radius")), float(g.get("length"))
                half = np.array([r, r, h / 2])
            elif kind == "sphere":
                half = np.full(3, float(g.get("radius")))
            else:
                return self._mesh_points(g, link)
            return (
                np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
                * half
            )
        raise MtrmapError(f"{self.path}: link {link!r} has a collision without a known geometry")

    def _mesh_points(self, mesh, link: str) -> np.ndarray:
        """(N, 3) vertices of a mesh collision, scaled."""
        filename = mesh.get("filename") or ""
        found = self._resolve(filename)
        if found is None:
            hint = " (give --package-path DIR for package:// URIs)" if "://" in filename else ""
            raise MtrmapError(f"{self.path}: link {link!r}: mesh {filename!r} not found{hint}")
        points = read_mesh_vertices(found)
        scale = np.array([float(v) for v in (mesh.get("scale") or "1 1 1").split()])
        return points * scale

    def _resolve(self, filename: str) -> Path | None:
        if filename.startswith("package://"):
            package, _, rest = filename[len("package://") :].partition("/")
            for base in self.package_paths:
                for candidate in (base / package / rest, base / rest):
                    if candidate.is_file():
                        return candidate
            return None
        local = Path(filename.removeprefix("file://"))
        if not local.is_absolute():
            local = self.path.parent / local
        return local if local.is_file() else None

    # -- masses --

    def _mass(self, link: str) -> float:
        inertial = self.links[link].find("inertial")
        if inertial is None or inertial.find("mass") is None:
            return 0.0
        mass = float(inertial.find("mass").get("value"))
        if not mass > 0:
            raise MtrmapError(f"{self.path}: link {link!r} has mass {mass:g} kg; it must be > 0")
        return mass

    def mass_and_centre(self) -> tuple[float, np.ndarray]:
        """Total mass (kg) and centre of mass (3,) in the root frame."""
        total, moment = 0.0, np.zeros(3)
        for name in self.links:
            mass = self._mass(name)
            if mass and name in self.poses:
                inertial = self.links[name].find("inertial")
                moment += mass * (self.poses[name] @ _origin(inertial))[:3, 3]
                total += mass
        if not total > 0:
            raise MtrmapError(f"{self.path}: no link has a mass; the robot's mass must be > 0")
        return total, moment / total


def find_package(name: str, package_paths: tuple[Path, ...]) -> Path:
    """The folder of ROS package ``name`` under one of ``package_paths``: the path itself if
    it is that package, a child of it of that name, or a folder below holding a package.xml
    that names it (a colcon workspace's src)."""
    for root in package_paths:
        root = Path(root)
        for candidate in (root, root / name, root / "share" / name):
            if candidate.name == name and candidate.is_dir():
                return candidate
        for manifest in sorted(root.glob("**/package.xml")):
            try:
                if ET.parse(manifest).getroot().findtext("name") == name:
                    return manifest.parent
            except ET.ParseError:
                continue
    where = ", ".join(map(str, package_paths)) or "no --package-path"
    raise MtrmapError(f"ROS package {name!r} not found under {where}: give its folder with "
                      "--package-path DIR")  # fmt: skip


def expand_xacro(path: Path, args: dict[str, str], package_paths: tuple[Path, ...]) -> str:
    """The URDF text of the xacro file at ``path`` with ``args`` (``name:=value``), its
    ``$(find pkg)`` resolved through ``package_paths`` (no ROS installation needed)."""
    try:
        import xacro
        import xacro.substitution_args as substitution
    except ModuleNotFoundError:
        from mtrmap.errors import missing_extra

        raise missing_extra("xacro") from None

    def find(pkg: str) -> str:
        return str(find_package(pkg, package_paths))

    saved = substitution._eval_find, substitution._eval_dict["find"]
    substitution._eval_find = substitution._eval_dict["find"] = find
    try:
        doc = xacro.process_file(str(path), mappings=dict(args))
    except MtrmapError:
        raise
    except Exception as err:  # xacro raises its own and Python's errors for a bad file
        raise MtrmapError(f"{path}: xacro could not expand it: {err}") from None
    finally:
        substitution._eval_find, substitution._eval_dict["find"] = saved
    return doc.toxml()


def _origin(element) -> np.ndarray:
    """(4, 4) transform of an element's <origin xyz rpy> (identity without one)."""
    origin = element.find("origin") if element is not None else None
    xyz = [
        float(v) for v in (origin.get("xyz", "0 0 0") if origin is not None else "0 0 0").split()
    ]
    rpy = [
        float(v) for v in (origin.get("rpy", "0 0 0") if origin is not None else "0 0 0").split()
    ]
    (cr, cp, cy), (sr, sp, sy) = np.cos(rpy), np.sin(rpy)
    out = np.eye(4)
    out[:3, :3] = [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
    out[:3, 3] = xyz
    return out


def _axis(joint) -> np.ndarray:
    axis = joint.find("axis")
    values = np.array(
        [float(v) for v in (axis.get("xyz") if axis is not None else "1 0 0").split()]
    )
    norm = np.linalg.norm(values)
    if not norm > 0:
        raise MtrmapError(f"joint {joint.get('name')!r} has a zero axis")
    return values / norm


def read_mesh_vertices(path: Path) -> np.ndarray:
    """(N, 3) vertices of an STL (binary or ASCII) or OBJ file; MtrmapError if unreadable."""
    try:
        data = path.read_bytes()
    except OSError as err:
        raise MtrmapError(f"cannot read mesh {path}: {err}") from None
    suffix = path.suffix.lower()
    try:
        if suffix == ".dae":
            points = _collada_vertices(data)
        elif suffix == ".obj":
            rows = [
                line.split()[1:4] for line in data.decode().splitlines() if line.startswith("v ")
            ]
            points = np.array(rows, float)
        elif suffix == ".stl":
            points = _stl_vertices(data)
        else:
            raise MtrmapError(
                f"mesh {path}: only STL and OBJ meshes are read, not {suffix or 'this'}"
            )
    except (ValueError, UnicodeDecodeError, struct.error, ET.ParseError) as err:
        raise MtrmapError(f"mesh {path} is damaged: {err}") from None
    if points.ndim != 2 or len(points) == 0:
        raise MtrmapError(f"mesh {path} has no vertices")
    return points


def _collada_vertices(data: bytes) -> np.ndarray:
    """(N, 3) positions of every mesh of a COLLADA file, in metres (its <unit meter>); the
    scene graph's node transforms are not applied (meshes exported for URDFs carry none)."""
    root = ET.fromstring(data)
    ns = {"c": root.tag[1:].split("}")[0]} if root.tag.startswith("{") else {"c": ""}
    q = (lambda tag: f"c:{tag}") if ns["c"] else (lambda tag: tag)  # noqa: E731
    unit = root.find(f".//{q('asset')}/{q('unit')}", ns)
    metres = float(unit.get("meter", "1")) if unit is not None else 1.0
    points = []
    for mesh in root.iterfind(f".//{q('mesh')}", ns):
        sources = {src.get("id"): src for src in mesh.iterfind(q("source"), ns)}
        for vertices in mesh.iterfind(q("vertices"), ns):
            for inp in vertices.iterfind(q("input"), ns):
                if inp.get("semantic") != "POSITION":
                    continue
                source = sources.get(inp.get("source", "").lstrip("#"))
                array = source.find(q("float_array"), ns) if source is not None else None
                if array is not None and array.text:
                    points.append(np.array(array.text.split(), float).reshape(-1, 3))
    if not points:
        return np.empty((0, 3))
    return np.concatenate(points) * metres


def _stl_vertices(data: bytes) -> np.ndarray:
    if len(data) >= 84:
        (count,) = struct.unpack_from("<I", data, 80)
        if 84 + 50 * count == len(data):  # binary: a 50-byte record per triangle
            records = np.frombuffer(
                data, np.dtype([("n", "<3f4"), ("v", "<9f4"), ("a", "<u2")]), count, 84
            )
            return records["v"].reshape(-1, 3).astype(float)
    text = data.decode()
    rows = [line.split()[1:4] for line in text.splitlines() if line.strip().startswith("vertex")]
    return np.array(rows, float)
