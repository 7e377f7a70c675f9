"""Replanning with hysteresis, within the cycle: the planner node of the closed loop.

Each cycle the robot plans again from where it is, on what it knows now. A new plan replaces
the one being followed only when the current one has become invalid (a pose on it is now
forbidden) or the new one is clearly cheaper: its cost is below ``1 - gain`` times the cost
of what is left of the current one, both on the new costmap. Without that, two plans of about
the same cost would alternate as noise moves their costs, and the robot would dither.

**Anytime.** A cycle's search stops at its budget (``cycle_expansions`` and ``cycle_s`` of
compute), so that planning fits the cycle. The robot keeps following its current plan while
the search goes on; a robot without a plan stands, and its search goes on next cycle where it
stopped (its open list kept: :class:`~mtrmap.plan.hybrid_astar.Search`), what it expands
from then on read on the newest costmap, until it finds a plan, proves there is none, or
spends the planner's whole ``max_expansions``. A plan found that way is checked on the newest
costmap before it is followed, as far as the robot drives before the next check (its first
poses were expanded on an older map); where that is no longer allowed the search goes on
(restarting it lost every cycle's work while the standing robot's map moved by its noise).

**Bumps.** A robot that followed its plan for a cycle and did not move was held by something
its map let it near (a stair's nosing, a rock under the chassis). What it felt overrides what
it saw: the poses that would drive into that spot again (its front, or rear when backing, at
the headings within 60 degrees of the one it was driving in) are forbidden from then on.

**Goals seen from afar.** A goal whose own cells the map forbids is no verdict while the robot
is farther than ``look_m`` from it: a few distant returns make poor heights. Until then the
goal's cells count as unknown (at their cost), so the robot drives nearer and looks.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from mtrmap.errors import MtrmapError
from mtrmap.plan.costmap import DirectionalCostmap
from mtrmap.plan.hybrid_astar import NoPathError, PlannerConfig, Search

LOOKAHEAD_POSES = 60  # 3 m of a plan sampled every 0.05 m
# The robot this far from the nearest pose of its plan, or turned this far from that pose's
# heading, can no longer follow it: the follower strays by at most 3.3 cm (benchmarks/
# follower.py), but after backing up to a cusp the robot can face 50 deg off the plan's next
# part, which an Ackermann robot cannot turn onto in place; kept, that plan drove it off the
# causeway. The plan is then made afresh from where the robot stands.
MAX_DEVIATION_M = 0.25
MAX_HEADING_DEVIATION_RAD = math.radians(25.0)
MAX_EXPANSIONS = 50_000  # mtrmap plan's budget: the most one search spends, over its cycles
# A standing robot's search goes on next cycle only from where it began: the robot within
# this of that pose (a robot held by its brakes creeps by millimetres).
RESUME_M, RESUME_RAD = 0.03, math.radians(3.0)
# A bump forbids the poses whose front (or rear, backing) comes within the stand area's half
# width of where the robot was held, at headings within BUMP_RAD of the one it drove in.
BUMP_RAD = math.radians(60.0)
# A plan a resumed search found is checked on the newest map this far along (m): the next
# cycle's drive and more (0.5 s at 0.5 m/s is 0.25 m), the rest checked next cycle.
CHECK_AHEAD_M = 1.5
# Why there is no plan (Decision.reason), besides the planner's words on a forbidden goal.
PROVED, SEARCHING, BUDGET = "no path", "searching", "search budget"


@dataclass(frozen=True)
class Decision:
    """What one replanning cycle decided.

    Attributes:
        path: (N, 3) the poses to follow from now on, or None (no plan).
        directions: (N,) int8 +1 forward, -1 backward into each pose (None with no plan).
        replanned: the path is a new plan.
        reason: "" or why there is no plan: :data:`PROVED` (the planner proved the goal out
            of reach on what is known, unknown cells counted at their cost), :data:`SEARCHING`
            (this cycle's budget ran out: the search goes on next cycle), :data:`BUDGET` (a
            search spent all of ``max_expansions`` without a plan: no proof), or the
            planner's word on a forbidden goal (``goal_forbidden`` True).
        planned_cost: the new plan's cost (nan if the planner found none).
        expansions: poses the search expanded this cycle.
        goal_forbidden: the goal's own cells are forbidden on the map, seen from within
            ``look_m`` (or no plan gets the robot nearer).
    """

    path: np.ndarray | None
    replanned: bool
    reason: str
    planned_cost: float
    directions: np.ndarray | None = None
    expansions: int = 0
    goal_forbidden: bool = False


class Replanner:
    """Holds the plan being followed, the search under way and the bumps felt, and decides
    when a new plan replaces the current one (module docstring).

    Args:
        cfg: the planner; ``cfg.max_expansions`` is one search's whole budget.
        gain: hysteresis, in [0, 1).
        stand_m: half sides (along, across) of the cells under the robot that count as
            unknown when it plans from where it stands: its footprint grown by the costmap's
            margin (:func:`mtrmap.navigation.loop.loop_replanner`).
        cycle_expansions, cycle_s: one cycle's search budget (None: no limit).
        look_m: a forbidden goal is a verdict only from this near (module docstring).
    """

    def __init__(
        self,
        cfg: PlannerConfig,
        gain: float = 0.15,
        *,
        stand_m: tuple[float, float],
        cycle_expansions: int | None = None,
        cycle_s: float | None = None,
        look_m: float = 0.0,
    ):
        if not 0 <= gain < 1:
            raise MtrmapError(f"the replanning gain must be in [0, 1), got {gain}")
        self.cfg, self.gain, self.stand_m = cfg, gain, stand_m
        self.cycle_expansions, self.cycle_s, self.look_m = cycle_expansions, cycle_s, look_m
        self.path: np.ndarray | None = None
        self.directions: np.ndarray | None = None
        self.replans = 0
        self.bumps: list[tuple[float, float, float]] = []  # (x, y, heading of travel)
        self._search: Search | None = None
        self._goal_unknown = False  # the search counts a forbidden goal's cells as unknown
        self._finder: Search | None = None  # the search this cycle stepped

    def update(
        self,
        costmap: DirectionalCostmap,
        pose: tuple[float, float, float],
        goal: tuple[float, float, float | None],
        stuck: bool = False,
        committed: bool = False,
    ) -> Decision:
        """Plan from ``pose`` to ``goal`` on ``costmap`` and keep or replace the current plan;
        ``stuck``: the robot did not move along the current plan last cycle (pressed against
        something the map let it near): a bump is recorded where it was held and the current
        plan is dropped. ``committed``: the robot is in the middle of crossing something
        (tilted over a step's edge or a ramp's lip) and keeps the current plan as it is,
        whatever the map now says of it: stopping or backing there leaves it hung, and its
        tipped lidar sees that ground worst.

        The cells under the robot, a rectangle of half sides ``stand_m`` (along, across its
        heading: its own plus the costmap's margin), count as unknown (at their cost): the
        robot stands there, and a start that the map forbids would leave it no plan."""
        if stuck:
            self._bump(pose, costmap.front_offset_m)
        remaining = None if stuck else self._remaining(pose)
        if committed and remaining is not None and (remaining[1] >= 0).all():  # none backward
            return self._keep(remaining, math.nan)
        costmap = self.with_bumps(costmap).without_footprint(*pose, *self.stand_m)
        turn_cost = self.cfg.point_turn_cost_m if self.cfg.point_turns else 0.0
        current = math.inf if remaining is None else costmap.path_cost(*remaining, turn_cost)
        plan, why, spent, forbidden, resumed = self._search_step(costmap, pose, goal)
        if plan is not None and resumed and not self._allowed_ahead(plan, costmap, goal):
            # partly found on an older map, and what the robot would drive next is not
            # allowed on this one: search on
            plan, why, self._search = None, SEARCHING, self._finder
        if plan is None:
            if math.isfinite(current):
                return self._keep(remaining, math.nan, spent)
            self.path = self.directions = None
            return Decision(None, False, why, math.nan, expansions=spent, goal_forbidden=forbidden)
        if plan.cost < (1 - self.gain) * current:
            self.path, self.directions = plan.poses, plan.directions
            self.replans += 1
            return Decision(plan.poses, True, "", plan.cost, plan.directions, spent)
        return self._keep(remaining, plan.cost, spent)

    def _search_step(self, costmap, pose, goal):
        """(plan or None, why not, expansions this cycle, goal forbidden, resumed): go on
        with the search under way where it still applies (resumed), or begin one, for one
        cycle's budget."""
        search = self._search
        resumed = search is not None and self._resumable(search, pose, goal)
        if not resumed:
            try:
                search = self._begin(costmap, pose, goal)
            except NoPathError:
                return None, PROVED, 0, False, False
            except MtrmapError as err:  # the goal is forbidden, seen from near enough
                return None, str(err), 0, True, False
        else:  # what it expands from now on reads the newest map
            search.use_map(self._as_searched(costmap, goal))
        self._finder = search
        before = search.expansions
        deadline = None if self.cycle_s is None else time.perf_counter() + self.cycle_s
        try:
            plan = search.step(self.cycle_expansions, deadline)
        except NoPathError:
            self._search = None
            return None, PROVED, search.expansions - before, False, resumed
        spent = search.expansions - before
        if plan is not None or search.spent:
            self._search = None
            return plan, ("" if plan is not None else BUDGET), spent, False, resumed
        self._search = search
        return None, SEARCHING, spent, False, resumed

    def _allowed_ahead(self, plan, costmap: DirectionalCostmap, goal) -> bool:
        """The plan's first :data:`CHECK_AHEAD_M` (what the robot drives before the next
        cycle checks the rest as the current plan) is allowed on ``costmap``. Not the whole
        plan: the search's own check samples its arcs, the resampled plan is read every
        5 cm, and a pose between two allowed samples can read forbidden beside an edge, which
        rejected every plan of a standing robot (it then stood 30 s)."""
        steps = np.hypot(*np.diff(plan.poses[:, :2], axis=0).T)
        n = int(np.searchsorted(np.cumsum(steps), CHECK_AHEAD_M)) + 2
        turn_cost = self.cfg.point_turn_cost_m if self.cfg.point_turns else 0.0
        ahead = plan.poses[:n], plan.directions[:n]
        return math.isfinite(self._as_searched(costmap, goal).path_cost(*ahead, turn_cost))

    def _begin(self, costmap: DirectionalCostmap, pose, goal) -> Search:
        """A new search from ``pose``; while the robot is farther than ``look_m`` from the
        goal, a goal whose own cells are forbidden counts them as unknown."""
        self._goal_unknown = False
        try:
            return Search(costmap, pose, goal, self.cfg)
        except NoPathError:
            raise
        except MtrmapError:
            if math.hypot(goal[0] - pose[0], goal[1] - pose[1]) <= self.look_m:
                raise
            self._goal_unknown = True
            return Search(self._as_searched(costmap, goal), pose, goal, self.cfg)

    def _as_searched(self, costmap: DirectionalCostmap, goal) -> DirectionalCostmap:
        """``costmap`` as the search under way reads it: with the goal's cells unknown while
        it looks at a forbidden goal from afar."""
        if not self._goal_unknown:
            return costmap
        gx, gy, gyaw = goal
        half = max(self.stand_m)  # any heading of the goal: its widest stand
        along, across = (half, half) if gyaw is None else self.stand_m
        return costmap.without_footprint(gx, gy, gyaw or 0.0, along, across)

    def _resumable(self, search: Search, pose, goal) -> bool:
        """The search began where the robot still stands, for the same goal."""
        x, y, yaw = search.start
        turned = abs(math.remainder(pose[2] - yaw, 2 * math.pi))
        near = math.hypot(pose[0] - x, pose[1] - y) <= RESUME_M and turned <= RESUME_RAD
        return near and tuple(search.goal) == tuple(goal) and not search.spent

    def _bump(self, pose, front_m: float) -> None:
        """Remember where the robot was held: its front (its rear if it was backing) and the
        heading it was driving in."""
        backing = self.directions is not None and len(self.directions) > 1 and (
            self.directions[1] < 0)  # fmt: skip
        heading = pose[2] + (math.pi if backing else 0.0)
        x = pose[0] + front_m * math.cos(heading)
        y = pose[1] + front_m * math.sin(heading)
        self.bumps.append((x, y, heading))
        self._search = None

    def with_bumps(self, costmap: DirectionalCostmap) -> DirectionalCostmap:
        """``costmap`` with the poses that drive into a bump forbidden (module docstring)."""
        if not self.bumps:
            return costmap
        return costmap.forbidding(self.bumps, self.stand_m[1], BUMP_RAD)

    def _keep(self, remaining, planned_cost: float, expansions: int = 0) -> Decision:
        self.path, self.directions = remaining
        return Decision(remaining[0], False, "", planned_cost, remaining[1], expansions)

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
