"""The direction-aware planner: Dubins curves, the costmap's reading of an MTrMap, Hybrid A*
on maps whose answer is known, and ``mtrmap plan``'s exits."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from mtrmap.cli import main
from mtrmap.errors import MtrmapError
from mtrmap.grid import MTrMap
from mtrmap.io import save_elevation
from mtrmap.mapping.mtrmapper import save_mtrmap
from mtrmap.paths import TURN, direction_runs
from mtrmap.plan import dubins
from mtrmap.plan.costmap import CostConfig, DirectionalCostmap, isotropic
from mtrmap.plan.hybrid_astar import NoPathError, PlannerConfig, plan_path

RES, SIDE, FRONT = 0.04, 400, 0.41  # a 16 m map; the Hunter SE's front is 0.41 m ahead
CFG = PlannerConfig(turning_radius_m=1.9)


def blank(p: float = 0.9) -> np.ndarray:
    """(8, SIDE, SIDE) P = ``p`` everywhere but the 22-cell unknown edge of a real MTrMap."""
    trav = np.full((8, SIDE, SIDE), p, np.float32)
    for edge in (np.s_[:, :22], np.s_[:, -22:], np.s_[:, :, :22], np.s_[:, :, -22:]):
        trav[edge] = np.nan
    return trav


def costmap(trav, **cost) -> DirectionalCostmap:
    return DirectionalCostmap(trav, RES, (0.0, 0.0), FRONT, CostConfig(**cost))


def one_way_band(trav: np.ndarray, x0: float, x1: float, allowed_k: int = 4) -> np.ndarray:
    """A north-south band (x0..x1 m) passable only heading ``allowed_k`` (default west): a
    slope the robot may descend but not climb."""
    band = trav[:, :, int(x0 / RES) : int(x1 / RES)]
    band[:] = 0.05
    band[allowed_k - 1 : allowed_k + 2] = 0.95  # +-45 deg around the allowed heading
    return trav


# --- Dubins ---------------------------------------------------------------------------------


def test_dubins_paths_end_at_the_goal_with_their_length(rng):
    for _ in range(300):
        start = (*rng.uniform(-5, 5, 2), rng.uniform(-4, 4))
        goal = (*rng.uniform(-5, 5, 2), rng.uniform(-4, 4))
        length, word, segments = dubins.shortest(start, goal, 1.5)
        poses = dubins.sample(start, word, segments, 1.5, 0.05)
        assert np.hypot(*(poses[-1, :2] - goal[:2])) < 1e-6
        assert abs(math.remainder(poses[-1, 2] - goal[2], 2 * math.pi)) < 1e-6
        travelled = np.hypot(*np.diff(poses[:, :2], axis=0).T).sum()
        assert travelled == pytest.approx(length, rel=0.01, abs=0.01)
        assert length >= np.hypot(*np.subtract(goal[:2], start[:2])) - 1e-9


def test_a_dubins_path_straight_ahead_is_the_straight_line():
    length, word, _ = dubins.shortest((0, 0, 0), (5, 0, 0), 1.9)
    assert length == pytest.approx(5.0) and word in ("LSL", "RSR")


# --- the costmap ------------------------------------------------------------------------------


def test_probability_is_read_at_the_front_and_interpolated_between_headings():
    trav = blank(0.0)
    trav[0] = np.where(np.isnan(trav[0]), np.nan, 0.2)  # east 0.2
    trav[1] = np.where(np.isnan(trav[1]), np.nan, 1.0)  # north-east 1.0
    cm = costmap(trav)
    p = cm.probability(8.0, 8.0, math.radians(22.5))
    assert p == pytest.approx(0.6)  # halfway between the bins
    assert cm.probability(8.0, 8.0, math.radians(10)) == pytest.approx(0.2 + 0.8 * 10 / 45)
    # the front centre is read: a robot whose centre is on the map but whose front is over the
    # unknown edge has no value
    assert np.isnan(cm.probability(SIDE * RES - 1.0, 8.0, 0.0))
    assert np.isfinite(cm.probability(SIDE * RES - 1.0, 8.0, math.pi))


def test_cost_is_one_plus_lambda_times_one_minus_p_and_forbidden_below_the_threshold():
    cm = costmap(blank(), min_probability=0.5, weight=2.0)
    cost = cm.cost_per_metre(np.array([1.0, 0.75, 0.5, 0.49, np.nan]))
    np.testing.assert_allclose(cost[:3], [1.0, 1.5, 2.0])
    assert np.isinf(cost[3:]).all()
    allowed = costmap(blank(), unknown_cost=3.0).cost_per_metre(np.array([np.nan]))
    assert allowed[0] == pytest.approx(4.0)


def test_isotropic_variants_take_the_worst_or_best_heading():
    trav = blank(0.3)
    trav[2] = 0.9
    mtr = MTrMap(resolution=RES, origin=(0, 0), trav=trav)
    assert isotropic(mtr, "min", FRONT).probability(8, 8, math.pi / 2) == pytest.approx(0.3)
    assert isotropic(mtr, "max", FRONT).probability(8, 8, 0.0) == pytest.approx(0.9)
    with pytest.raises(MtrmapError, match="isotropic"):
        isotropic(mtr, "mean", FRONT)


def test_the_margin_keeps_a_wall_beside_unseen_ground_when_unknown_is_allowed():
    """A wall (P = 0) with unseen ground (NaN) beside it: with unknown cells allowed, the wall's
    2-cell margin reaches into the unseen cells and known cells near it, and unseen cells
    farther away stay unknown. With unknown forbidden, unknown ranks lowest and spreads."""
    trav = blank(0.9)
    trav[:, :, 200:210] = 0.0  # the wall: columns 200..209
    trav[:, :, 180:200] = np.nan  # unseen ground west of it
    allowed = costmap(trav, unknown_cost=1.0).trav[0, 200]
    assert (allowed[198:200] == 0).all()  # unseen, within the margin: the wall's P
    assert np.isnan(allowed[180:198]).all()  # unseen, beyond it: unknown
    assert (allowed[200:212] == 0).all() and allowed[212] == pytest.approx(0.9)
    forbidden = costmap(trav).trav[0, 200]
    assert np.isnan(forbidden[178:202]).all() and forbidden[202] == 0 and forbidden[177] > 0.8


def test_the_ground_under_the_robot_is_unknown_and_what_lies_ahead_of_it_is_not():
    cm = costmap(blank(0.2), unknown_cost=1.0)  # forbidden everywhere the map has a value
    stand = cm.without_footprint(8.0, 8.0, math.pi / 4, 0.49, 0.43)
    along = np.array([0.0, 0.3, 0.47, 0.55, -0.47])
    x, y = 8.0 + along * math.cos(math.pi / 4), 8.0 + along * math.sin(math.pi / 4)
    under = stand.trav[0][stand.cells(x, y)[:2]]
    assert np.isnan(under[[0, 1, 2, 4]]).all() and under[3] == pytest.approx(0.2)
    side = stand.cells(8.0 - 0.5 * math.sin(math.pi / 4), 8.0 + 0.5 * math.cos(math.pi / 4))
    assert stand.trav[0][side[:2]] == pytest.approx(0.2)  # beside the robot, past its width
    assert np.isfinite(cm.trav[0][cm.cells(8.0, 8.0)[:2]])  # a copy: the original is kept


def test_backing_up_or_down_a_slope_steeper_than_the_reverse_limits_is_forbidden():
    """A 20 deg ramp rising east, then a 0.3 m drop: backing east up the ramp is forbidden at
    a 15 deg limit, backing west down it and across it are not; backing down the drop is
    forbidden at a 35 deg limit; driving forward is untouched."""
    from mtrmap.grid import ElevationMap

    x = (np.arange(SIDE) + 0.5) * RES
    z = np.clip((x - 6.0) * math.tan(math.radians(20)), 0, 1.0) - 0.3 * (x > 12.0)
    cm = costmap(blank(0.9))
    cm.limit_reverse_slopes(ElevationMap.from_array(np.tile(z, (SIDE, 1)), RES), 15.0, 35.0)
    on_ramp = (7.5, 8.0)
    assert cm.probability(*on_ramp, 0.0, backward=True) == 0  # travelling east: up
    assert cm.probability(*on_ramp, math.pi, backward=True) == pytest.approx(0.9)  # down
    assert cm.probability(*on_ramp, math.pi / 2, backward=True) == pytest.approx(0.9)
    assert cm.probability(*on_ramp, 0.0) == pytest.approx(0.9)  # forward: the MTrMap's
    assert cm.probability(3.0, 8.0, 0.0, backward=True) == pytest.approx(0.9)  # level ground
    assert cm.probability(11.6, 8.0, 0.0, backward=True) == 0  # down the drop
    assert cm.probability(12.4, 8.0, math.pi, backward=True) == 0  # up the drop
    poses = np.array([[7.4, 8.0, math.pi], [7.6, 8.0, math.pi]])  # facing west, backing east
    assert cm.path_cost(poses, np.array([-1, -1])) == math.inf
    assert math.isfinite(cm.path_cost(poses[::-1], np.array([1, 1])))


# --- the search --------------------------------------------------------------------------------


def assert_allowed(cm: DirectionalCostmap, poses: np.ndarray) -> None:
    """Every pose of a path is allowed by its costmap, and the path is dense."""
    p = cm.probability(poses[:, 0], poses[:, 1], poses[:, 2])
    assert (p >= cm.cfg.min_probability).all()
    assert np.hypot(*np.diff(poses[:, :2], axis=0).T).max() <= 0.1 + 1e-9


def test_a_path_on_open_ground_reaches_the_goal_pose():
    cm = costmap(blank())
    plan = plan_path(cm, (2, 2, 0), (13, 12, math.pi / 2), CFG)
    assert np.allclose(plan.poses[0], (2, 2, 0))
    assert np.hypot(*(plan.poses[-1, :2] - (13, 12))) <= CFG.goal_tolerance_m
    assert abs(math.remainder(plan.poses[-1, 2] - math.pi / 2, 2 * math.pi)) <= math.radians(10)
    assert_allowed(cm, plan.poses)
    assert plan.length_m < 1.3 * math.hypot(11, 10) + 2  # no wandering
    curvature = np.abs(np.diff(np.unwrap(plan.poses[:, 2]))) / 0.05
    assert curvature.max() <= 1 / 1.9 * 1.05  # never tighter than the turning radius


def test_a_one_way_slope_is_descended_and_never_climbed():
    trav = one_way_band(blank(), 7.5, 8.5)  # passable heading west only
    cm = costmap(trav)
    west = plan_path(cm, (12, 8, math.pi), (3, 8, None), CFG)
    assert west.length_m < 10.5  # straight through the band
    assert_allowed(cm, west.poses)
    with pytest.raises(NoPathError):  # the band spans the map: east is impossible
        plan_path(cm, (3, 8, 0.0), (12, 8, None), CFG)


def test_no_path_exactly_where_none_exists():
    trav = blank()
    trav[:, :, 190:200] = 0.1  # a wall across the whole map
    with pytest.raises(NoPathError, match="no path"):
        plan_path(costmap(trav), (3, 8, 0.0), (12, 8, None), CFG)
    trav[:, 300:350, 190:200] = 0.9  # a 2 m gap near one end
    plan = plan_path(costmap(trav), (3, 8, 0.0), (12, 8, None), CFG)
    crossing = plan.poses[np.argmin(np.abs(plan.poses[:, 0] - 7.8))]
    assert 12.0 <= crossing[1] <= 14.0  # through the gap
    assert_allowed(costmap(trav), plan.poses)


def test_isotropic_min_refuses_the_slope_and_max_plans_up_it():
    mtr = MTrMap(resolution=RES, origin=(0, 0), trav=one_way_band(blank(), 7.5, 8.5))
    with pytest.raises(NoPathError):
        plan_path(isotropic(mtr, "min", FRONT), (12, 8, math.pi), (3, 8, None), CFG)
    climbing = plan_path(isotropic(mtr, "max", FRONT), (3, 8, 0.0), (12, 8, None), CFG)
    assert climbing.length_m < 10.5  # straight up what the directional map forbids


def test_a_start_or_goal_the_robot_cannot_stand_on_is_refused():
    trav = blank()
    trav[:, 100:120, 100:120] = np.nan
    trav[:, 190:230, 190:230] = 0.1
    cm = costmap(trav)
    cases = [
        ((-1, 8, 0), (12, 8, None), "off the map"),
        ((2, 8, 0), (40, 8, None), "off the map"),
        ((3.6, 4.4, 0), (12, 8, None), "unknown"),
        ((2, 8, 0), (8.4, 8.4, None), "forbidden"),
    ]
    for start, goal, needle in cases:
        with pytest.raises(MtrmapError, match=needle):
            plan_path(cm, start, goal, CFG)


# --- mtrmap plan -------------------------------------------------------------------------------


@pytest.fixture
def scene(tmp_path):
    """A map and its (synthetic) MTrMap with a one-way band, as files."""
    from mtrmap.grid import ElevationMap
    from mtrmap.mapping.mtrmapper import MapResult

    save_elevation(ElevationMap.from_array(np.zeros((SIDE, SIDE)), RES), tmp_path / "map.npz")
    mtr = MTrMap(resolution=RES, origin=(0, 0), trav=one_way_band(blank(), 7.5, 8.5))
    save_mtrmap(MapResult(mtr, np.zeros((SIDE, SIDE), bool)), tmp_path / "mtr.npz")
    return tmp_path


def plan_cli(scene, *args):
    return main(["plan", str(scene / "map.npz"), "--mtrmap", str(scene / "mtr.npz"), *args])


def test_plan_writes_a_dense_path_file(scene, capsys):
    out = scene / "path.csv"
    assert plan_cli(scene, "--start", "12,8,180", "--goal", "3,8", "--out", str(out)) == 0
    rows = list(csv.DictReader(open(out)))
    assert list(rows[0]) == ["x", "y", "yaw_deg"]
    xy = np.array([[float(r["x"]), float(r["y"])] for r in rows])
    assert np.hypot(*np.diff(xy, axis=0).T).max() <= 0.1
    assert abs(float(rows[0]["yaw_deg"])) == pytest.approx(180)
    assert "path of" in capsys.readouterr().out


@pytest.mark.parametrize(
    "start, goal, code, needle",
    [
        ("3,8,0", "12,8", 3, "no path"),
        ("3,8", "12,8", 2, "--start expects X,Y,YAW_DEG"),
        ("3,8,zero", "12,8", 2, "--start expects"),
        ("3,8,0", "12,8,1,2", 2, "--goal expects X,Y[,YAW_DEG]"),
        ("3,8,nan", "12,8", 2, "--start expects"),
        ("3,8,0", "99,8", 2, "off the map"),
        ("0.2,8,0", "12,8", 2, "unknown"),
        ("8,8,0", "12,8", 2, "forbidden"),
    ],
)
def test_plan_exits_3_without_a_path_and_2_for_bad_poses(scene, capsys, start, goal, code, needle):
    out = scene / "path.csv"
    assert plan_cli(scene, "--start", start, "--goal", goal, "--out", str(out)) == code
    assert needle in capsys.readouterr().err
    assert not out.exists()


def test_plan_refuses_an_mtrmap_of_another_grid(scene, capsys, tmp_path):
    from mtrmap.grid import ElevationMap

    save_elevation(ElevationMap.from_array(np.zeros((300, 300)), RES), tmp_path / "small.npz")
    code = main(
        ["plan", str(tmp_path / "small.npz"), "--mtrmap", str(scene / "mtr.npz"), "--start",
         "3,3,0", "--goal", "8,8", "--out", str(tmp_path / "p.csv")]
    )  # fmt: skip
    assert code == 2 and "make it from this map" in capsys.readouterr().err


def test_plan_with_the_shipped_model_descends_the_showcase_slope_and_never_climbs(tmp_path):
    """The showcase plateau (x < 6 m, y > 10 m) is reached by a 32 deg slope from the south:
    the robot can drive down it but not up, and the cliff at x = 6 m is a wall."""
    from mtrmap.terrain.showcase import showcase_scene

    save_elevation(showcase_scene()[0], tmp_path / "scene.npz")
    base = ["plan", str(tmp_path / "scene.npz"), "--out", str(tmp_path / "p.csv")]
    assert main([*base, "--start", "3,11,270", "--goal", "1.5,2"]) == 0
    assert main([*base, "--start", "1.5,2,90", "--goal", "3,11"]) == 3
    assert main([*base, "--start", "1.5,2,90", "--goal", "3,11", "--isotropic", "max"]) == 0


def test_the_causeway_is_crossed_lengthwise_and_the_drive_gets_there():
    """End to end on a direction-matters scene: the shipped student's MTrMap, the planner, and
    the MuJoCo drive that judges the plan. Every heading but lengthwise is forbidden on a
    causeway, so the isotropic min map has no way across."""
    from mtrmap.mapping.mtrmapper import MTrMapper
    from mtrmap.plan.run import planning_radius
    from mtrmap.robot import HUNTER_SE_STEERING, RobotSpec
    from mtrmap.robots import HUNTER_SE_FILE, load_robot
    from mtrmap.sim.drive import DriveConfig, drive_path
    from mtrmap.terrain.planning_scenes import causeway

    emap, tasks = causeway()
    task = tasks[0]
    mtr = MTrMapper.from_pretrained(backend="torch", precision="fp32")(emap)
    robot = RobotSpec()
    cfg = PlannerConfig(turning_radius_m=planning_radius(load_robot(HUNTER_SE_FILE)))
    start = (*task.start[:2], math.radians(task.start[2]))
    plan = plan_path(DirectionalCostmap.from_mtrmap(mtr, FRONT), start, (*task.goal, None), cfg)
    on_causeway = plan.poses[(plan.poses[:, 0] > 7) & (plan.poses[:, 0] < 9)]
    assert np.abs(on_causeway[:, 1] - 8.0).max() < 0.3  # along its centre line
    result = drive_path(emap, plan.poses, DriveConfig(), robot, HUNTER_SE_STEERING)
    assert result.success, result.reason
    with pytest.raises(NoPathError):
        plan_path(isotropic(mtr, "min", FRONT), start, (*task.goal, None), cfg)


def test_a_plan_that_turns_onto_a_ramp_beside_its_side_drop_is_driven_to_the_goal():
    """The step scene's climb: the only way up the 0.3 m step is a 2 m wide ramp at its north
    end (y 12.5..14.5 m), with the step's drop along the ramp's south side. The plan turns
    onto the ramp next to that drop; the follower must stay within the planner's 8 cm margin
    on the turn, by half of it as the margin assumes, and arrive (with v0.5's 0.6 m
    look-ahead it strayed 5.3 cm)."""
    from mtrmap.plan.run import PlanRequest, plan_on_map
    from mtrmap.pretrained import pretrained_student
    from mtrmap.robot import HUNTER_SE_STEERING, RobotSpec
    from mtrmap.sim.drive import DriveConfig, drive_path
    from mtrmap.terrain.planning_scenes import step

    emap, tasks = step()
    task = next(t for t in tasks if t.name.startswith("step up"))
    start = (*task.start[:2], math.radians(task.start[2]))
    planned = plan_on_map(emap, start, (*task.goal, None), PlanRequest(), pretrained_student())
    poses = planned.plan.poses
    on_ramp = poses[(poses[:, 0] > 5.0) & (poses[:, 0] < 8.0) & (poses[:, 1] > 12.0)]
    assert len(on_ramp) and on_ramp[:, 1].min() < 13.5  # within 1 m of the drop's edge
    turned = np.abs(np.diff(np.unwrap(poses[:, 2]))).sum()
    assert turned > math.pi  # up to the ramp, onto it, and back south on the top
    result = drive_path(emap, poses, DriveConfig(), RobotSpec(), HUNTER_SE_STEERING)
    assert result.success, result.reason
    half_margin = CostConfig().margin_cells * RES / 2  # the margin is twice the follower's error
    assert result.max_offset_m < half_margin, f"strayed {result.max_offset_m:.3f} m from the plan"


def test_a_skid_robot_turns_on_the_spot_where_a_car_has_no_room():
    """A 1.2 m corridor (walls P 0.05 either side) with the goal behind the robot: no arc of
    the 1.9 m radius turns round in it, so a car-like plan does not exist; a skid robot turns
    on the spot, and every yaw it passes there is allowed by the costmap."""
    trav = blank(0.05)
    trav[:, 185:215, 22:-22] = 0.9  # y 7.4 .. 8.6 m, the whole width of the map
    cm = costmap(trav)
    start, goal = (8.0, 8.0, 0.0), (5.0, 8.0, math.pi)
    with pytest.raises(NoPathError):
        plan_path(cm, start, goal, PlannerConfig(1.9, max_expansions=5000))
    plan = plan_path(cm, start, goal, PlannerConfig(1.9, point_turns=True))
    turns = plan.directions == TURN
    assert turns.any() and (plan.directions != -1).all()
    for run, direction in direction_runs(plan.directions):
        if direction == TURN:  # each turn is at one place
            assert np.ptp(plan.poses[run, 0]) < 1e-9 and np.ptp(plan.poses[run, 1]) < 1e-9
    assert abs(math.remainder(plan.poses[-1, 2] - math.pi, 2 * math.pi)) <= math.radians(10)
    assert np.abs(plan.poses[:, 1] - 8.0).max() < 0.6  # it never left the corridor
    assert_allowed(cm, plan.poses[~turns])


def test_a_skid_robot_turns_round_far_from_the_goal_and_only_as_far_as_it_must():
    """In the 1.2 m corridor with the goal 7 m behind (beyond the analytic tail's 5 m) the
    search itself turns on the spot, 45 degrees at a time, through 180; at the goal's place
    with its yaw 90 degrees off it turns 90 degrees, not round to face the goal first."""
    trav = blank(0.05)
    trav[:, 185:215, 22:-22] = 0.9
    cm = costmap(trav)
    cfg = PlannerConfig(1.9, point_turns=True)
    plan = plan_path(cm, (9.0, 8.0, 0.0), (2.0, 8.0, math.pi), cfg)
    assert abs(math.remainder(plan.poses[-1, 2] - math.pi, 2 * math.pi)) <= math.radians(10)
    assert np.abs(plan.poses[:, 1] - 8.0).max() < 0.6
    on_spot = plan_path(costmap(blank()), (8.0, 8.0, 0.0), (7.95, 8.0, math.pi / 2), cfg)
    turned = np.abs(np.diff(np.unwrap(on_spot.poses[:, 2]))).sum()
    assert math.radians(80) <= turned <= math.radians(100)


def test_a_plans_cost_counts_its_turns_and_a_forbidden_turn_makes_it_infinite():
    cm = costmap(blank())
    poses = np.array([[8.0, 8.0, 0.0], [8.0, 8.0, math.pi / 4], [8.0, 8.0, math.pi / 2]])
    turns = np.array([1, TURN, TURN])
    assert cm.path_cost(poses, turns) == 0.0  # no metre driven
    per_metre = float(cm.cost_per_metre(cm.probability(8.0, 8.0, math.pi / 2)))
    assert cm.path_cost(poses, turns, turn_cost_m=1.0) == pytest.approx(
        math.pi / 2 * per_metre, rel=0.05
    )
    trav = blank()
    trav[2, 195:215, 200:220] = 0.05  # north is forbidden where the robot turns (front centre)
    assert cm.path_cost(poses, turns, 1.0) < math.inf
    assert costmap(trav).path_cost(poses, turns, 1.0) == math.inf


def test_plan_on_map_checks_the_robot_against_its_model():
    """A library caller's robot file is checked as the CLI's --robot is: another robot than
    the model's is refused unless any_robot, and then planned for (a skid robot may turn on
    the spot)."""
    from mtrmap.grid import ElevationMap
    from mtrmap.plan.run import PlanRequest, plan_on_map
    from mtrmap.pretrained import pretrained_student
    from mtrmap.robots import HUNTER_SE_FILE, load_robot

    emap = ElevationMap.from_array(np.zeros((200, 200), np.float32), RES, (0.0, 0.0))
    mini = load_robot(HUNTER_SE_FILE.with_name("scout_mini.yaml"))
    start, goal = (2.0, 4.0, 0.0), (6.0, 4.0, None)
    with pytest.raises(MtrmapError, match="not 'scout_mini'"):
        plan_on_map(emap, start, goal, PlanRequest(), pretrained_student(), robot_file=mini)
    with pytest.warns(UserWarning, match="used for 'scout_mini'"):
        result = plan_on_map(emap, start, goal, PlanRequest(), pretrained_student(),
                             robot_file=mini, any_robot=True)  # fmt: skip
    assert np.hypot(*(result.plan.poses[-1, :2] - goal[:2])) < 0.5
