"""Replanning with hysteresis: the planner node of the closed loop.

Each cycle the robot plans again from where it is, on what it knows now. A new plan replaces
the one being followed only when the current one has become invalid (a pose on it is now
forbidden) or the new one is clearly cheaper: its cost is below ``1 - gain`` times the cost
of what is left of the current one, both on the new costmap. Without that, two plans of about
the same cost would alternate as noise moves their costs, and the robot would dither.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from mtrmap.errors import MtrmapError
from mtrmap.plan.costmap import DirectionalCostmap
from mtrmap.plan.hybrid_astar import NoPathError, PlannerConfig, plan_path

LOOKAHEAD_POSES = 60  # 3 m of a plan sampled every 0.05 m
# The robot this far from the nearest pose of its plan, or turned this far from that pose's
# heading, can no longer follow it: the follower strays by at most 3.3 cm (benchmarks/
# follower.py), but after backing up to a cusp the robot can face 50 deg off the plan's next
# part, which an Ackermann robot cannot turn onto in place; kept, that plan drove it off the
# causeway. The plan is then made afresh from where the robot stands.
MAX_DEVIATION_M = 0.25
MAX_HEADING_DEVIATION_RAD = math.radians(25.0)
MAX_EXPANSIONS = 50_000  # mtrmap plan's budget: the most a standing robot searches


@dataclass(frozen=True)
class Decision:
    """What one replanning cycle decided.

    Attributes:
        path: (N, 3) the poses to follow from now on, or None (no plan).
        directions: (N,) int8 +1 forward, -1 backward into each pose (None with no plan).
        replanned: the path is a new plan.
        reason: "" or why there is no plan: "no path" (the planner proved the goal out of
            reach on what is known, unknown cells counted at their cost), "search budget" (it
            stopped at its expansion limit: no proof, try again next cycle), or the planner's
            word on a forbidden goal.
        planned_cost: the new plan's cost (nan if the planner found none).
    """

    path: np.ndarray | None
    replanned: bool
    reason: str
    planned_cost: float
    directions: np.ndarray | None = None


class Replanner:
    """Holds the plan being followed and decides when a new one replaces it."""

    def __init__(
        self, cfg: PlannerConfig, gain: float = 0.15, stand_m: tuple[float, float] = (0.49, 0.43)
    ):
        if not 0 <= gain < 1:
            raise MtrmapError(f"the replanning gain must be in [0, 1), got {gain}")
        self.cfg, self.gain, self.stand_m = cfg, gain, stand_m
        self.path: np.ndarray | None = None
        self.directions: np.ndarray | None = None
        self.replans = 0

    def update(
        self,
        costmap: DirectionalCostmap,
        pose: tuple[float, float, float],
        goal: tuple[float, float, float | None],
        stuck: bool = False,
        budget_scale: int = 1,
        committed: bool = False,
    ) -> Decision:
        """Plan from ``pose`` to ``goal`` on ``costmap`` and keep or replace the current plan;
        ``stuck``: the robot did not move along the current plan last cycle (pressed against
        something the map let it near), so the current plan is dropped. ``committed``: the
        robot is in the middle of crossing something (tilted over a step's edge or a ramp's
        lip) and keeps the current plan as it is, whatever the map now says of it: stopping
        or backing there leaves it hung, and its tipped lidar sees that ground worst.

        The cells under the robot, a rectangle of half sides ``stand_m`` (along, across its
        heading: its own plus the costmap's margin), count as unknown (at their cost): the
        robot stands there, and a start that the map forbids would leave it no plan."""
        remaining = None if stuck else self._remaining(pose)
        if committed and remaining is not None and (remaining[1] >= 0).all():  # none backward
            return self._keep(remaining, math.nan)
        costmap = costmap.without_footprint(*pose, *self.stand_m)
        turn_cost = self.cfg.point_turn_cost_m if self.cfg.point_turns else 0.0
        current = math.inf if remaining is None else costmap.path_cost(*remaining, turn_cost)
        try:
            budget = min(self.cfg.max_expansions * budget_scale, MAX_EXPANSIONS)
            cfg = dataclasses.replace(self.cfg, max_expansions=budget)
            plan = plan_path(costmap, pose, goal, cfg)
        except NoPathError as err:  # a proof, or only this cycle's search budget spent
            plan, why = None, "search budget" if err.exhausted else "no path"
        except MtrmapError as err:  # the goal is forbidden on what the robot knows
            plan, why = None, str(err)
        if plan is None:
            if math.isfinite(current):
                return self._keep(remaining, math.nan)
            self.path = self.directions = None
            return Decision(None, False, why, math.nan)
        if plan.cost < (1 - self.gain) * current:
            self.path, self.directions = plan.poses, plan.directions
            self.replans += 1
            return Decision(plan.poses, True, "", plan.cost, plan.directions)
        return self._keep(remaining, plan.cost)

    def _keep(self, remaining, planned_cost: float) -> Decision:
        self.path, self.directions = remaining
        return Decision(remaining[0], False, "", planned_cost, remaining[1])

    def _remaining(self, pose):
        """(poses, directions) of the current plan from the pose nearest the robot on, or
        None (no plan, or the robot is off it: :data:`MAX_DEVIATION_M`,
        :data:`MAX_HEADING_DEVIATION_RAD`). The nearest is sought among the next 3 m of the
        plan only, so a plan that reverses and comes back past the same spot is not cut
        short."""
        if self.path is None or len(self.path) < 2:
            return None
        window = self.path[:LOOKAHEAD_POSES]
        distance = np.hypot(window[:, 0] - pose[0], window[:, 1] - pose[1])
        off = np.abs((window[:, 2] - pose[2] + math.pi) % (2 * math.pi) - math.pi)
        # of poses at one place (a turn on the spot) the one nearest the robot's heading
        near = distance <= distance.min() + 1e-3
        i = int(np.flatnonzero(near)[np.argmin(off[near])])
        if len(self.path) - i < 2:
            return None
        turned = float(off[i])
        if distance[i] > MAX_DEVIATION_M or turned > MAX_HEADING_DEVIATION_RAD:
            return None  # no longer followable from here: plan afresh
        return self.path[i:], self.directions[i:]
