"""Physical sanity on purpose-built terrains: the outcomes a roboticist expects
(docs/design.md §5)."""

import math

import mujoco
import numpy as np
import pytest

from mtrmap.labels import label_of
from mtrmap.sim.config import SimConfig
from mtrmap.sim.placement import place
from mtrmap.sim.rollout import Rollout
from mtrmap.terrain import probes as probe_terrains

CFG = SimConfig()
HEADINGS = [k * math.pi / 4 for k in range(8)]


def labels(emap, headings, cell=None):
    rollout = Rollout(emap, CFG)
    x, y = emap.cell_to_world(*(cell or probe_terrains.centre_cell(emap)))
    return [label_of(rollout.run(x, y, h)) for h in headings]


def test_flat_ground_is_traversable_in_all_8_directions():
    assert labels(probe_terrains.flat(), HEADINGS) == [1] * 8


@pytest.mark.parametrize("k", range(8))
def test_wall_higher_than_the_wheels_blocks_every_direction(k):
    heading = HEADINGS[k]
    assert labels(probe_terrains.wall(heading, height_m=0.5), [heading]) == [0]


def test_too_steep_to_climb_but_descendable():
    # 30 deg: beyond the simulated climbing limit (~27 deg), within the descent limit.
    emap = probe_terrains.slope(30.0, rising_heading_rad=0.0)
    up, down = labels(emap, [0.0, math.pi])
    assert (up, down) == (0, 1)


def test_gentle_slope_is_traversable_both_ways():
    assert labels(probe_terrains.slope(10.0), [0.0, math.pi]) == [1, 1]


def test_narrow_path_is_traversable_only_along_its_axis():
    emap = probe_terrains.narrow_path(
        width_cells=17, height_m=0.3, axis_rad=0.0
    )  # 0.68 m, track 0.52
    assert labels(emap, HEADINGS) == [1, 0, 0, 0, 1, 0, 0, 0]


def test_large_step_blocks_going_up_and_is_descended_up_to_the_edge():
    height = 0.35  # above the 0.31 m chassis top: a wall going up, a cliff going down
    up = probe_terrains.step(height, offset_m=0.02)  # edge just beyond the target cell
    assert labels(up, [0.0]) == [0]
    # Going down toward the edge (heading -x, the high side is +x): every cell up to the edge.
    down = probe_terrains.step(height, offset_m=-0.3)
    rollout = Rollout(down, CFG)
    row, col = probe_terrains.centre_cell(down)
    edge_col = col - int(round(0.3 / probe_terrains.RES))
    cells = range(edge_col + 10, edge_col - 1, -1)  # 0.4 m before the edge .. the edge cell
    got = [label_of(rollout.run(*down.cell_to_world(row, c), math.pi)) for c in cells]
    assert got == [1] * len(got)


def test_small_obstacle_within_the_spec_is_climbed():
    # 5 cm (spec sheet: 50 mm) met by the front wheels during the crossing.
    emap = probe_terrains.step(0.05, offset_m=-0.1)
    assert labels(emap, [0.0]) == [1]


def test_outcomes_are_recorded_in_si_units():
    rollout = Rollout(probe_terrains.slope(20.0), CFG)
    outcome = rollout.run(*probe_terrains.flat().cell_to_world(80, 80), 0.0)
    assert outcome.max_pitch_rad == pytest.approx(math.radians(20), abs=math.radians(2))
    assert 0 < outcome.pass_time_s < 0.8
    assert outcome.progress_m == pytest.approx(2 * 0.04 * math.sqrt(2) / 2, abs=0.01)


def test_symmetry_rotating_terrain_by_90_deg_shifts_directions_by_2():
    emap = probe_terrains.narrow_path(width_cells=17, height_m=0.3, axis_rad=0.0)
    turned = emap.rot90(1)
    base = labels(emap, HEADINGS)
    rotated = labels(turned, HEADINGS)
    assert rotated == [base[(k - 2) % 8] for k in range(8)]


def test_unknown_terrain_under_the_robot_is_invalid_not_a_guess():
    emap = probe_terrains.flat()
    h = emap.heights.copy()
    h[75:85, 60:70] = np.nan  # under the robot's body behind the target
    rollout = Rollout(emap.replace(heights=h), CFG)
    outcome = rollout.run(*emap.cell_to_world(80, 80), 0.0)
    assert outcome.invalid and "unknown" in outcome.reason


@pytest.mark.parametrize(
    ("heading", "forward", "left"),
    [
        (0.0, (math.cos(0.2), 0.0, math.sin(0.2)), (0.0, 1.0, 0.0)),  # straight up the slope
        (math.pi / 2, (0.0, 1.0, 0.0), (-math.cos(0.2), 0.0, -math.sin(0.2))),  # across it
    ],
)
def test_the_start_orientation_follows_the_slope(heading, forward, left):
    """On a plane rising 0.2 rad toward +x, the placed body's x axis points along the heading
    tilted with the ground, and its y axis (left) likewise: the quaternion is the terrain's."""
    emap = probe_terrains.slope(math.degrees(0.2))
    x, y = emap.cell_to_world(*probe_terrains.centre_cell(emap))
    start = place(emap, emap, CFG.robot, (x, y), heading, 0.0)
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, start.qpos[3:])
    np.testing.assert_allclose(mat.reshape(3, 3)[:, 0], forward, atol=2e-3)
    np.testing.assert_allclose(mat.reshape(3, 3)[:, 1], left, atol=2e-3)
