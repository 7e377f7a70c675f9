"""The lidar simulation (mtrmap.sensing): ray geometry, shadows, fusion, noise, the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mtrmap.cli import main
from mtrmap.errors import MtrmapError
from mtrmap.grid import ElevationMap
from mtrmap.io.npz import read_npz, write_npz
from mtrmap.sensing.inpaint import inpaint
from mtrmap.sensing.lidar import LIDAR_PRESETS, SpinningLidar, lidar_preset
from mtrmap.sensing.raycast import TerrainRaycaster
from mtrmap.sensing.scan import ScanConfig, scan_terrain

EXACT = ScanConfig(drift_xy_std_m=0.0, drift_yaw_std_deg=0.0)
RES = 0.04


def clean_lidar(**changes) -> SpinningLidar:
    """The VLP-16 at 1 deg azimuth steps without noise, dropout or mixed pixels."""
    values = dict(azimuth_step_deg=1.0, range_noise_std_m=0.0, dropout_prob=0.0)
    return lidar_preset("vlp16", **{**values, "mixed_pixel_prob": 0.0, **changes})


def flat(rows=200, cols=200, z=0.3) -> ElevationMap:
    return ElevationMap.from_array(np.full((rows, cols), z, np.float32), RES)


def boxed() -> tuple[ElevationMap, np.ndarray]:
    """A 12 x 12 m floor with a 0.3 m box at x 5..6 m, y 4..8 m."""
    h = np.zeros((300, 300), np.float32)
    h[100:200, 125:150] = 0.3
    return ElevationMap.from_array(h, RES), h


def test_presets_are_the_units_they_name():
    vlp, os1 = LIDAR_PRESETS["vlp16"], LIDAR_PRESETS["os1-32"]
    assert len(vlp.elevations_rad) == 16 and np.degrees(vlp.elevations_rad[[0, -1]]) == (
        pytest.approx([-15, 15])
    )
    assert np.diff(np.degrees(vlp.elevations_rad)) == pytest.approx(np.full(15, 2.0))
    assert len(os1.elevations_rad) == 32
    assert np.degrees(os1.elevations_rad[[0, -1]]) == pytest.approx([-22.5, 22.5])
    assert vlp.mount_z_m == os1.mount_z_m < 0.68  # optical centre below the robot's top


def test_rays_hit_a_flat_plane_at_the_exact_range():
    caster = TerrainRaycaster(flat(z=0.3))
    lidar = clean_lidar(azimuth_step_deg=5.0)
    dirs = lidar.directions().reshape(-1, 3)
    ranges, normals = caster.cast(np.array([4.0, 4.0, 0.3 + 0.645]), dirs, 100.0)
    down = dirs[:, 2] < -0.05
    expected = 0.645 / -dirs[down, 2]
    within = expected * np.abs(dirs[down, :2]).max(axis=1) < 3.5  # lands inside the tile
    assert within.sum() > 100
    assert np.abs(ranges[down][within] - expected[within]).max() < 1e-3
    assert np.abs(normals[down][within] - [0, 0, 1]).max() < 1e-6
    assert np.isnan(ranges[dirs[:, 2] >= 0]).all()  # nothing above the horizon


def test_the_tiled_field_is_the_one_field_of_the_labelling_scene():
    rng = np.random.default_rng(0)
    terrain = ElevationMap.from_array(rng.uniform(0, 0.5, (90, 90)).astype(np.float32), RES)
    lidar = clean_lidar(azimuth_step_deg=3.0, beam_min_deg=-60.0, beam_count=32)
    dirs = lidar.directions().reshape(-1, 3)
    origin = np.array([1.7, 1.9, 1.0])
    tiled, _ = TerrainRaycaster(terrain, tile_cells=16).cast(origin, dirs, 50.0)
    whole, _ = TerrainRaycaster(terrain, tile_cells=1000).cast(origin, dirs, 50.0)
    assert np.isfinite(whole).sum() > 500
    np.testing.assert_allclose(tiled, whole, atol=1e-5)


def test_a_box_casts_a_shadow_and_the_robot_is_blind_around_itself():
    terrain, h = boxed()
    smap = scan_terrain(terrain, np.array([[3.0, 6.0, 0.0]]), clean_lidar(), EXACT)
    e = smap.elevation.heights
    assert np.isfinite(e[140:160, 125:150]).any()  # the box top is seen
    assert np.isnan(e[140:160, 152:175]).all()  # just behind it: shadow
    rows, cols = np.indices(e.shape)
    x, y = (cols + 0.5) * RES, (rows + 0.5) * RES
    assert np.isnan(e[np.hypot(x - 3.0, y - 6.0) < 1.8]).all()  # inside the -15 deg ring (2.4 m)
    ground = np.isfinite(e) & (h == 0) & (x < 4.9)
    assert ground.sum() > 50 and np.abs(e[ground]).max() < 1e-3


def test_fused_heights_on_flat_ground_are_within_the_noise():
    lidar = lidar_preset("vlp16", azimuth_step_deg=1.0)
    smap = scan_terrain(flat(z=0.3), np.array([[4.0, 4.0, 0.5]]), lidar, EXACT)
    e = smap.elevation.heights
    known = np.isfinite(e)
    assert known.sum() > 500 and (smap.hits[known] > 0).all() and (smap.hits[~known] == 0).all()
    assert np.abs(e[known] - 0.3).max() < 5 * lidar.range_noise_std_m
    assert abs(float(np.mean(e[known])) - 0.3) < 0.005
    assert np.isfinite(smap.variance[known]).all() and np.isnan(smap.variance[~known]).all()
    assert (smap.variance[known] >= lidar.range_noise_std_m**2 / smap.hits[known] - 1e-9).all()
    top = scan_terrain(flat(z=0.3), np.array([[4.0, 4.0, 0.5]]), lidar, ScanConfig("max", 0, 0))
    assert (top.elevation.heights[known] >= e[known] - 1e-6).all()


def test_mixed_pixels_appear_only_at_depth_edges():
    lidar = clean_lidar(mixed_pixel_prob=1.0)
    pose = np.array([[3.0, 6.0, 0.0]])
    on_flat = scan_terrain(flat(300, 300, 0.0), pose, lidar, EXACT).elevation.heights
    assert np.nanmax(np.abs(on_flat)) < 1e-3  # no edge, no mixed pixel, even at grazing beams
    terrain, h = boxed()
    clean = scan_terrain(terrain, pose, clean_lidar(), EXACT).elevation.heights
    mixed = scan_terrain(terrain, pose, lidar, EXACT).elevation.heights
    off = lambda e: np.isfinite(e) & (np.abs(e - h) > 0.02)  # noqa: E731
    assert off(mixed).sum() > off(clean).sum() + 20
    rows, cols = np.nonzero(off(mixed) & ~off(clean))
    x, y = (cols + 0.5) * RES, (rows + 0.5) * RES
    # all on rays across the box's edges: at or behind its face, within the 45 deg it spans
    assert (x > 4.9).all() and (np.degrees(np.abs(np.arctan2(y - 6.0, x - 3.0))) < 46.5).all()


def test_the_same_seed_gives_the_same_map():
    terrain, _ = boxed()
    poses = np.array([[3.0, 6.0, 0.0], [3.5, 5.0, 0.3]])
    lidar = lidar_preset("vlp16", azimuth_step_deg=2.0)
    a, b, c = (scan_terrain(terrain, poses, lidar, rng=np.random.default_rng(s)) for s in (7, 7, 8))
    np.testing.assert_array_equal(a.elevation.heights, b.elevation.heights)
    np.testing.assert_array_equal(a.estimated, b.estimated)
    assert not np.array_equal(a.elevation.heights, c.elevation.heights, equal_nan=True)


def test_bad_sensors_and_poses_are_refused():
    with pytest.raises(MtrmapError, match="beam_count"):
        SpinningLidar(beam_count=0)
    with pytest.raises(MtrmapError, match="max_range_m"):
        SpinningLidar(max_range_m=0.0)
    with pytest.raises(MtrmapError, match="mount_z_m"):
        SpinningLidar(mount_z_m=-0.1)
    with pytest.raises(MtrmapError, match="off the terrain"):
        scan_terrain(flat(), np.array([[40.0, 1.0, 0.0]]), clean_lidar())


def test_inpainting_is_explicit_and_fills_only_small_holes():
    h = np.zeros((40, 40), np.float32)
    h[10, 10] = np.nan  # a 1-cell hole
    h[20:30, 20:30] = np.nan  # a 100-cell hole
    emap = ElevationMap.from_array(h, RES)
    for method in ("nearest", "diffusion"):
        out = inpaint(emap, 10, method).heights
        assert out[10, 10] == 0.0 and np.isnan(out[20:30, 20:30]).all()
    smap = scan_terrain(flat(), np.array([[4.0, 4.0, 0.0]]), clean_lidar(), EXACT)
    assert np.isnan(smap.elevation.heights).mean() > 0.5  # scanning fills nothing


@pytest.fixture()
def terrain_file(tmp_path):
    terrain, _ = boxed()
    path = tmp_path / "tile.npz"
    write_npz(terrain, path)
    return path


def test_scan_command_writes_a_map_that_plot_reads(terrain_file, tmp_path, capsys):
    sensor = tmp_path / "lidar.json"
    sensor.write_text(json.dumps({"azimuth_step_deg": 2.0, "beam_count": 8}))
    out = tmp_path / "scan.npz"
    args = ["scan", str(terrain_file), "--out", str(out), "--poses", "2", "--seed", "3"]
    assert main([*args, "--sensor", str(sensor)]) == 0
    emap = read_npz(out)
    assert emap.shape == (300, 300) and 0.001 < emap.valid.mean() < 0.9
    with np.load(out) as data:
        assert {"variance", "hits", "poses"} <= set(data.files)
        assert (data["hits"] > 0).sum() == emap.valid.sum()
    trajectory = tmp_path / "path.csv"
    trajectory.write_text("x,y,yaw_deg\n3,6,0\n4,6,90\n")
    assert (
        main(["scan", str(terrain_file), "--out", str(out), "--trajectory", str(trajectory)]) == 0
    )
    png = tmp_path / "scan.png"
    assert main(["plot", str(out), "-o", str(png)]) == 0 and png.stat().st_size > 0


def test_scan_rides_the_robot_it_is_given(terrain_file, tmp_path):
    """--robot's body carries the lidar (recorded with the map); without it, the shipped
    model's robot, as every command takes its robot."""
    from mtrmap.robots import HUNTER_SE_FILE

    out = tmp_path / "scan.npz"
    base = ["scan", str(terrain_file), "--out", str(out), "--poses", "1"]
    assert main([*base, "--robot", str(HUNTER_SE_FILE.with_name("scout_mini.yaml"))]) == 0
    with np.load(out) as data:
        robot = json.loads(str(data["config_json"]))["robot"]
    assert robot["name"] == "scout_mini" and robot["drive"] == "skid"
    out.unlink()
    assert main(base) == 0
    with np.load(out) as data:
        assert json.loads(str(data["config_json"]))["robot"]["name"] == "hunter_se"


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--sensor", "nope"], "neither a preset"),
        (["--sensor", "BAD_SENSOR"], "beam_count"),
        (["--trajectory", "OFF_PATH"], "off the terrain"),
    ],
)
def test_scan_command_bad_inputs_exit_2(terrain_file, tmp_path, capsys, extra, message):
    bad = tmp_path / "bad.yaml"
    bad.write_text("beam_count: 0\n")
    off = tmp_path / "off.csv"
    off.write_text("x,y,yaw_deg\n3,6,0\n50,6,0\n")
    extra = [{"BAD_SENSOR": str(bad), "OFF_PATH": str(off)}.get(a, a) for a in extra]
    out = tmp_path / "scan.npz"
    assert main(["scan", str(terrain_file), "--out", str(out), *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and not out.exists()


def test_scan_command_refuses_a_bad_pose_count(terrain_file, tmp_path):
    with pytest.raises(SystemExit) as exc:
        main(["scan", str(terrain_file), "--out", str(tmp_path / "s.npz"), "--poses", "0"])
    assert exc.value.code == 2
