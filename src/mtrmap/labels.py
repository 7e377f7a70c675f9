"""The label converter: raw rollout outcomes -> uni-directional labels (docs/design.md §5).

Thresholds are config (defaults from the paper). A sample is

- statically unsafe (0) if after settling |roll| or |pitch| exceeds its limit, or the robot
  moved more than ``displacement_m``;
- otherwise traversable (1) only if, while driving, |roll| and |pitch| stay below their limits,
  the front-end centre passes the circle's far end within ``time_s`` of the drive command, and
  its lateral offset stays under ``lateral_m``;
- invalid (-1) if the physics failed or the pose could not be simulated.

``max_settle_speed_mps`` is an optional rule beyond the paper's: a robot still sliding faster
than this at the end of the settle is statically unsafe. The paper's rules leave it off, and
so a rear-braked robot that slides slowly down a steep slope (under 50 cm during the settle)
counts as descending it (docs/guide/simulation.md, "What makes downhill traversable").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

TRAVERSABLE, NON_TRAVERSABLE, INVALID = 1, 0, -1


@dataclass(frozen=True)
class LabelThresholds:
    """Label rule thresholds (paper defaults); degrees at this user-facing boundary."""

    roll_deg: float = 45.0
    pitch_deg: float = 45.0
    displacement_m: float = 0.5
    time_s: float = 0.8
    lateral_m: float = 0.06
    max_settle_speed_mps: float | None = None


def label_arrays(
    outcomes: dict[str, np.ndarray], th: LabelThresholds = LabelThresholds()
) -> np.ndarray:
    """Labels (int8: 1, 0, -1) for columns of raw outcomes (names as in RawOutcome)."""
    roll, pitch = math.radians(th.roll_deg), math.radians(th.pitch_deg)
    o = {k: np.asarray(v) for k, v in outcomes.items()}
    static_bad = (
        (o["settle_roll_rad"] > roll)
        | (o["settle_pitch_rad"] > pitch)
        | (o["settle_displacement_m"] > th.displacement_m)
    )
    if th.max_settle_speed_mps is not None:
        static_bad |= o["settle_speed_mps"] > th.max_settle_speed_mps
    passed = np.nan_to_num(o["pass_time_s"], nan=np.inf) <= th.time_s
    steady = (
        (o["max_roll_rad"] < roll)
        & (o["max_pitch_rad"] < pitch)
        & (o["max_lateral_m"] < th.lateral_m)
    )
    label = np.where(~static_bad & passed & steady, TRAVERSABLE, NON_TRAVERSABLE).astype(np.int8)
    label[o["invalid"].astype(bool)] = INVALID
    return label


def label_of(outcome, th: LabelThresholds = LabelThresholds()) -> int:
    """The label of one :class:`~mtrmap.sim.rollout.RawOutcome`."""
    columns = {k: np.array([v]) for k, v in outcome.as_dict().items() if k != "reason"}
    return int(label_arrays(columns, th)[0])
