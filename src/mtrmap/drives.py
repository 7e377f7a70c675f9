"""Drive types as objects: what differs between an Ackermann, a skid-steer and a differential
robot, asked of one :class:`Drive` instead of compared as strings (docs/design.md §3).

A robot file names its drive (``RobotSpec.drive``, a string, as every dataset and checkpoint
records it); :func:`drive_of` (or ``RobotSpec.drivetrain``) gives the drive every part asks:

=====================  ==============  ===============  ========================
                       ackermann       skid             differential
=====================  ==============  ===============  ========================
steered                front knuckles  no               no
turns on the spot      no              yes              yes
driven wheels          rear            every wheel      rear axle (castors free)
second command         steering angle  yaw rate         yaw rate
wheels geared          no              yes              yes
braked when held       driven rear     every wheel      driven axle
simulated              yes             yes              not yet
=====================  ==============  ===============  ========================

"Second command" is the command law: a steered robot's follower and plant speak of a centre
steering angle (rad, + left), the others' of a yaw rate (rad/s, + left); :meth:`Drive.yaw_rate`
and :meth:`Drive.second_command` convert. "Wheels geared" is the skid robots' drive armature
(:func:`mtrmap.sim.drive.drive_physics`): they turn by slipping sideways and need it to turn
as friction lets them. A turn on the spot counts as motion in the stall rules of robots that
make one (:meth:`Drive.motion`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mtrmap.errors import MtrmapError


@dataclass(frozen=True)
class Drive:
    """Attributes:
    name: the robot file's ``drive``.
    steered: front wheels on steering knuckles: the robot has a steering section, its follower
        sends steering angles, it cannot turn on the spot.
    all_wheels_driven: every wheel has a motor (else the rear axle's).
    simulated: the MuJoCo scenes drive it.
    """

    name: str
    steered: bool
    all_wheels_driven: bool
    simulated: bool

    @property
    def turns_on_spot(self) -> bool:
        """Point turns: planned (Hybrid A*'s turn primitives), followed, counted as motion."""
        return not self.steered

    @property
    def geared(self) -> bool:
        """Its wheels turn through a gearbox's armature in a drive (the skid turns' slip)."""
        return not self.steered

    @property
    def braked_wheels(self) -> str:
        """Which wheels hold the robot when it stands, in words (the model card's)."""
        return "every wheel" if self.all_wheels_driven else "its driven rear wheels"

    def driven_wheels(self, robot) -> tuple[str, ...]:
        """The wheels with a motor, of ``robot.wheels`` (a :class:`~mtrmap.robot.RobotSpec`)."""
        return tuple(robot.wheels) if self.all_wheels_driven else ("rear_left", "rear_right")

    def yaw_rate(self, speed_mps: float, second: float, wheelbase_m: float) -> float:
        """The yaw rate (rad/s) of a command: ``second`` is a steering angle (rad) for a steered
        robot (speed * tan(steer) / wheelbase, the bicycle model), the yaw rate itself for the
        others."""
        if self.steered:
            return speed_mps * math.tan(second) / wheelbase_m
        return second

    def second_command(self, speed_mps: float, yaw_rate: float, wheelbase_m: float) -> float:
        """The inverse of :meth:`yaw_rate`: what a ``geometry_msgs/Twist``'s yaw rate asks of
        this drive (a steered robot standing still cannot turn: 0)."""
        if not self.steered:
            return yaw_rate
        if abs(speed_mps) < 1e-3:
            return 0.0
        return math.atan(yaw_rate * wheelbase_m / speed_mps)

    def motion(self, before, after) -> float:
        """The motion a stall rule counts from pose ``before`` to ``after`` ((x m, y m, yaw
        rad)): the distance, plus the turn (a radian a metre) for a robot that turns on the
        spot, which can be working while it stands."""
        distance = math.hypot(after[0] - before[0], after[1] - before[1])
        if not self.turns_on_spot:
            return distance
        return distance + abs(math.remainder(after[2] - before[2], 2 * math.pi))

    def refuse_turns_on_spot(self, where: str = "") -> None:
        """MtrmapError if this drive cannot turn on the spot (``where``: the path's pose)."""
        if not self.turns_on_spot:
            at = f" at {where}" if where else ""
            raise MtrmapError(
                f"the path turns on the spot{at}, which a {self.name} robot cannot; plan it for "
                "this robot (mtrmap plan --robot)"
            )


ACKERMANN = Drive("ackermann", steered=True, all_wheels_driven=False, simulated=True)
SKID = Drive("skid", steered=False, all_wheels_driven=True, simulated=True)
DIFFERENTIAL = Drive("differential", steered=False, all_wheels_driven=False, simulated=False)
DRIVES = {d.name: d for d in (ACKERMANN, SKID, DIFFERENTIAL)}
# the drive a robot file that names none has (mtrmap 0.5's files, every dataset's record)
DEFAULT_DRIVE = ACKERMANN.name


def drive_of(name: str) -> Drive:
    """The :class:`Drive` a robot file's ``drive`` names."""
    try:
        return DRIVES[name]
    except KeyError:
        raise MtrmapError(
            f"robot drive must be one of {', '.join(DRIVES)}, got {name!r}"
        ) from None
