"""``mtrmap map RUN.bag --out OUT_BAG``: every GridMap message of a bag mapped into a bag of the
same kind (ROS 1, ROS 2 sqlite3, ROS 2 mcap), interrupted runs and bad inputs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mtrmap.cli import main
from mtrmap.grid import DIRECTION_NAMES, ElevationMap, MTrMap
from mtrmap.io.gridmap import (
    GRID_MAP_TYPE,
    _open_reader,
    _typestore,
    elevation_to_gridmap,
    gridmap_to_elevation,
    layer_matrix,
)
from mtrmap.io.gridmap_stream import map_messages, observed_layer
from mtrmap.mapping.mtrmapper import MTrMapper
from mtrmap.pretrained import pretrained_student

ROWS, COLS, RES = 70, 90, 0.04
STAMPS_NS = (1_700_000_000_100_000_000, 1_700_000_000_600_000_000, 1_700_000_001_100_000_000)
BAG_TIMES_NS = (5_000_000_000, 5_500_000_000, 6_000_000_000)
START = (3, 5)  # the circular buffer's start indices in the input messages
KINDS = ("ros1", "sqlite3", "mcap")
FAST = ("--backend", "torch", "--threads", "1", "--precision", "fp32")

# ROS 1's grid_map_msgs: the header lives in GridMapInfo (and std_msgs/Header has a seq).
ROS1_DEFINITIONS = {
    "grid_map_msgs/msg/GridMapInfo": (
        "std_msgs/Header header\nfloat64 resolution\nfloat64 length_x\nfloat64 length_y\n"
        "geometry_msgs/Pose pose\n"
    ),
    GRID_MAP_TYPE: (
        "grid_map_msgs/GridMapInfo info\nstring[] layers\nstring[] basic_layers\n"
        "std_msgs/Float32MultiArray[] data\nuint16 outer_start_index\nuint16 inner_start_index\n"
    ),
}


def ros1_typestore():
    from mtrmap.io.gridmap import typestore_with

    return typestore_with("ROS1_NOETIC", ROS1_DEFINITIONS)


def terrain(n: int, rng, res: float = RES) -> ElevationMap:
    """A 2.8 x 3.6 m map (70 x 90 cells at 4 cm): a ramp, a step that moves with ``n``, noise
    and a small hole near a corner."""
    rows, cols = round(ROWS * RES / res), round(COLS * RES / res)
    y, x = np.mgrid[0:rows, 0:cols] * res
    heights = 0.15 * x + 0.2 * (x > 1.2 + 0.3 * n) + rng.normal(0, 0.01, x.shape)
    heights[int(2.4 / res) : int(2.5 / res), int(3.2 / res) : int(3.4 / res)] = np.nan
    return ElevationMap.from_array(heights, res, (1.0 + n, -2.0))


def wrapped(msg, start=START):
    """``msg`` with its layers moved into a circular buffer starting at ``start``."""
    for array in msg.data:
        dims = {d.label: d.size for d in array.layout.dim}
        matrix = array.data.reshape(dims["column_index"], dims["row_index"]).T
        array.data = np.roll(matrix, start, axis=(0, 1)).T.ravel()
    msg.outer_start_index, msg.inner_start_index = start
    return msg


def gridmap(emap: ElevationMap, n: int, ros1: bool, rng):
    store = ros1_typestore() if ros1 else _typestore()
    layers = {"elevation": emap.heights, "variance": rng.uniform(0, 1, emap.shape)}
    msg = elevation_to_gridmap(layers, emap, _typestore(), STAMPS_NS[n])
    msg = wrapped(msg)
    if not ros1:
        return store, msg
    types = store.types
    header = types["std_msgs/msg/Header"](n, msg.header.stamp, msg.header.frame_id)
    i = msg.info
    info = types["grid_map_msgs/msg/GridMapInfo"](
        header, i.resolution, i.length_x, i.length_y, i.pose
    )
    return store, types[GRID_MAP_TYPE](info, msg.layers, [], msg.data, *START)


def write_bag(path: Path, kind: str, emaps, rng, extra_string_topic: bool = False) -> Path:
    """A bag of one GridMap message per map in ``emaps`` (stamps STAMPS_NS, bag times
    BAG_TIMES_NS), in ``kind`` (ros1 / sqlite3 / mcap), or only a String topic when
    ``emaps`` is empty."""
    ros1 = kind == "ros1"
    store = ros1_typestore() if ros1 else _typestore()
    if ros1:
        from rosbags.rosbag1 import Writer

        writer = Writer(path)
        serialize = store.serialize_ros1
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugin = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
        writer = Writer(path, version=8, storage_plugin=plugin)
        serialize = store.serialize_cdr
    with writer:
        if extra_string_topic or not emaps:
            conn = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=store)
            text = store.types["std_msgs/msg/String"]("hello")
            writer.write(conn, 1, serialize(text, "std_msgs/msg/String"))
        if emaps:
            conn = writer.add_connection("/elevation_map", GRID_MAP_TYPE, typestore=store)
        for n, emap in enumerate(emaps):
            _, msg = gridmap(emap, n, ros1, rng)
            writer.write(conn, BAG_TIMES_NS[n], serialize(msg, GRID_MAP_TYPE))
    return path


def read_bag(path: Path) -> list[tuple[int, object]]:
    with _open_reader(path) as reader:
        conns = [c for c in reader.connections if c.msgtype == GRID_MAP_TYPE]
        return [
            (t, reader.deserialize(raw, c.msgtype))
            for c, t, raw in reader.messages(connections=conns)
        ]


def bag_names(kind: str) -> tuple[str, str]:
    return ("run.bag", "out.bag") if kind == "ros1" else ("run", "out")


@pytest.fixture(scope="module")
def mapper():
    return MTrMapper.from_checkpoint(pretrained_student(), "cpu", "torch", 1, "fp32")


@pytest.fixture
def maps(rng):
    return [terrain(n, rng) for n in range(3)]


def header(msg) -> str:
    """The header's fields (messages of two readers have different classes)."""
    return repr(getattr(msg, "header", None) or msg.info.header)


@pytest.mark.parametrize("kind", KINDS)
def test_every_message_is_mapped_into_a_bag_of_the_same_kind(tmp_path, kind, maps, rng, mapper):
    name, out_name = bag_names(kind)
    src = write_bag(tmp_path / name, kind, maps, rng, extra_string_topic=True)
    out = tmp_path / out_name
    assert main(["map", str(src), "--out", str(out), *FAST]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([name, out_name])  # no temp
    if kind != "ros1":
        assert any(out.glob("*.mcap" if kind == "mcap" else "*.db3"))
    inputs, outputs = read_bag(src), read_bag(out)
    assert [t for t, _ in outputs] == list(BAG_TIMES_NS)
    for (_, a), (_, b) in zip(inputs, outputs, strict=True):
        assert header(b) == header(a)
        for field in ("resolution", "length_x", "length_y", "pose"):
            assert repr(getattr(b.info, field)) == repr(getattr(a.info, field))
        assert list(b.layers) == [*a.layers, *DIRECTION_NAMES, "observed"]
        assert (b.outer_start_index, b.inner_start_index) == (0, 0)
        for layer in a.layers:
            np.testing.assert_array_equal(layer_matrix(b, layer), layer_matrix(a, layer))
        mtr = mapper.map(gridmap_to_elevation(a), fill_holes_cells=0).mtrmap
        alone, shares = mtr.trav, getattr(mtr, "observed", None)
        trav = np.stack([gridmap_to_elevation(b, name).heights for name in DIRECTION_NAMES])
        np.testing.assert_array_equal(np.isnan(trav), np.isnan(alone))
        np.testing.assert_allclose(trav, alone, atol=1e-5)
        observed = gridmap_to_elevation(b, "observed").heights
        if shares is None:  # a mapper that does not say: known or not
            np.testing.assert_array_equal(observed, np.isfinite(alone).any(axis=0))
        else:
            np.testing.assert_array_equal(observed, shares.min(axis=0))
        assert 0 < observed.mean() < 1  # the hole and the edge are unknown


def test_observed_layer_is_the_least_observed_share_over_headings(rng, maps):
    emap = maps[0]
    store, msg = gridmap(emap, 0, False, rng)
    observed = rng.uniform(0, 1, (8, *emap.shape)).astype(np.float32)
    trav = np.full((8, *emap.shape), 0.5, np.float32)

    def to_mtrmap(e):
        mtr = MTrMap(resolution=e.resolution, origin=e.origin, trav=trav)
        object.__setattr__(mtr, "observed", observed)  # whether or not the mapper fills it
        return mtr

    [(_, out, seconds)] = list(map_messages([(7, msg)], to_mtrmap, store.types))
    layer = gridmap_to_elevation(out, "observed").heights
    np.testing.assert_array_equal(layer, observed.min(axis=0))
    np.testing.assert_array_equal(observed_layer(to_mtrmap(emap)), observed.min(axis=0))
    assert seconds >= 0


def test_resampled_maps_come_back_on_the_input_grid(tmp_path, rng, mapper):
    src = write_bag(tmp_path / "run", "sqlite3", [terrain(0, rng, 0.02)], rng)
    out = tmp_path / "out"
    assert main(["map", str(src), "--out", str(out), "--resample", "0.04", *FAST]) == 0
    [(_, a)], [(_, b)] = read_bag(src), read_bag(out)
    assert repr(b.info) == repr(a.info)
    assert layer_matrix(b, "trav_k0").shape == layer_matrix(a, "elevation").shape
    trav = gridmap_to_elevation(b, "trav_k0").heights
    alone = mapper.map(gridmap_to_elevation(a).resample(0.04)).mtrmap.trav[0]
    np.testing.assert_array_equal(trav[::2, ::2], alone)  # each 4 cm cell on its 2 x 2 cells
    np.testing.assert_array_equal(trav[1::2, 1::2], alone)
    assert np.isfinite(alone).mean() > 0.1


def test_ctrl_c_leaves_a_valid_bag_of_the_messages_mapped(tmp_path, maps, rng, monkeypatch, capsys):
    src = write_bag(tmp_path / "run.bag", "ros1", maps, rng)
    calls = []
    original = MTrMapper.map

    def interrupted_on_second(self, emap, fill_holes_cells=0):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return original(self, emap, fill_holes_cells)

    monkeypatch.setattr(MTrMapper, "map", interrupted_on_second)
    out = tmp_path / "out.bag"
    assert main(["map", str(src), "--out", str(out), *FAST]) == 130
    assert (
        f"interrupted after 1 of 3 messages: {out} is a valid bag of 1" in capsys.readouterr().err
    )
    assert [t for t, _ in read_bag(out)] == [BAG_TIMES_NS[0]]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.bag", "run.bag"]


def bad_inputs(tmp_path: Path, rng) -> dict[str, tuple[Path, list[str], str]]:
    """name -> (bag, extra arguments, what the error must say)."""
    coarse = [terrain(0, rng, 0.08)]
    mixed = [terrain(0, rng), terrain(1, rng, 0.08)]
    return {
        "no GridMap topic": (write_bag(tmp_path / "strings", "mcap", [], rng), [], "/chatter"),
        "no such layer": (
            write_bag(tmp_path / "layers.bag", "ros1", [terrain(0, rng)], rng),
            ["--layer", "height"],
            "layers: ['elevation', 'variance'] (--layer)",
        ),
        "other resolution": (
            write_bag(tmp_path / "coarse", "sqlite3", coarse, rng),
            [],
            "--resample 0.04",
        ),
        "later message at another resolution": (
            write_bag(tmp_path / "mixed", "sqlite3", mixed, rng),
            [],
            "GridMap message 1",
        ),
    }


def test_bad_inputs_exit_2_and_write_nothing(tmp_path, rng, capsys):
    for name, (src, extra, says) in bad_inputs(tmp_path / "in", rng).items():
        out = tmp_path / ("out.bag" if src.suffix == ".bag" else "out")
        assert main(["map", str(src), "--out", str(out), *extra, *FAST]) == 2, name
        err = capsys.readouterr().err
        [line] = [line for line in err.splitlines() if line.startswith("mtrmap map: error:")]
        assert says in line, (name, err)
        assert not out.exists() and not any(tmp_path.glob(".out*")), name


def test_an_existing_output_is_never_overwritten(tmp_path, rng, capsys):
    src = write_bag(tmp_path / "run", "mcap", [terrain(0, rng)], rng)
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "keep.txt").write_text("mine")
    assert main(["map", str(src), "--out", str(tmp_path / "out")]) == 2
    assert "never overwritten" in capsys.readouterr().err
    assert [p.name for p in (tmp_path / "out").iterdir()] == ["keep.txt"]
