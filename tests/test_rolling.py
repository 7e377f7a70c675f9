"""Incremental MTrMaps of a rolling map equal the full recompute, and recompute less."""

import numpy as np
import pytest
import torch

from mtrmap.grid import ElevationMap
from mtrmap.mapping.mtrmapper import MTrMapper
from mtrmap.mapping.rolling import RollingMTrMapper
from mtrmap.models.multitcnn import MultiTCNN, MultiTCNNConfig

RES = 0.04


@pytest.fixture(scope="module")
def mapper():
    torch.manual_seed(0)
    model = MultiTCNN(MultiTCNNConfig(residual_blocks=1, hdc_dilations=(3, 5, 10))).eval()
    return MTrMapper.from_model(model, RES, footprint_m=(0.82, 0.69))  # the Hunter SE's


@pytest.fixture(scope="module")
def world():
    from scipy.ndimage import gaussian_filter

    rng = np.random.default_rng(0)
    return (gaussian_filter(rng.normal(size=(480, 480)), 4) * 2).astype(np.float32)


def frame(world, row0, col0, size=300, holes=()):
    h = world[row0 : row0 + size, col0 : col0 + size].copy()
    for r, c in holes:
        h[r : r + 6, c : c + 6] = np.nan
    return ElevationMap.from_array(h, RES, origin=(col0 * RES, row0 * RES))


def assert_same(a, b):
    np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
    np.testing.assert_allclose(np.nan_to_num(a), np.nan_to_num(b), atol=2e-5)


def test_rolling_equals_full_recompute_with_zero_tolerance(mapper, world):
    rolling = RollingMTrMapper(mapper, tolerance_m=0.0, block=16)
    path = [(40, 40, ()), (42, 43, ((70, 70),)), (45, 41, ((70, 70), (20, 120))), (45, 41, ())]
    for row0, col0, holes in path:
        emap = frame(world, row0, col0, holes=holes)
        got = rolling.update(emap).mtrmap.trav
        assert_same(got, mapper.map(emap).mtrmap.trav)
    # the last frame only lost its two holes: their neighbourhoods are recomputed, no more
    assert not rolling.stats.full
    assert 0.0 < rolling.stats.recomputed_fraction < 0.8


def test_unchanged_frame_recomputes_nothing_and_small_edit_recomputes_its_neighbourhood(
    mapper, world
):
    rolling = RollingMTrMapper(mapper, tolerance_m=0.005, block=16)
    emap = frame(world, 60, 60)
    rolling.update(emap)
    noisy = emap.replace(heights=emap.heights + np.float32(0.004))  # below the tolerance
    rolling.update(noisy)
    assert rolling.stats.recomputed_fraction == 0.0 and rolling.stats.calls == 0
    edited = emap.heights.copy()
    edited[80, 80] += 0.3  # one cell: its 45 x 45 neighbourhood, a few 16-cell tiles
    got = rolling.update(emap.replace(heights=edited)).mtrmap.trav
    assert 0.0 < rolling.stats.recomputed_fraction <= (4 * 16) ** 2 / 116**2
    assert_same(
        got[:, 60:100, 60:100],
        mapper.map(emap.replace(heights=edited)).mtrmap.trav[:, 60:100, 60:100],
    )


def test_a_shift_by_part_of_a_cell_starts_afresh(mapper, world):
    rolling = RollingMTrMapper(mapper)
    emap = frame(world, 10, 10)
    rolling.update(emap)
    moved = emap.replace(origin=(emap.origin[0] + 0.5 * RES, emap.origin[1]))
    assert_same(rolling.update(moved).mtrmap.trav, mapper.map(moved).mtrmap.trav)
    assert rolling.stats.full


def test_a_map_that_changes_size_or_reuses_its_buffer_is_still_right(mapper, world):
    rolling = RollingMTrMapper(mapper, tolerance_m=0.0)
    rolling.update(frame(world, 10, 10, size=200))
    grown = frame(world, 10, 10, size=210)  # a robot map that grows: starts afresh
    assert_same(rolling.update(grown).mtrmap.trav, mapper.map(grown).mtrmap.trav)
    assert rolling.stats.full
    # a robot that edits its height buffer in place and wraps it again
    buf = world[0:200, 0:200].copy()
    rolling.reset()
    rolling.update(ElevationMap.from_array(buf, RES))
    buf[60:90, 60:90] += 0.5
    edited = ElevationMap.from_array(buf, RES)
    assert_same(rolling.update(edited).mtrmap.trav, mapper.map(edited).mtrmap.trav)
    assert rolling.stats.recomputed_fraction > 0
