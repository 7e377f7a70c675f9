"""When a navigating robot stops, and why: the give-up rule of ``mtrmap navigate`` (and of
``mtrmap ros2 navigate``, which judges the ROS 2 graph's run by the same rule).

Each cycle the judge is told where the robot is and what the planner decided. A run ends:

- **stall**: the robot was following a plan, was commanded to move, and in ``stall_time_s``
  of such commanded time travelled less than ``stall_distance_m`` (a robot that turns on the
  spot also turned less than :data:`STALL_TURN_RAD`): the physics held it. Time spent
  standing without a plan is never a stall, and neither is driving to and fro (the distance
  is the one travelled, not the displacement): that ends, if nothing else does, in a time out;
- **no path**: the planner proved the goal out of reach on what the robot knows (unknown
  cells at their cost) in ``give_up_cycles`` cycles in a row, or found the goal's own cells
  forbidden after looking at them from near enough (:class:`~mtrmap.navigation.replanner.
  Replanner`'s ``look_m``); or the robot stood without a plan while its search ran on until
  it spent its whole budget or ``plan_wait_s`` passed: no proof, which the detail says;
- **time out**: the run's time limit passed (checked by the loop, as are reached, tilt and the
  plant's failures).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from mtrmap.navigation.replanner import BUDGET, PROVED, SEARCHING

# Turning less than this on the spot in stall_time_s, as well as moving less than
# stall_distance_m, is a stall (a skid robot turning round moves little).
STALL_TURN_RAD = math.radians(30.0)


@dataclass
class Judge:
    """The give-up rule's state over one run (module docstring).

    Args:
        stall_time_s, stall_distance_m, give_up_cycles, plan_wait_s: the rule's settings
            (:class:`~mtrmap.navigation.loop.NavigateConfig` documents them).
        turns_on_spot: the robot turns on the spot, which counts as moving.
    """

    stall_time_s: float
    stall_distance_m: float
    give_up_cycles: int
    plan_wait_s: float
    turns_on_spot: bool = False
    commanded_s: float = 0.0  # time spent following a plan
    # (commanded_s, distance travelled, angle turned, pose) while following
    history: list = field(default_factory=list)
    refusals: int = 0  # cycles in a row in which the planner proved or refused
    standing_since: float | None = None  # when the robot last began to stand without a plan
    expansions: int = 0  # the standing robot's search so far

    @classmethod
    def of(cls, cfg, turns_on_spot: bool) -> Judge:
        """The judge for a :class:`~mtrmap.navigation.loop.NavigateConfig`."""
        return cls(cfg.stall_time_s, cfg.stall_distance_m, cfg.give_up_cycles, cfg.plan_wait_s,
                   turns_on_spot)  # fmt: skip

    def following(self, period_s: float, pose: tuple[float, float, float]) -> str:
        """The robot followed a plan for ``period_s`` and is now at ``pose``: "" or why it
        stalled."""
        self.refusals, self.standing_since, self.expansions = 0, None, 0
        if not self.history:
            self.history.append((self.commanded_s, 0.0, 0.0, pose))
        _, travelled, turned, last = self.history[-1]
        travelled += math.hypot(pose[0] - last[0], pose[1] - last[1])
        turned += abs(math.remainder(pose[2] - last[2], 2 * math.pi))
        self.commanded_s += period_s
        self.history.append((self.commanded_s, travelled, turned, pose))
        while len(self.history) > 1 and self.history[1][0] <= self.commanded_s - self.stall_time_s:
            self.history.pop(0)
        t0, travelled0, turned0, _ = self.history[0]
        moved, turned = travelled - travelled0, turned - turned0
        turned = turned if self.turns_on_spot else 0.0
        long_enough = self.commanded_s - t0 >= self.stall_time_s - 1e-9
        if long_enough and moved < self.stall_distance_m and turned < STALL_TURN_RAD:
            return (
                f"stalled at ({pose[0]:.2f}, {pose[1]:.2f}): under "
                f"{100 * self.stall_distance_m:.0f} cm in {self.stall_time_s:g} s of driving"
            )
        return ""

    def standing(self, t: float, why: str, expansions: int = 0) -> str:
        """The planner gave no plan at time ``t`` (s) for the reason ``why`` (a
        :class:`~mtrmap.navigation.replanner.Decision`'s), having expanded ``expansions``
        poses this cycle: "" to go on, or the detail of a "no path" verdict (its words say
        whether it is a proof)."""
        # the stall window keeps its history: standing adds no commanded time to it
        if self.standing_since is None:
            self.standing_since, self.expansions = t, 0
        self.expansions += expansions
        if why in (SEARCHING, BUDGET):
            self.refusals = 0
            waited = t - self.standing_since
            if why == BUDGET or waited >= self.plan_wait_s - 1e-9:
                return (
                    f"no plan after standing {waited:.1f} s ({self.expansions} poses searched): "
                    "not a proof, the goal may be reachable by a way the search did not reach"
                )
            return ""
        self.refusals += 1
        if self.refusals < self.give_up_cycles:
            return ""
        if why == PROVED:
            return (
                "proved: no way to the goal on what the robot has seen, unknown ground "
                f"allowed at its cost ({self.refusals} cycles in a row)"
            )
        return why


def believed_arrival(goal, truth_xy, belief, cfg) -> str:
    """Why a run ends "lost", or "": the robot's estimate ``belief`` (x, y, ...) is within
    half ``cfg.goal_tolerance_m`` of the goal (it believes it has arrived: it aims at the goal,
    not at the tolerance's edge) and its true centre ``truth_xy`` is not within the tolerance
    (checked before this)."""
    if math.dist(goal[:2], belief[:2]) > cfg.goal_tolerance_m / 2:
        return ""
    return (
        f"stopped where it believed the goal was, {math.dist(goal[:2], truth_xy):.2f} m from "
        f"it: its pose estimate was {math.dist(belief[:2], truth_xy):.2f} m off"
    )
