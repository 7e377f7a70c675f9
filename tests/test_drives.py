"""Drive types as objects (mtrmap.drives): what each drive means, and that nothing else in the
package tells drives apart by their names."""

from __future__ import annotations

import io
import math
import tokenize
from pathlib import Path

import pytest

from mtrmap.drives import ACKERMANN, DIFFERENTIAL, DRIVES, SKID, drive_of
from mtrmap.errors import MtrmapError
from mtrmap.robot import RobotSpec

SRC = Path(__file__).resolve().parents[1] / "src" / "mtrmap"


def test_each_drive_says_what_differs():
    assert ACKERMANN.steered and not ACKERMANN.turns_on_spot and not ACKERMANN.geared
    assert not SKID.steered and SKID.turns_on_spot and SKID.geared and SKID.all_wheels_driven
    assert DIFFERENTIAL.turns_on_spot and not DIFFERENTIAL.all_wheels_driven
    assert not DIFFERENTIAL.simulated and ACKERMANN.simulated and SKID.simulated
    six = RobotSpec(name="six", drive="skid", wheels_per_side=3)
    assert SKID.driven_wheels(six) == six.wheels and len(six.wheels) == 6
    assert ACKERMANN.driven_wheels(RobotSpec()) == ("rear_left", "rear_right")
    assert RobotSpec().drivetrain is ACKERMANN and six.drivetrain is SKID


@pytest.mark.parametrize("drive", list(DRIVES.values()), ids=list(DRIVES))
def test_the_command_law_inverts(drive):
    """A Twist's yaw rate -> the drive's second command -> the yaw rate back."""
    for speed, rate in ((0.5, 0.3), (-0.4, -0.2), (0.8, 0.0)):
        second = drive.second_command(speed, rate, 0.55)
        assert drive.yaw_rate(speed, second, 0.55) == pytest.approx(rate, abs=1e-12)
    # a steered robot standing still cannot turn; the others turn on the spot
    assert drive.second_command(0.0, 0.5, 0.55) == (0.0 if drive.steered else 0.5)
    if drive.steered:  # the bicycle model: speed * tan(steer) / wheelbase
        assert drive.yaw_rate(0.5, math.radians(20), 0.55) == pytest.approx(
            0.5 * math.tan(math.radians(20)) / 0.55
        )


def test_a_turn_on_the_spot_counts_as_motion_only_where_the_drive_makes_one():
    assert SKID.motion((1.0, 2.0, 0.1), (1.0, 2.0, -0.2)) == pytest.approx(0.3)
    assert ACKERMANN.motion((1.0, 2.0, 0.1), (1.0, 2.0, -0.2)) == 0.0
    assert ACKERMANN.motion((0.0, 0.0, 0.0), (0.12, 0.16, 0.3)) == pytest.approx(0.2)
    # across the +-pi seam: a small turn, not a whole one
    assert SKID.motion((0.0, 0.0, 3.1), (0.0, 0.0, -3.1)) == pytest.approx(2 * math.pi - 6.2)


def test_drives_refuse_what_they_cannot_do():
    with pytest.raises(MtrmapError, match=r"turns on the spot at \(1.00, 2.00\).*ackermann"):
        ACKERMANN.refuse_turns_on_spot("(1.00, 2.00)")
    SKID.refuse_turns_on_spot("(1.00, 2.00)")  # it can
    with pytest.raises(MtrmapError, match="one of ackermann, skid, differential, got 'tank'"):
        drive_of("tank")
    with pytest.raises(MtrmapError, match="got 'tank'"):
        RobotSpec(drive="tank")


def test_no_module_but_drives_tells_drives_apart_by_name():
    """A string literal naming a drive outside mtrmap/drives.py is a drive-type test waiting to
    be missed when a drive is added (docstrings and comments aside: whole-string literals
    only)."""
    names = {repr(n) for n in DRIVES} | {f'"{n}"' for n in DRIVES}
    found = []
    for path in sorted(SRC.rglob("*.py")):
        if path.name == "drives.py":
            continue
        tokens = tokenize.generate_tokens(io.StringIO(path.read_text()).readline)
        for tok in tokens:
            if tok.type == tokenize.STRING and tok.string in names:
                found.append(f"{path.relative_to(SRC)}:{tok.start[0]} {tok.string}")
    assert not found, "\n".join(found)
