import math

import numpy as np
import pytest
import torch

from mtrmap.data.patches import multi_patches, uni_patches
from mtrmap.grid import ElevationMap
from mtrmap.models.encoding import GradientEncoding
from mtrmap.models.unitrat import UniTraTConfig
from mtrmap.robot import RobotSpec

RES = 0.04
UNI = UniTraTConfig().patch_cells  # the teacher's patch side, cells
CENTRE_U = RobotSpec().uni_patch_centre_u_m  # -L/2 of the default robot


def marker_map(n=101, row=50, col=50):
    h = np.zeros((n, n), np.float32)
    h[row, col] = 1.0
    return ElevationMap.from_array(h, RES)


@pytest.mark.parametrize("k", range(8))
def test_a_raised_cell_lands_where_the_heading_frame_predicts(k):
    """A marker 0.2 m ahead and 0.12 m left of the target, in the robot's heading frame, must
    appear at patch column (u - centre_u) / res + c and row v / res + c (c the patch centre,
    13 of 27) for every heading."""
    heading = k * math.pi / 4
    ahead, left = 0.2, 0.12
    tx, ty = 2.02, 2.02
    mx = tx + ahead * math.cos(heading) - left * math.sin(heading)
    my = ty + ahead * math.sin(heading) + left * math.cos(heading)
    n = 101
    h = np.zeros((n, n), np.float32)
    emap = ElevationMap.from_array(h, RES)
    row, col = (int(v) for v in emap.world_to_index(mx, my))
    h[row, col] = 1.0
    mx, my = emap.cell_to_world(row, col)  # snap the marker to its cell centre
    centre_u = -0.2
    patch = uni_patches(emap, tx, ty, heading, UNI, centre_u)[0]
    i, j = np.unravel_index(np.argmax(patch), patch.shape)
    d, lv = (
        np.array([math.cos(heading), math.sin(heading)]),
        np.array([-math.sin(heading), math.cos(heading)]),
    )
    rel = np.array([mx - tx, my - ty])
    expect_j = (rel @ d - centre_u) / RES + (UNI - 1) / 2
    expect_i = rel @ lv / RES + (UNI - 1) / 2
    assert abs(j - expect_j) <= 0.5 and abs(i - expect_i) <= 0.5
    if k % 2 == 0:  # axis-aligned headings sample exactly at cell centres
        assert patch.max() == pytest.approx(1.0)


@pytest.mark.parametrize("k", range(8))
def test_patch_of_rotated_map_equals_patch_at_heading_minus_90(k):
    rng = np.random.default_rng(k)
    emap = ElevationMap.from_array(rng.normal(size=(81, 81)), RES)
    turned = emap.rot90(1)  # terrain turned 90 deg counter-clockwise about the map centre
    x0, x1, y0, y1 = emap.extent
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    px, py = emap.cell_to_world(30, 45)
    rx, ry = cx - (py - cy), cy + (px - cx)  # the same ground point after the turn
    theta = k * math.pi / 4 + 0.3
    a = uni_patches(turned, rx, ry, theta, UNI, CENTRE_U)[0]
    b = uni_patches(emap, px, py, theta - math.pi / 2, UNI, CENTRE_U)[0]
    np.testing.assert_allclose(a, b, atol=1e-5)


def test_uni_patch_is_nan_off_the_map():
    patch = uni_patches(marker_map(), 0.1, 0.1, 0.0, UNI, CENTRE_U)[0]
    assert np.isnan(patch).any() and np.isfinite(patch).any()


def test_multi_patch_is_a_plain_crop():
    emap = ElevationMap.from_array(np.arange(100 * 100, dtype=np.float32).reshape(100, 100), RES)
    p = multi_patches(emap, np.array([50, 10]), np.array([60, 30]), 45)
    np.testing.assert_array_equal(p[0], emap.heights[28:73, 38:83])
    assert np.isnan(p[1][0, 0]) and p[1][22, 22] == emap.heights[10, 30]


def test_gradient_encoding_hand_computed():
    h = torch.tensor([[0.0, 1.0, 2.0], [3.0, 4.0, 5.0], [6.0, 7.0, 8.0]])
    g = GradientEncoding(mu_m=0.0, sigma_m=1.0)(h[None])
    # centre 4; neighbours E=5, NE(+row,+col)=8, N(+row)=7, NW=6, W=3, SW=0, S=1, SE=2
    expected = torch.tensor([1.0, 4.0, 3.0, 2.0, -1.0, -4.0, -3.0, -2.0])
    assert g.shape == (1, 8, 1, 1)
    torch.testing.assert_close(g[0, :, 0, 0], expected)
    g2 = GradientEncoding(mu_m=0.5, sigma_m=2.0)(h[None])
    torch.testing.assert_close(g2[0, :, 0, 0], (expected - 0.5) / 2)


def test_gradient_encoding_ignores_absolute_height():
    h = torch.randn(2, 27, 27)
    enc = GradientEncoding()
    torch.testing.assert_close(enc(h), enc(h + 1.7), atol=1e-5, rtol=0)
    assert enc(h).shape == (2, 8, 25, 25)
