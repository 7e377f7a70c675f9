import numpy as np
import pytest

from mtrmap.errors import MtrmapError
from mtrmap.grid import (
    NUM_DIRECTIONS,
    ElevationMap,
    MTrMap,
    heading_to_direction,
    mirror_direction,
    rotate_direction,
)

RES = 0.04
STEPS = [(0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1)]  # (drow, dcol) per k


def directional_differences(emap: ElevationMap) -> np.ndarray:
    """(8, H, W): h(neighbour in direction k) - h(cell), NaN at the border; a direction-aware
    quantity to check that map rotations and channel permutations agree."""
    h = np.pad(emap.heights, 1, constant_values=np.nan)
    rows, cols = emap.shape
    out = [h[1 + dr : 1 + dr + rows, 1 + dc : 1 + dc + cols] - emap.heights for dr, dc in STEPS]
    return np.stack(out)


def random_map(rng, shape=(7, 9)) -> ElevationMap:
    return ElevationMap.from_array(rng.normal(size=shape), RES, origin=(1.5, -2.0))


def test_cell_centres_follow_design_convention():
    emap = ElevationMap.from_array(np.zeros((3, 4)), 0.5, origin=(10.0, 20.0))
    x, y = emap.cell_to_world(1, 2)
    assert (x, y) == (10.0 + 2.5 * 0.5, 20.0 + 1.5 * 0.5)
    row, col = emap.world_to_index(x, y)
    assert (row, col) == (1, 2)
    assert emap.extent == (10.0, 12.0, 20.0, 21.5)


def test_world_cell_round_trip(rng):
    emap = random_map(rng)
    rows, cols = rng.uniform(0, 6, 50), rng.uniform(0, 8, 50)
    back = emap.world_to_cell(*emap.cell_to_world(rows, cols))
    np.testing.assert_allclose(back, (rows, cols), atol=1e-9)


def test_crop_keeps_world_positions(rng):
    emap = random_map(rng)
    sub = emap.crop(slice(2, 5), slice(3, 8))
    assert sub.shape == (3, 5)
    np.testing.assert_array_equal(sub.cell_to_world(0, 0), emap.cell_to_world(2, 3))
    assert sub.heights[0, 0] == emap.heights[2, 3]
    box = emap.crop_world(*sub.extent)
    np.testing.assert_array_equal(box.heights, sub.heights)


def test_resample_block_mean_and_nan():
    h = np.arange(16, dtype=np.float32).reshape(4, 4)
    h[0, 0] = np.nan
    coarse = ElevationMap.from_array(h, 0.1).resample(0.2)
    assert coarse.shape == (2, 2) and coarse.resolution == pytest.approx(0.2)
    assert np.isnan(coarse.heights[0, 0])
    assert coarse.heights[1, 1] == pytest.approx(np.mean([10, 11, 14, 15]))


def test_resample_bilinear_reproduces_a_plane():
    rows, cols = np.mgrid[0:20, 0:30]
    emap = ElevationMap.from_array(0.3 * cols + 0.1 * rows, 0.1)  # z = 3x + y + const
    fine = emap.resample(0.05)
    x, y = fine.cell_to_world(*np.mgrid[0 : fine.shape[0], 0 : fine.shape[1]])
    expected = 3 * (x - 0.05) + (y - 0.05)
    inside = np.isfinite(fine.heights)
    assert inside.mean() > 0.9
    np.testing.assert_allclose(fine.heights[inside], expected[inside], atol=1e-5)


def test_rot90_is_counter_clockwise_in_map_frame():
    h = np.zeros((5, 5), np.float32)
    h[2, 4] = 1.0  # a bump east of centre
    turned = ElevationMap.from_array(h, 1.0).rot90(1)
    assert turned.heights[4, 2] == 1.0  # north of centre after a CCW quarter turn
    assert rotate_direction(0, 1) == 2  # east becomes north


@pytest.mark.parametrize("q", [1, 2, 3])
def test_rotation_permutes_directions_consistently(rng, q):
    emap = random_map(rng)
    rotated_then_measured = directional_differences(emap.rot90(q))
    measured = MTrMap(resolution=RES, origin=emap.origin, trav=directional_differences(emap))
    np.testing.assert_array_equal(measured.rot90(q).trav, rotated_then_measured)


def test_mirror_permutes_directions_consistently(rng):
    emap = random_map(rng)
    measured = MTrMap(resolution=RES, trav=directional_differences(emap))
    np.testing.assert_array_equal(
        measured.mirror_y().trav, directional_differences(emap.mirror_y())
    )
    assert [mirror_direction(k) for k in range(8)] == [0, 7, 6, 5, 4, 3, 2, 1]


def test_rotation_and_mirror_round_trips(rng):
    emap = random_map(rng)
    back = emap.rot90(1).rot90(1).rot90(1).rot90(1)
    np.testing.assert_array_equal(back.heights, emap.heights)
    np.testing.assert_allclose(back.origin, emap.origin)
    np.testing.assert_array_equal(emap.mirror_y().mirror_y().heights, emap.heights)
    trav = rng.uniform(size=(NUM_DIRECTIONS, 4, 6))
    mtr = MTrMap(resolution=RES, trav=trav)
    np.testing.assert_array_equal(mtr.rot90(3).rot90(1).trav, mtr.trav)


def test_rotation_keeps_the_map_centre(rng):
    emap = random_map(rng)
    x0, x1, y0, y1 = emap.rot90(1).extent
    a0, a1, b0, b1 = emap.extent
    np.testing.assert_allclose([(x0 + x1) / 2, (y0 + y1) / 2], [(a0 + a1) / 2, (b0 + b1) / 2])


def test_heading_to_direction():
    assert heading_to_direction(0.1) == 0
    assert heading_to_direction(np.pi / 2) == 2
    assert heading_to_direction(-np.pi / 4) == 7


@pytest.mark.parametrize("bad", [np.zeros(5), np.zeros((2, 2, 2)), np.array([["a"]])])
def test_bad_arrays_are_refused(bad):
    with pytest.raises(MtrmapError):
        ElevationMap.from_array(bad, 0.04)


def test_bad_resolution_is_refused():
    with pytest.raises(MtrmapError, match="resolution"):
        ElevationMap.from_array(np.zeros((2, 2)), 0.0)


def test_mtrmap_channels_by_name():
    trav = np.arange(8 * 2 * 3, dtype=np.float32).reshape(8, 2, 3)
    mtr = MTrMap(resolution=RES, trav=trav)
    np.testing.assert_array_equal(mtr.channel("trav_k3"), trav[3])
    with pytest.raises(MtrmapError, match="trav_k"):
        mtr.channel("north")
