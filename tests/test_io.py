import shutil

import numpy as np
import pytest

from conftest import REAL_FILES
from mtrmap.errors import MissingArgumentError, MtrmapError, UnknownFormatError
from mtrmap.grid import ElevationMap
from mtrmap.io import is_mtrmap_file, load_elevation, save_elevation
from mtrmap.io.gridmap import (
    _typestore,
    gridmap_to_elevation,
    read_gridmap_message,
    write_gridmap_bag,
)


def sample_map(rng, shape=(30, 40), res=0.05) -> ElevationMap:
    h = rng.uniform(0.2, 1.8, size=shape).astype(np.float32)
    h[3, 5] = np.nan
    return ElevationMap.from_array(h, res, origin=(-1.0, 2.5))


# --- our formats -------------------------------------------------------------------------


def test_npz_round_trip(tmp_path, rng):
    emap = sample_map(rng)
    save_elevation(emap, tmp_path / "m.npz")
    back = load_elevation(tmp_path / "m.npz")
    np.testing.assert_array_equal(back.heights, emap.heights)
    assert back.origin == emap.origin and back.resolution == emap.resolution


def test_npy_needs_a_resolution(tmp_path, rng):
    np.save(tmp_path / "m.npy", rng.normal(size=(4, 4)))
    with pytest.raises(MissingArgumentError, match="resolution"):
        load_elevation(tmp_path / "m.npy")
    assert load_elevation(tmp_path / "m.npy", resolution=0.1).shape == (4, 4)


@pytest.mark.parametrize("bits", [8, 16])
@pytest.mark.parametrize("layout", ["image", "grid_map"])
def test_png_round_trip(tmp_path, rng, bits, layout):
    emap = sample_map(rng)
    save_elevation(emap, tmp_path / "m.png", height_range=(0.0, 2.0), bits=bits, layout=layout)
    back = load_elevation(
        tmp_path / "m.png", resolution=0.05, height_range=(0.0, 2.0), png_layout=layout
    )
    step = 2.0 / (2**bits - 1)
    assert np.isnan(back.heights[3, 5])
    np.testing.assert_allclose(back.heights, emap.heights, atol=step / 2 + 1e-6)


def test_png_image_layout_is_north_up(tmp_path):
    h = np.zeros((4, 6), np.float32) + 0.5
    h[-1, 0] = 1.0  # north-west corner
    save_elevation(ElevationMap.from_array(h, 0.1), tmp_path / "m.png", height_range=(0, 1), bits=8)
    from PIL import Image

    pixels = np.asarray(Image.open(tmp_path / "m.png"))
    assert pixels[0, 0] == 255  # top-left pixel of the picture is the north-west corner


def test_png_needs_resolution_and_range(tmp_path, rng):
    save_elevation(sample_map(rng), tmp_path / "m.png")
    with pytest.raises(MissingArgumentError, match="resolution.*height_range"):
        load_elevation(tmp_path / "m.png")
    with pytest.raises(MissingArgumentError, match="height_range"):
        load_elevation(tmp_path / "m.png", resolution=0.04)


def test_geotiff_round_trip(tmp_path, rng):
    emap = sample_map(rng)
    save_elevation(emap, tmp_path / "m.tif")
    back = load_elevation(tmp_path / "m.tif")
    np.testing.assert_array_equal(back.heights, emap.heights)
    np.testing.assert_allclose(back.origin, emap.origin)
    assert back.resolution == pytest.approx(emap.resolution)


# --- errors ---------------------------------------------------------------------------------


def test_missing_file(tmp_path):
    with pytest.raises(MtrmapError, match="does not exist"):
        load_elevation(tmp_path / "nope.npz")


def test_unknown_format(tmp_path):
    (tmp_path / "map.xyz").write_text("1 2 3")
    with pytest.raises(UnknownFormatError, match="unknown elevation-map format '.xyz'"):
        load_elevation(tmp_path / "map.xyz")


@pytest.mark.parametrize("name", ["m.npz", "m.png", "m.tif", "m.bag", "m.npy", "m.rda"])
def test_corrupt_files_get_a_clear_error(tmp_path, name):
    (tmp_path / name).write_bytes(b"this is not a map at all" * 10)
    with pytest.raises(MtrmapError):
        load_elevation(tmp_path / name, resolution=0.04, height_range=(0, 1))


def test_nan_only_map_is_refused(tmp_path):
    save_elevation(ElevationMap.from_array(np.full((3, 3), np.nan), 0.04), tmp_path / "m.npz")
    with pytest.raises(MtrmapError, match="no known heights"):
        load_elevation(tmp_path / "m.npz")


def test_wrong_shape_is_refused(tmp_path):
    np.savez(tmp_path / "m.npz", heights=np.zeros(5), resolution=0.04)
    with pytest.raises(MtrmapError, match="2-D"):
        load_elevation(tmp_path / "m.npz")


def test_ambiguous_npz_names_its_keys(tmp_path):
    np.savez(tmp_path / "m.npz", a=np.zeros((2, 2)), b=np.zeros((2, 2)))
    with pytest.raises(MtrmapError, match="layer"):
        load_elevation(tmp_path / "m.npz", resolution=0.04)


def test_resolution_mismatch_is_caught(tmp_path, rng):
    save_elevation(sample_map(rng), tmp_path / "m.tif")
    with pytest.raises(MtrmapError, match="stores a resolution of 0.05 m but 0.04 m"):
        load_elevation(tmp_path / "m.tif", resolution=0.04)


def _writer(suffix: str):
    """(owner, attribute, position of the file argument) of the library call that writes."""
    import pathlib

    import PIL.Image
    import tifffile

    return {
        "npz": (pathlib.Path, "write_bytes", 0),
        "png": (PIL.Image.Image, "save", 1),
        "tif": (tifffile, "imwrite", 0),
    }[suffix]


@pytest.mark.parametrize("suffix", ["npz", "png", "tif"])
def test_writes_leave_nothing_half_written(tmp_path, rng, monkeypatch, suffix):
    import os

    owner, name, file_arg = _writer(suffix)
    original, written = getattr(owner, name), []

    def write_half_then_fail(*args, **kwargs):  # the disk fills up half-way through the file
        original(*args, **kwargs)
        target = args[file_arg]
        written.append(os.path.getsize(target))
        os.truncate(target, written[-1] // 2)
        raise OSError(28, "No space left on device")

    path = tmp_path / f"m.{suffix}"
    old = sample_map(rng)
    save_elevation(old, path)
    before = path.read_bytes()
    monkeypatch.setattr(owner, name, write_half_then_fail)
    for target in (path, tmp_path / f"new.{suffix}"):  # over an old file, and a fresh one
        with pytest.raises(OSError, match="No space"):
            save_elevation(sample_map(rng), target)
    monkeypatch.undo()
    assert len(written) == 2 and min(written) > 0, "the failure must come during the write"
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary, no new.*
    assert path.read_bytes() == before  # the old map, intact


# --- grid_map -------------------------------------------------------------------------------


def synthetic_gridmap(n_x=5, n_y=3, res=0.5, centre=(10.0, -4.0), start=(2, 1)):
    """A GridMap built from grid_map's documented semantics, independent of our writer: the
    layer holds each cell's x position (from grid_map's getPosition), column-major, in a
    circular buffer starting at ``start``."""
    store = _typestore()
    msg = gridmap_to_msg_template(store, n_x, n_y, res, centre)
    buffer = np.zeros((n_x, n_y), np.float32)
    ybuf = np.zeros((n_x, n_y), np.float32)
    for i in range(n_x):
        for j in range(n_y):
            r, c = (i + start[0]) % n_x, (j + start[1]) % n_y
            buffer[r, c] = centre[0] + n_x * res / 2 - (i + 0.5) * res
            ybuf[r, c] = centre[1] + n_y * res / 2 - (j + 0.5) * res
    for array, values in zip(msg.data, (buffer, ybuf), strict=True):
        array.data = values.T.ravel()  # column-major
    msg.outer_start_index, msg.inner_start_index = start
    return msg


def gridmap_to_msg_template(store, n_x, n_y, res, centre):
    grid = ElevationMap.from_array(np.zeros((n_y, n_x)), res)
    grid = grid.replace(origin=(centre[0] - n_x * res / 2, centre[1] - n_y * res / 2))
    from mtrmap.io.gridmap import elevation_to_gridmap

    return elevation_to_gridmap({"x": grid.heights, "y": grid.heights}, grid, store)


def test_gridmap_layout_start_indices_and_frame():
    msg = synthetic_gridmap()
    xs, ys = gridmap_to_elevation(msg, "x"), gridmap_to_elevation(msg, "y")
    assert xs.shape == (3, 5)
    x, y = xs.cell_to_world(*np.mgrid[0:3, 0:5])
    np.testing.assert_allclose(xs.heights, x)
    np.testing.assert_allclose(ys.heights, y)


def test_ros2_bag_round_trip(tmp_path, rng):
    emap = sample_map(rng)
    write_gridmap_bag(tmp_path / "bag", {"elevation": emap.heights}, emap)
    back = load_elevation(tmp_path / "bag")
    np.testing.assert_array_equal(back.heights, emap.heights)
    np.testing.assert_allclose(back.origin, emap.origin)


def test_real_bag_layers_are_mutually_consistent(real_data):
    path = real_data / "traversability_estimation/elevation_map.bag"
    msg = read_gridmap_message(path)
    layer = {name: gridmap_to_elevation(msg, name).heights for name in msg.layers}
    upper, lower, spread = layer["upper_bound"], layer["lower_bound"], layer["uncertainty_range"]
    ok = np.isfinite(upper) & np.isfinite(lower) & np.isfinite(spread)
    assert ok.mean() > 0.9
    np.testing.assert_allclose(spread[ok], (upper - lower)[ok], atol=1e-5)


def test_real_bag_slope_layer_matches_our_slope(real_data):
    """ETH's slope filter output, stored in the bag, must line up with slopes we compute from the
    imported elevation: a wrong (row-major) decode or a shift scrambles the correspondence."""
    path = real_data / "traversability_estimation/elevation_map.bag"
    elev = load_elevation(path)
    trav_slope = load_elevation(path, layer="traversability_slope").heights
    gy, gx = np.gradient(elev.heights, elev.resolution)
    slope = np.hypot(gx, gy)
    from scipy.ndimage import uniform_filter

    slope = uniform_filter(slope, 3)
    ok = np.isfinite(slope) & np.isfinite(trav_slope)
    corr = np.corrcoef(slope[ok], 1 - trav_slope[ok])[0, 1]
    wrong = np.asarray(trav_slope.ravel(order="F")).reshape(trav_slope.shape)
    ok_w = ok & np.isfinite(wrong)
    corr_wrong = np.corrcoef(slope[ok_w], 1 - wrong[ok_w])[0, 1]
    assert corr > 0.5 and corr > corr_wrong + 0.3


def test_ros1_and_ros2_demo_bags_share_the_layout(real_data):
    a = load_elevation(real_data / "grid_map/grid_map.bag")
    b = load_elevation(real_data / "grid_map/grid_map_bag_ros2")
    assert a.shape == b.shape == (120, 40)  # 1.2 m along x, 3.6 m along y at 3 cm
    assert a.size_m == pytest.approx((1.2, 3.6))
    np.testing.assert_array_equal(a.valid, b.valid)


# --- real files -----------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(REAL_FILES))
def test_every_real_file_loads(real_data, name):
    emap = load_elevation(real_data / name, **REAL_FILES[name])
    assert emap.valid.any() and np.isfinite(emap.resolution)


def test_real_png_needs_its_resolution(real_data):
    with pytest.raises(MissingArgumentError, match="resolution"):
        load_elevation(real_data / "elevation_mapping_cupy/realStairs_125cm.png")


def test_real_geotiff_resolution_mismatch(real_data):
    path = real_data / "terrain_navigation/hinwil.tif"
    assert load_elevation(path).resolution == pytest.approx(2.0)
    with pytest.raises(MtrmapError, match="stores a resolution of 2 m"):
        load_elevation(path, resolution=0.04)


def test_rda_matches_its_converted_npz(real_data):
    raw = load_elevation(real_data / "habtools/horseshoe.rda")
    converted = load_elevation(real_data / "habtools/horseshoe_1cm.npz")
    np.testing.assert_allclose(raw.heights - np.nanmin(raw.heights), converted.heights, atol=1e-4)
    np.testing.assert_allclose(raw.origin, converted.origin, atol=1e-6)
    coarse = converted.resample(0.04)
    reference = load_elevation(real_data / "habtools/horseshoe_4cm.npz")
    np.testing.assert_allclose(coarse.heights, reference.heights, atol=1e-4)


def test_copying_a_ros2_bag_folder_keeps_it_readable(real_data, tmp_path):
    shutil.copytree(real_data / "grid_map/grid_map_bag_ros2", tmp_path / "bag")
    assert load_elevation(tmp_path / "bag" / "grid_map_bag.db3").shape == (120, 40)


@pytest.mark.parametrize(
    "content", [b"", b"this is no zip archive" * 5, b"PK\x03\x04 truncated zip"]
)
def test_a_damaged_npz_is_no_mtrmap_file(tmp_path, content):
    (tmp_path / "m.npz").write_bytes(content)
    assert is_mtrmap_file(tmp_path / "m.npz") is False


def test_mtrmap_files_are_told_from_elevation_npz_and_npy(tmp_path):
    np.savez(tmp_path / "mtr.npz", trav=np.zeros((8, 2, 2)), resolution=0.04)
    save_elevation(ElevationMap.from_array(np.zeros((3, 3)), 0.04), tmp_path / "elev.npz")
    with open(tmp_path / "array.npz", "wb") as f:  # a .npy array under an .npz name
        np.save(f, np.zeros(3))
    assert is_mtrmap_file(tmp_path / "mtr.npz")
    assert not is_mtrmap_file(tmp_path / "elev.npz")
    assert not is_mtrmap_file(tmp_path / "array.npz")


def test_a_bug_while_probing_an_npz_is_not_swallowed(tmp_path, monkeypatch):
    np.savez(tmp_path / "mtr.npz", trav=np.zeros((8, 2, 2)))

    def buggy(*args, **kwargs):
        raise TypeError("a bug, not a damaged file")

    monkeypatch.setattr(np, "load", buggy)
    with pytest.raises(TypeError, match="a bug"):
        is_mtrmap_file(tmp_path / "mtr.npz")
