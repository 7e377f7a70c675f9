"""The closed loop (issue 30): fusion of lidar returns, replanning with hysteresis, and
``mtrmap navigate`` driving on its own around what it discovers, giving up where it must, and
refusing bad input."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mtrmap.cli import main
from mtrmap.errors import MtrmapError
from mtrmap.grid import ElevationMap, MTrMap
from mtrmap.io import save_elevation
from mtrmap.navigation.loop import NavigateConfig, Navigator
from mtrmap.navigation.replanner import Replanner
from mtrmap.plan.costmap import CostConfig, DirectionalCostmap
from mtrmap.plan.hybrid_astar import PlannerConfig
from mtrmap.pretrained import pretrained_student
from mtrmap.sensing.fusion import ElevationFusion, FusionConfig
from mtrmap.sensing.lidar import lidar_preset

STAND = (0.49, 0.43)  # the Hunter SE's footprint grown by the margin: half sides, m

RES = 0.04
DRIVE_KEYS = {
    "success", "reason", "final_x", "final_y", "final_yaw_deg", "time_s", "distance_m",
    "max_roll_deg", "max_pitch_deg",
}  # fmt: skip


def flat(side_m: float = 10.0) -> ElevationMap:
    n = int(round(side_m / RES))
    return ElevationMap.from_array(np.zeros((n, n), np.float32), RES, (-side_m / 2, -side_m / 2))


def with_wall(emap: ElevationMap, x0, x1, y0, y1, height=0.6) -> ElevationMap:
    """``emap`` with a block of ``height`` over x0..x1, y0..y1 (map frame, metres)."""
    rows, cols = np.indices(emap.shape)
    x, y = emap.cell_to_world(rows, cols)
    h = emap.heights.copy()
    h[(x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)] = height
    return emap.replace(heights=h)


# --- fusion ----------------------------------------------------------------------------------


def cell_points(x, y, z, n, rng, std=0.01) -> np.ndarray:
    return np.column_stack([np.full(n, x), np.full(n, y), z + rng.normal(0, std, n)])


def test_fusion_converges_to_the_surface_and_its_variance_falls():
    rng = np.random.default_rng(0)
    fusion = ElevationFusion(flat(2.0))
    origin = np.array([0.0, 0.0, 0.5])
    variances = []
    for _ in range(20):
        fusion.add(cell_points(0.5, 0.5, 0.2, 3, rng), origin)
        variances.append(fusion.variance[fusion._grid.world_to_index(0.5, 0.5)])
    r, c = fusion._grid.world_to_index(0.5, 0.5)
    assert fusion.height[r, c] == pytest.approx(0.2, abs=0.01)
    assert all(b <= a for a, b in zip(variances, variances[1:], strict=False))
    assert variances[-1] == FusionConfig().min_variance_m2 < variances[0] / 4  # the floor
    assert fusion.known.sum() == 1  # only the measured cell is known


def test_a_higher_return_wins_and_lower_outliers_are_rejected_until_they_persist():
    """An obstacle's top replaces the ground at once; a single low return (a ray past an
    edge) is not fused, but a surface that really is lower wins after a few scans."""
    cfg = FusionConfig(range_noise_std_m=0.01, angle_noise_std_rad=0.0005)
    fusion = ElevationFusion(flat(2.0), cfg)
    origin = np.array([0.0, 0.0, 0.5])
    r, c = fusion._grid.world_to_index(0.5, 0.5)
    point = lambda z: np.array([[0.5, 0.5, z]])  # noqa: E731
    for _ in range(5):
        fusion.add(point(0.0), origin)
    fusion.add(point(0.4), origin)  # a box appears
    assert fusion.height[r, c] == pytest.approx(0.4)
    fusion.add(point(0.0), origin)  # one low return: an outlier
    assert fusion.height[r, c] == pytest.approx(0.4)
    scans = 0
    while fusion.height[r, c] > 0.02 and scans < 100:  # the box is gone: ground measured
        fusion.add(point(0.0), origin)
        scans += 1
    assert fusion.height[r, c] == pytest.approx(0.0, abs=0.02)
    assert 5 <= scans <= 15  # about (0.4 m / 2.5)^2 / (5 cm)^2 scans (FusionConfig)


def test_fusion_windows_move_by_whole_cells_and_stay_on_the_grid():
    fusion = ElevationFusion(flat(10.0))
    a, b = fusion.window(0.0, 0.0, 4.0), fusion.window(0.5, -0.3, 4.0)
    shift = (np.asarray(b.origin) - np.asarray(a.origin)) / RES
    assert np.allclose(shift, np.round(shift)) and a.shape == b.shape == (100, 100)
    edge = fusion.window(4.9, 4.9, 4.0)  # clipped to the grid, same size
    assert edge.shape == (100, 100) and edge.extent[1] == pytest.approx(5.0)


# --- replanning --------------------------------------------------------------------------------


def open_costmap(trav_value=0.95, blocked=None) -> DirectionalCostmap:
    """10 m x 10 m, P = ``trav_value`` everywhere but the (250, 250) mask ``blocked`` (P 0)."""
    trav = np.full((8, 250, 250), trav_value, np.float32)
    if blocked is not None:
        trav[:, blocked] = 0.0
    mtr = MTrMap(resolution=RES, origin=(-5.0, -5.0), trav=trav)
    return DirectionalCostmap.from_mtrmap(mtr, 0.41, CostConfig(unknown_cost=1.0))


def test_a_plan_is_kept_until_a_new_one_is_clearly_cheaper_or_it_becomes_invalid():
    replanner = Replanner(PlannerConfig(turning_radius_m=1.75), gain=0.15, stand_m=STAND)
    start, goal = (-3.0, 0.0, 0.0), (3.0, 0.0, None)
    first = replanner.update(open_costmap(), start, goal)
    assert first.replanned and replanner.replans == 1
    again = replanner.update(open_costmap(), (-2.9, 0.0, 0.0), goal)  # same world, a step on
    assert not again.replanned and replanner.replans == 1  # no dithering
    wall = np.zeros((250, 250), bool)
    wall[100:150, 120:130] = True  # across the straight line, at x = -0.2..0.2
    blocked = replanner.update(open_costmap(blocked=wall), (-2.9, 0.0, 0.0), goal)
    assert blocked.replanned and replanner.replans == 2
    ys = blocked.path[np.abs(blocked.path[:, 0]) < 0.3, 1]
    assert (np.abs(ys) > 1.0).all()  # the new plan goes round the wall


def test_a_tilted_robot_keeps_its_forward_plan_whatever_the_map_now_says():
    """Committed (tilted over an edge), the robot keeps the rest of its plan even where the
    map now forbids it; not committed, the same map makes it replan round the wall."""
    start, goal = (-3.0, 0.0, 0.0), (3.0, 0.0, None)
    wall = np.zeros((250, 250), bool)
    wall[100:150, 120:130] = True
    for committed, expect_straight in ((True, True), (False, False)):
        replanner = Replanner(PlannerConfig(turning_radius_m=1.75), gain=0.15, stand_m=STAND)
        replanner.update(open_costmap(), start, goal)
        after = replanner.update(
            open_costmap(blocked=wall), (-2.9, 0.0, 0.0), goal, committed=committed
        )
        ys = after.path[np.abs(after.path[:, 0]) < 0.3, 1]
        assert (np.abs(ys).max() < 0.3) == expect_straight
        assert after.replanned != expect_straight


def test_only_the_unseen_penalty_s_verdict_becomes_unknown():
    """P below the threshold because of the penalty alone -> NaN (unknown, allowed at a cost);
    below it without the penalty, or above it with, -> kept."""
    from mtrmap.navigation.loop import uncertain_as_unknown

    def sigmoid(x):
        return 1 / (1 + np.exp(-x))

    logit = np.array([2.0, 2.0, 0.0, 3.0], np.float32)  # P without penalty: .88 .88 .5 .95
    observed = np.array([0.5, 1.0, 0.5, 0.9], np.float32)
    trav = sigmoid(logit - 2.12 * (1 - observed)).astype(np.float32)  # .72 .88 .26 .93
    trav[0] = sigmoid(logit[0] - 2.12 * 0.8)  # observed 0.2: .59, forbidden by the penalty
    observed[0] = 0.2
    out = uncertain_as_unknown(trav[:, None, None], observed[:, None, None], 2.12, 0.7)[:, 0, 0]
    assert np.isnan(out[0]) and out[1] == trav[1] and out[2] == trav[2] and out[3] == trav[3]
    rng = np.random.default_rng(0)  # against the definition, on random maps with NaN
    logit = rng.normal(1.0, 2.0, (8, 40, 40)).astype(np.float32)
    observed = rng.choice([0.0, 0.3, 0.7, 1.0], (8, 40, 40)).astype(np.float32)
    trav = sigmoid(logit - 2.12 * (1 - observed)).astype(np.float32)
    trav[:, :5] = np.nan
    out = uncertain_as_unknown(trav, observed, 2.12, 0.7)
    with np.errstate(invalid="ignore"):
        only = (trav < 0.7) & (sigmoid(logit) >= 0.7)
    off = np.abs(sigmoid(logit) - 0.7) < 1e-4  # float32 rounding at the threshold
    assert (np.isnan(out) == (only | np.isnan(trav)))[~off].all()
    assert np.array_equal(out[~np.isnan(out)], trav[~np.isnan(out)])


def test_no_plan_when_the_goal_is_walled_in():
    ring = np.zeros((250, 250), bool)
    rows, cols = np.indices(ring.shape)
    d = np.hypot(rows - 125, cols - 200)
    ring[(d > 20) & (d < 26)] = True
    replanner = Replanner(PlannerConfig(turning_radius_m=1.75), stand_m=STAND)
    decision = replanner.update(open_costmap(blocked=ring), (-3.0, 0.0, 0.0), (3.0, 0.0, None))
    assert decision.path is None and decision.reason == "no path"


# --- the loop ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def walled(tmp_path_factory):
    """8 m x 8 m, a 0.6 m wall 3 m long across the straight line from start to goal."""
    path = tmp_path_factory.mktemp("navigate") / "wall.npz"
    save_elevation(with_wall(flat(8.0), -0.25, 0.25, -1.5, 1.5), path)
    return path


def test_the_robot_finds_its_way_round_a_wall_it_could_not_see_from_the_start(walled, tmp_path):
    out, plot = tmp_path / "result.json", tmp_path / "run.png"
    args = ["navigate", str(walled), "--start=-3,0,0", "--goal", "3,0", "--out", str(out)]
    assert main([*args, "--plot", str(plot)]) == 0
    result = json.loads(out.read_text())
    assert DRIVE_KEYS <= set(result)
    assert result["success"] and result["reason"] == "reached", result["detail"]
    assert math.hypot(result["final_x"] - 3, result["final_y"]) <= 0.5
    assert result["max_pitch_deg"] < 5  # it went round, not over
    assert result["replans"] >= 2  # the first plan went through the unseen wall
    track = np.asarray(result["track"])
    beside = track[np.abs(track[:, 1]) < 0.3]
    assert len(beside) and (np.abs(beside[:, 2]) > 1.5).all()  # passed beside the wall
    assert 0.2 < result["observed_fraction"] < 1.0
    for part in ("scan", "fuse", "map", "plan", "total"):
        assert result["compute_ms"][part]["median"] > 0
    assert isinstance(result["keeps_up"], bool) and plot.stat().st_size > 10_000


@pytest.mark.slow
def test_a_goal_that_cannot_be_reached_ends_in_no_path_or_a_time_out_never_success(tmp_path):
    """The goal stands inside a closed 0.6 m wall: the robot must give up (or run out of
    time) without tipping over, and must not hang. Slow (2-3 min on 2 cores): the far sides
    of the walls stay unknown until the robot has driven round, so every cycle searches."""
    emap = flat(8.0)
    for x0, x1, y0, y1 in ((1.5, 3.8, 1.0, 1.3), (1.5, 3.8, -1.3, -1.0), (1.5, 1.8, -1.3, 1.3),
                           (3.5, 3.8, -1.3, 1.3)):  # fmt: skip
        emap = with_wall(emap, x0, x1, y0, y1)
    cfg = NavigateConfig(time_limit_s=20.0)
    result = Navigator(emap, pretrained_student(), lidar_preset("vlp16"), cfg).run(
        (-3.0, 0.0, 0.0), (2.65, 0.0, None)
    )
    assert not result.success and result.reason in ("no path", "time out", "stall"), result
    assert result.max_pitch_deg < 45 and result.max_roll_deg < 45


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--start=-9,0,0", "--goal", "3,0"], "off the map"),
        (["--start=-3,0,0", "--goal", "3.9,0"], "off the map"),
        (["--start=-3,0,0", "--goal=-2.8,0"], "under the robot"),
        (["--start=-3,0", "--goal", "3,0"], "X,Y,YAW_DEG"),
        (["--start=-3,0,0", "--goal", "3,0", "--sensor", "no_such_lidar.yaml"], "neither a preset"),
        (["--start=-3,0,0", "--goal", "3,0", "--pose", "gps"], "invalid choice: 'gps'"),
        (["--start=-3,0,0", "--goal", "3,0", "--drift", "70"], "a percentage in [0, 50]"),
        (["--start=-3,0,0", "--goal", "3,0", "--drift=-1"], "a percentage in [0, 50]"),
    ],
)
def test_bad_input_is_refused_with_exit_2_and_no_result_file(
    walled, tmp_path, capsys, extra, message
):
    out = tmp_path / "result.json"
    try:
        code = main(["navigate", str(walled), *extra, "--out", str(out)])
    except SystemExit as err:  # argparse's own refusals
        code = err.code
    assert code == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_a_start_on_unknown_terrain_is_refused(tmp_path, capsys):
    emap = flat(8.0)
    h = emap.heights.copy()
    h[80:120, 10:40] = np.nan  # around (-3, 0)
    path = tmp_path / "holes.npz"
    save_elevation(emap.replace(heights=h), path)
    out = tmp_path / "r.json"
    assert (
        main(["navigate", str(path), "--start=-3,-0.5,0", "--goal", "3,0", "--out", str(out)]) == 2
    )
    assert "unknown terrain" in capsys.readouterr().err and not out.exists()


def test_the_navigate_config_refuses_an_unknown_variant():
    with pytest.raises(MtrmapError, match="isotropic"):
        NavigateConfig(isotropic="median")


def test_a_skid_robot_turns_round_on_the_spot_to_a_goal_behind_it(tmp_path):
    """A goal 2 m behind the robot, facing back: an Ackermann robot would drive a loop of its
    1.75 m radius; the Scout Mini (skid; here with the Hunter SE's model, --any-robot) turns on
    the spot and drives straight there, so its track never strays more than 0.5 m sideways."""
    from mtrmap.robots import HUNTER_SE_FILE

    path, out = tmp_path / "flat.npz", tmp_path / "result.json"
    save_elevation(flat(8.0), path)
    mini = HUNTER_SE_FILE.parent / "scout_mini.yaml"
    # the simulator's pose: the turn is under test here, its odometry in tests/test_odometry.py
    args = ["navigate", str(path), "--start=0,0,0", "--goal=-2,0,180", "--out", str(out),
            "--pose", "true"]  # fmt: skip
    with pytest.warns(UserWarning, match="--any-robot"):
        assert main([*args, "--robot", str(mini), "--any-robot"]) == 0
    result = json.loads(out.read_text())
    assert result["success"], result["detail"]
    track = np.asarray(result["track"])
    assert np.abs(track[:, 2]).max() < 0.5  # no loop: the turn was on the spot
    assert abs(math.remainder(math.radians(result["final_yaw_deg"]) - math.pi, 2 * math.pi)) < 0.6
    from mtrmap.robots import load_robot

    # the library checks the robot against its model too: refused without any_robot
    with pytest.raises(MtrmapError, match="not 'scout_mini'"):
        Navigator(flat(8.0), pretrained_student(), lidar_preset("vlp16"), robot=load_robot(mini))
    with pytest.warns(UserWarning, match="used for 'scout_mini'"):
        nav = Navigator(flat(8.0), pretrained_student(), lidar_preset("vlp16"),
                        robot=load_robot(mini), any_robot=True)  # fmt: skip
    assert nav.robot.name == "scout_mini" and nav.robot.drivetrain.turns_on_spot
