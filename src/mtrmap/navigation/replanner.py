"""Replanning with hysteresis: the planner node of the closed loop.

Each cycle the robot plans again from where it is, on what it knows now. A new plan replaces
the one being followed only when the current one has become invalid (a pose on it is now
forbidden) or the new one is clearly cheaper: its cost is below ``1 - gain`` times the cost
of what is left of the current one, both on the new costmap. Without that, two plans of about
the same cost would alternate as noise moves their costs, and the robot would dither.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mtrmap.errors import MtrmapError
from mtrmap.plan.costmap import DirectionalCostmap
from mtrmap.plan.hybrid_astar import NoPathError, PlannerConfig, plan_path


@dataclass(frozen=True)
class Decision:
    """What one replanning cycle decided.

    Attributes:
        path: (N, 3) the poses to follow from now on, or None (no plan).
        replanned: the path is a new plan.
        reason: "" or why there is no plan ("no path": the planner exhausted the map;
            or the planner's word on an invalid start).
        planned_cost: the new plan's cost (nan if the planner found none).
    """

    path: np.ndarray | None
    replanned: bool
    reason: str
    planned_cost: float


class Replanner:
    """Holds the plan being followed and decides when a new one replaces it."""

    def __init__(self, cfg: PlannerConfig, gain: float = 0.15, stand_radius_m: float = 0.55):
        if not 0 <= gain < 1:
            raise MtrmapError(f"the replanning gain must be in [0, 1), got {gain}")
        self.cfg, self.gain, self.stand_radius_m = cfg, gain, stand_radius_m
        self.path: np.ndarray | None = None
        self.replans = 0

    def update(
        self,
        costmap: DirectionalCostmap,
        pose: tuple[float, float, float],
        goal: tuple[float, float, float | None],
    ) -> Decision:
        """Plan from ``pose`` to ``goal`` on ``costmap`` and keep or replace the current plan.

        The cells within ``stand_radius_m`` of the robot count as unknown (at their cost):
        the robot stands there, and a start that the map forbids would leave it no plan."""
        costmap = costmap.without_disc(pose[0], pose[1], self.stand_radius_m)
        remaining = self._remaining(pose)
        current = math.inf if remaining is None else costmap.path_cost(remaining)
        try:
            plan = plan_path(costmap, pose, goal, self.cfg)
        except NoPathError:
            plan, why = None, "no path"
        except MtrmapError as err:  # the robot stands where the map now forbids it
            plan, why = None, str(err)
        if plan is None:
            if math.isfinite(current):
                self.path = remaining
                return Decision(remaining, False, "", math.nan)
            self.path = None
            return Decision(None, False, why, math.nan)
        if plan.cost < (1 - self.gain) * current:
            self.path = plan.poses
            self.replans += 1
            return Decision(plan.poses, True, "", plan.cost)
        self.path = remaining
        return Decision(remaining, False, "", plan.cost)

    def _remaining(self, pose) -> np.ndarray | None:
        """The current plan from the pose nearest the robot on, or None."""
        if self.path is None or len(self.path) < 2:
            return None
        d = np.hypot(self.path[:, 0] - pose[0], self.path[:, 1] - pose[1])
        i = int(np.argmin(d))
        rest = self.path[i:]
        return rest if len(rest) >= 2 else None
