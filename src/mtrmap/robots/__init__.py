"""Robot description files: ``robot.yaml``, written by hand or imported from a URDF (issue 31).

A robot file holds what mtrmap needs of a robot, in three sections:

- ``robot``: the body (:class:`~mtrmap.robot.RobotSpec`: sizes, masses, wheels, drive torque,
  the label rules' tilt and stall limits), metres, kilograms, newton metres;
- ``steering``: the front-wheel steering (:class:`~mtrmap.robot.SteeringSpec`: angle limit,
  turning radius, servo), degrees and metres;
- ``drive``: ``ackermann`` (front steering, rear drive: the simulation, the follower and the
  planner today), or ``skid`` / ``differential`` (recorded by the importer; the simulation
  does not drive them yet, and says so when asked to);
- ``source``: where the numbers came from (the URDF's path and what was defaulted).

Every field has a default (the Hunter SE's), so a file names only what differs; an unknown
field, a value of the wrong type or out of range is refused with the field named
(:func:`mtrmap.config.from_dict`). The Hunter SE's own file is shipped:
:data:`HUNTER_SE_FILE`, and reading it gives exactly the defaults the simulation has always
used.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import yaml

from mtrmap.config import from_dict, read_config_file, save_config, to_dict
from mtrmap.errors import MtrmapError
from mtrmap.fsutil import atomic_write_bytes
from mtrmap.robot import RobotSpec, SteeringSpec

DRIVES = ("ackermann", "skid", "differential")
SIMULATED_DRIVES = ("ackermann",)
HUNTER_SE_FILE = Path(__file__).with_name("hunter_se.yaml")


@dataclass(frozen=True)
class RobotFile:
    """A robot as a ``robot.yaml`` holds it (module docstring)."""

    robot: RobotSpec = field(default_factory=RobotSpec)
    steering: SteeringSpec = field(default_factory=SteeringSpec)
    drive: str = "ackermann"
    source: str = ""

    def __post_init__(self) -> None:
        if self.drive not in DRIVES:
            raise MtrmapError(f"drive must be one of {', '.join(DRIVES)}, got {self.drive!r}")
        if self.drive == "ackermann":
            self.steering.check(self.robot)

    def require_simulated(self) -> None:
        """Refuse a drive type the simulation cannot drive yet."""
        if self.drive not in SIMULATED_DRIVES:
            raise MtrmapError(
                f"robot {self.robot.name!r} has a {self.drive} drive; the simulation drives "
                f"{', '.join(SIMULATED_DRIVES)} robots only so far"
            )


def load_robot(path: str | Path) -> RobotFile:
    """Read a ``robot.yaml`` (or JSON); MtrmapError naming the file and field if it is wrong."""
    return from_dict(RobotFile, read_config_file(path), where=str(path))


HEADER = """\
# An mtrmap robot file (mtrmap.robots.RobotFile). Sections: robot (mtrmap.robot.RobotSpec),
# steering (mtrmap.robot.SteeringSpec), drive (ackermann, skid or differential), source.
# Units are in the field names: _m metres, _kg kilograms, _nm newton metres, _deg degrees,
# _s seconds. A field left out takes the Hunter SE's value; `mtrmap robot show` draws it.
"""


def save_robot(robot: RobotFile, path: str | Path) -> None:
    """Write ``robot`` as YAML with a header naming its sections and units (JSON for a
    ``.json`` suffix), atomically."""
    path = Path(path)
    if path.suffix == ".json":
        save_config(robot, path)
        return
    text = HEADER + yaml.safe_dump(to_dict(robot), sort_keys=False)
    atomic_write_bytes(path, text.encode())
