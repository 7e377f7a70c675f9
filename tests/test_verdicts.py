"""Issue 41: planning within the cycle (a search that stops and goes on), what the robot felt
overriding what it saw (bumps), goals judged from near, and a reason for every run's end (the
give-up rule of mtrmap.navigation.verdict)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mtrmap.grid import MTrMap
from mtrmap.navigation.loop import NavigateConfig
from mtrmap.navigation.replanner import BUDGET, PROVED, SEARCHING, Replanner
from mtrmap.navigation.verdict import Judge
from mtrmap.plan.costmap import CostConfig, DirectionalCostmap
from mtrmap.plan.hybrid_astar import NoPathError, PlannerConfig, Search, plan_path

RES = 0.04
START, GOAL = (-3.0, 0.0, 0.0), (3.0, 0.0, None)
STAND = (0.49, 0.43)  # the Hunter SE's footprint grown by the margin: half sides, m


def costmap(blocked=None, value=0.95, unknown_cost=1.0) -> DirectionalCostmap:
    """10 m x 10 m at P ``value``, P 0 on the (250, 250) mask ``blocked``."""
    trav = np.full((8, 250, 250), value, np.float32)
    if blocked is not None:
        trav[:, blocked] = 0.0
    mtr = MTrMap(resolution=RES, origin=(-5.0, -5.0), trav=trav)
    return DirectionalCostmap.from_mtrmap(mtr, 0.41, CostConfig(unknown_cost=unknown_cost))


def wall() -> np.ndarray:
    """Across the straight line from START to GOAL, x -0.2..0.2, y -1..1."""
    mask = np.zeros((250, 250), bool)
    mask[100:150, 120:130] = True
    return mask


def cup() -> np.ndarray:
    """A U open to the west round x -1..1.2, y -1.2..1.2: a robot at (0.5, 0) facing east must
    back out to turn (7,000 expansions at a 1.75 m radius)."""
    mask = np.zeros((250, 250), bool)
    mask[95:155, 150:155] = True
    mask[95:100, 100:155] = True
    mask[150:155, 100:155] = True
    return mask


IN_CUP, OUT_EAST = (0.5, 0.0, 0.0), (3.5, 0.0, None)


def ring_round(x: float, y: float) -> np.ndarray:
    rows, cols = np.indices((250, 250))
    d = np.hypot(rows - (y + 5) / RES, cols - (x + 5) / RES)
    return (d > 20) & (d < 26)


# --- a search that stops and goes on ---------------------------------------------------------


def test_a_search_in_small_steps_finds_the_plan_of_one_call():
    cfg = PlannerConfig(turning_radius_m=1.75, reverse=True)
    whole = plan_path(costmap(cup()), IN_CUP, OUT_EAST, cfg)
    search = Search(costmap(cup()), IN_CUP, OUT_EAST, cfg)
    steps, plan = 0, None
    while plan is None:
        plan = search.step(max_expansions=1000)
        steps += 1
    assert steps == math.ceil(whole.expansions / 1000)  # it paused, and went on
    assert plan.expansions == whole.expansions
    assert plan.cost == pytest.approx(whole.cost)
    assert np.allclose(plan.poses, whole.poses)


def test_a_search_stops_at_its_deadline_and_a_walled_goal_is_a_proof():
    search = Search(costmap(cup()), IN_CUP, OUT_EAST, PlannerConfig(1.75, reverse=True))
    assert search.step(deadline=0.0) is None and search.expansions == 0  # past: no expansion
    assert search.step(max_expansions=10) is None and search.expansions == 10
    with pytest.raises(NoPathError) as err:
        Search(costmap(ring_round(3.0, 0.0)), START, GOAL, PlannerConfig(1.75))
    assert not err.value.exhausted  # a proof, not a budget


def test_a_standing_robot_s_search_goes_on_next_cycle_where_it_stopped():
    """A cycle's budget (2,000 expansions) is too little to get out of the cup: the first
    cycles say "searching" with no plan, and the plan comes from one search whose expansions
    over the cycles add up to those of a single call."""
    cfg = PlannerConfig(turning_radius_m=1.75, reverse=True)
    stand = (0.49, 0.43)  # the replanner plans with the cells under the robot unknown
    alone = plan_path(costmap(cup()).without_footprint(*IN_CUP, *stand), IN_CUP, OUT_EAST, cfg)
    replanner = Replanner(cfg, stand_m=stand, cycle_expansions=2000)
    spent, decision = 0, None
    for _ in range(10):
        decision = replanner.update(costmap(cup()), IN_CUP, OUT_EAST)
        spent += decision.expansions
        if decision.path is not None:
            break
        assert decision.reason == SEARCHING
    assert decision.replanned and spent == alone.expansions


def test_a_robot_that_moved_searches_afresh_and_a_spent_search_says_so():
    cfg = PlannerConfig(turning_radius_m=1.75, reverse=True, max_expansions=100)
    replanner = Replanner(cfg, stand_m=STAND, cycle_expansions=60)
    first = replanner.update(costmap(cup()), IN_CUP, OUT_EAST)
    assert first.reason == SEARCHING and first.expansions == 60
    moved = replanner.update(costmap(cup()), (0.4, 0.0, 0.0), OUT_EAST)  # a new search
    assert moved.reason == SEARCHING and moved.expansions == 60
    spent = replanner.update(costmap(cup()), (0.4, 0.0, 0.0), OUT_EAST)
    assert spent.reason == BUDGET and spent.expansions == 40  # 100 in all


def test_a_plan_found_on_an_older_map_is_not_followed_where_the_new_map_forbids_it():
    """The search out of the cup began on a map with the cup's west side open; meanwhile a
    wall showed up there, across the way the search found: that plan is refused, and the
    search starts afresh on the new map."""
    cfg = PlannerConfig(turning_radius_m=1.75, reverse=True)
    replanner = Replanner(cfg, stand_m=STAND, cycle_expansions=2000)
    assert replanner.update(costmap(cup()), IN_CUP, OUT_EAST).reason == SEARCHING
    closed = cup()
    closed[95:155, 40:45] = True  # x = -3.4: a wall across the open west, y -1.2..1.2
    decisions = [replanner.update(costmap(closed), IN_CUP, OUT_EAST) for _ in range(12)]
    found = [d for d in decisions if d.path is not None]
    assert found, [d.reason for d in decisions]
    assert np.isfinite(costmap(closed).path_cost(found[0].path, found[0].directions))


# --- bumps -------------------------------------------------------------------------------


def test_a_bump_forbids_driving_into_where_the_robot_was_held():
    cfg = PlannerConfig(turning_radius_m=1.75, reverse=True)
    replanner = Replanner(cfg, stand_m=STAND)
    first = replanner.update(costmap(), START, GOAL)
    assert first.replanned
    held = (-1.0, 0.0, 0.0)  # it drove 2 m and met something its map did not show
    replanner.update(costmap(), held, GOAL)
    after = replanner.update(costmap(), held, GOAL, stuck=True)
    assert replanner.bumps and after.path is not None
    front = np.array([-1.0 + 0.41, 0.0])
    forward = after.path[after.directions > 0]
    near = np.hypot(*(forward[:, :2] - front).T) < 0.3
    heading = np.abs(np.angle(np.exp(1j * forward[near, 2])))
    assert (heading > math.radians(30)).all()  # nothing drives straight into it again
    bumped = replanner.with_bumps(costmap())
    assert bumped.probability(-0.9, 0.0, 0.0) == 0.0  # into it: forbidden
    assert bumped.probability(-0.9, 0.0, math.pi) > 0.9  # away from it: as mapped


# --- goals seen from afar ----------------------------------------------------------------


def test_a_forbidden_goal_is_a_verdict_only_from_near_enough():
    goal_cells = np.zeros((250, 250), bool)
    goal_cells[115:135, 190:210] = True  # the goal's own cells, at (3, 0), read P 0
    cfg = PlannerConfig(turning_radius_m=1.75)
    looker = dict(stand_m=STAND, look_m=3.0)
    far = Replanner(cfg, **looker).update(costmap(goal_cells), START, GOAL)
    assert far.path is not None and not far.goal_forbidden  # 6 m away: go and look
    near = Replanner(cfg, **looker).update(costmap(goal_cells), (1.0, 0.0, 0.0), GOAL)
    assert near.path is None and near.goal_forbidden and "forbidden" in near.reason


# --- the give-up rule --------------------------------------------------------------------


def judge(**kw) -> Judge:
    return Judge.of(NavigateConfig(**kw), turns_on_spot=False)


def test_standing_without_a_plan_is_never_a_stall():
    j = judge(stall_time_s=2.0, plan_wait_s=10.0)
    for i in range(19):  # 9.5 s standing, searching
        assert j.standing(0.5 * i, SEARCHING, 100) == ""
    detail = j.standing(10.0, SEARCHING, 100)
    assert detail.startswith("no plan after standing 10.0 s (2000 poses searched)")
    assert "not a proof" in detail


def test_driving_and_not_moving_is_a_stall_counted_in_driving_time():
    j = judge(stall_time_s=2.0, stall_distance_m=0.15)
    pose = (1.0, 2.0, 0.0)
    assert j.following(0.5, pose) == ""
    for _ in range(6):  # stands between: no driving time passes
        j.standing(1.0, SEARCHING)
    assert j.following(0.5, pose) == "" and j.following(0.5, pose) == ""
    assert j.following(0.5, pose).startswith("stalled at (1.00, 2.00)")
    moving = judge(stall_time_s=2.0, stall_distance_m=0.15)
    assert all(moving.following(0.5, (0.1 * i, 0.0, 0.0)) == "" for i in range(20))
    to_and_fro = judge(stall_time_s=2.0, stall_distance_m=0.15)  # moving, if going nowhere
    assert all(to_and_fro.following(0.5, (0.1 * (i % 2), 0.0, 0.0)) == "" for i in range(20))


def test_a_proof_gives_up_after_give_up_cycles_and_a_spent_budget_at_once():
    j = judge(give_up_cycles=3)
    assert j.standing(0.0, PROVED) == "" and j.standing(0.5, PROVED) == ""
    assert j.standing(1.0, PROVED).startswith("proved: no way to the goal")
    again = judge(give_up_cycles=3)
    again.standing(0.0, PROVED)
    again.following(0.5, (0, 0, 0))  # a plan between: the count starts again
    assert again.standing(1.0, PROVED) == "" and again.standing(1.5, PROVED) == ""
    assert "not a proof" in judge().standing(0.0, BUDGET, 50_000)
    forbidden = judge(give_up_cycles=1).standing(0.0, "the goal (3, 0) is forbidden")
    assert forbidden == "the goal (3, 0) is forbidden"


@pytest.mark.parametrize("field", ["plan_wait_s", "look_m", "plan_time_s"])
def test_the_new_settings_refuse_values_out_of_range(field):
    from mtrmap.errors import MtrmapError

    with pytest.raises(MtrmapError, match=field):
        NavigateConfig(**{field: -1.0})
