"""``grid_map_msgs/GridMap`` messages from ROS 1 ``.bag`` files and ROS 2 bags (rosbags library).

grid_map's conventions, and how they map to mtrmap's (docs/design.md §2):

- A layer is an Eigen matrix of size (n_x, n_y) stored **column-major** in a
  ``Float32MultiArray``: ``layout.dim[0]`` is ``column_index`` (size n_y), ``dim[1]`` is
  ``row_index`` (size n_x), so ``data[c * n_x + r]`` is matrix element (r, c).
- The matrix is a circular buffer: matrix index (0, 0) of the map lives at buffer index
  (``outer_start_index``, ``inner_start_index``) -- rows first, then columns.
- Map index (i, j) = (0, 0) is the cell at the map's **+x, +y** corner; i grows toward -x and
  j toward -y. ``info.pose`` is the map *centre* in ``header.frame_id``.

So ``heights = unwrapped[::-1, ::-1].T`` (row = +y, col = +x) and
``origin = centre - (length_x, length_y) / 2``.
"""

from __future__ import annotations

import shutil
import struct
import tempfile
from pathlib import Path

import numpy as np

from mtrmap.errors import MtrmapError
from mtrmap.grid import ElevationMap
from mtrmap.io.npz import check_resolution

GRID_MAP_TYPE = "grid_map_msgs/msg/GridMap"

# The wire definitions (field lists) of grid_map_msgs, for ROS 2 bags that do not embed them.
_ROS2_DEFINITIONS = {
    "grid_map_msgs/msg/GridMapInfo": (
        "float64 resolution\nfloat64 length_x\nfloat64 length_y\ngeometry_msgs/Pose pose\n"
    ),
    GRID_MAP_TYPE: (
        "std_msgs/Header header\ngrid_map_msgs/GridMapInfo info\nstring[] layers\n"
        "string[] basic_layers\nstd_msgs/Float32MultiArray[] data\n"
        "uint16 outer_start_index\nuint16 inner_start_index\n"
    ),
}


def is_ros2_bag(path: Path) -> bool:
    """A ROS 2 bag directory (with metadata.yaml), or a .db3 / .mcap file inside one."""
    if path.is_dir():
        return (path / "metadata.yaml").is_file()
    return path.suffix in (".db3", ".mcap") and (path.parent / "metadata.yaml").is_file()


def _typestore():
    return typestore_with("ROS2_HUMBLE", _ROS2_DEFINITIONS)


def typestore_with(store: str, definitions: dict[str, str]):
    """rosbags' typestore ``store`` (a ``Stores`` name) with the message ``definitions``
    ({type name: .msg text}) registered."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    typestore = get_typestore(getattr(Stores, store))
    types = {}
    for name, text in definitions.items():
        types.update(get_types_from_msg(text, name))
    typestore.register(types)
    return typestore


def _open_reader(path: Path):
    from rosbags.highlevel import AnyReader

    bag = path.parent if path.suffix in (".db3", ".mcap") else path
    return AnyReader([bag], default_typestore=_typestore())


def _damaged_bag_errors() -> tuple[type[BaseException], ...]:
    """What rosbags raises for a damaged or foreign bag: its reader, typesystem and
    deserialisation errors, and the plain ones its parsers let through on garbage (measured
    by corrupting real ROS 1 and ROS 2 bags)."""
    from rosbags.highlevel import AnyReaderError
    from rosbags.rosbag1 import ReaderError as Ros1ReaderError
    from rosbags.rosbag2 import ReaderError as Ros2ReaderError
    from rosbags.serde import SerdeError

    return (
        AnyReaderError,
        Ros1ReaderError,
        Ros2ReaderError,
        SerdeError,
        ValueError,
        LookupError,
        EOFError,
        OSError,
        struct.error,
    )


def gridmap_connections(reader, path: Path, topic: str | None = None) -> list:
    """The open ``reader``'s connections of the GridMap topic ``topic`` (the only GridMap topic
    if omitted); an error naming the topics it has otherwise."""
    conns = [c for c in reader.connections if c.msgtype == GRID_MAP_TYPE]
    if topic is not None:
        conns = [c for c in conns if c.topic == topic]
    topics = sorted({c.topic for c in conns})
    if not conns:
        found = sorted({(c.topic, c.msgtype) for c in reader.connections})
        raise MtrmapError(
            f"{path} has no grid_map_msgs/GridMap topic"
            + (f" named {topic!r}" if topic else "")
            + f"; topics: {found}"
            + (
                "; pass one of its GridMap topics (--topic)"
                if topic and any(c.msgtype == GRID_MAP_TYPE for c in reader.connections)
                else "; expected a bag recorded with the map topic (grid_map_msgs/GridMap)"
            )
        )
    if len(topics) > 1:
        raise MtrmapError(f"{path} has several GridMap topics {topics}: pass topic=NAME (--topic)")
    return conns


def read_gridmap_message(path: Path, topic: str | None = None, index: int = 0):
    """The ``index``-th GridMap message on ``topic`` (the only GridMap topic if omitted)."""
    try:
        with _open_reader(path) as reader:
            conns = gridmap_connections(reader, path, topic)
            for n, (conn, _, raw) in enumerate(reader.messages(connections=conns)):
                if n == index:
                    return reader.deserialize(raw, conn.msgtype)
            count = sum(c.msgcount for c in conns)
    except _damaged_bag_errors() as err:
        raise MtrmapError(
            f"{path} could not be read as a ROS bag ({type(err).__name__}: {err})"
        ) from err
    raise MtrmapError(f"{path} has {count} GridMap message(s); index {index} does not exist")


def layer_matrix(msg, layer: str) -> np.ndarray:
    """Layer ``layer`` as grid_map's (n_x, n_y) matrix, circular buffer unwrapped."""
    if layer not in msg.layers:
        raise MtrmapError(f"GridMap has no layer {layer!r}; layers: {list(msg.layers)} (--layer)")
    array = msg.data[list(msg.layers).index(layer)]
    dims = {d.label: d.size for d in array.layout.dim}
    n_y, n_x = dims.get("column_index"), dims.get("row_index")
    if n_x is None or n_y is None:
        raise MtrmapError(f"GridMap layer {layer!r} has unexpected layout {list(dims)}")
    flat = np.asarray(array.data, dtype=np.float32)[array.layout.data_offset :]
    if flat.size != n_x * n_y:
        raise MtrmapError(f"GridMap layer {layer!r} holds {flat.size} values, expected {n_x * n_y}")
    matrix = flat.reshape(n_y, n_x).T  # column-major storage
    return np.roll(matrix, (-msg.outer_start_index, -msg.inner_start_index), axis=(0, 1))


def gridmap_to_elevation(msg, layer: str = "elevation") -> ElevationMap:
    """An :class:`ElevationMap` from a deserialised GridMap message (ROS 1 or ROS 2)."""
    info = msg.info
    header = getattr(msg, "header", None) or info.header
    q = info.pose.orientation
    if abs(q.x) + abs(q.y) + abs(q.z) > 1e-6:
        raise MtrmapError(
            "GridMap pose is rotated; only maps aligned with their frame are supported "
            "(identity orientation, as elevation_mapping publishes): publish it in a frame "
            "aligned with the grid"
        )
    heights = layer_matrix(msg, layer)[::-1, ::-1].T
    res = float(info.resolution)
    centre = info.pose.position
    rows, cols = heights.shape
    origin = (centre.x - cols * res / 2, centre.y - rows * res / 2)
    return ElevationMap.from_array(heights, res, origin, header.frame_id or "map")


def read_gridmap(
    path: Path,
    layer: str = "elevation",
    topic: str | None = None,
    index: int = 0,
    resolution: float | None = None,
) -> ElevationMap:
    """Layer ``layer`` of the ``index``-th GridMap message in a ROS 1 or ROS 2 bag."""
    emap = gridmap_to_elevation(read_gridmap_message(path, topic, index), layer)
    check_resolution(path, emap.resolution, resolution)
    return emap


def matrix_array(matrix: np.ndarray, types) -> object:
    """grid_map's (n_x, n_y) layer ``matrix`` as a column-major ``Float32MultiArray`` (data
    offset 0, for start indices 0) of the typestore ``types`` (``typestore.types``)."""
    Array = types["std_msgs/msg/Float32MultiArray"]
    Layout, Dim = types["std_msgs/msg/MultiArrayLayout"], types["std_msgs/msg/MultiArrayDimension"]
    n_x, n_y = matrix.shape
    dims = [Dim("column_index", n_y, n_x * n_y), Dim("row_index", n_x, n_x)]
    return Array(Layout(dims, 0), np.ascontiguousarray(matrix.T, np.float32).ravel())


def elevation_to_gridmap(layers: dict[str, np.ndarray], grid, typestore, stamp_ns: int = 0):
    """A ROS 2 GridMap message of (H, W) ``layers`` on ``grid`` (an ElevationMap or MTrMap).

    The inverse of :func:`gridmap_to_elevation`: matrix = heights.T[::-1, ::-1], stored
    column-major with start indices 0.
    """
    types = typestore.types
    Header, Time = types["std_msgs/msg/Header"], types["builtin_interfaces/msg/Time"]
    Pose, Point = types["geometry_msgs/msg/Pose"], types["geometry_msgs/msg/Point"]
    Quaternion = types["geometry_msgs/msg/Quaternion"]
    Info, GridMap = types["grid_map_msgs/msg/GridMapInfo"], types[GRID_MAP_TYPE]
    rows, cols = grid.shape
    x0, x1, y0, y1 = grid.extent
    pose = Pose(Point((x0 + x1) / 2, (y0 + y1) / 2, 0.0), Quaternion(0.0, 0.0, 0.0, 1.0))
    info = Info(grid.resolution, cols * grid.resolution, rows * grid.resolution, pose)
    data = [matrix_array(np.asarray(v, np.float32).T[::-1, ::-1], types) for v in layers.values()]
    header = Header(Time(stamp_ns // 10**9, stamp_ns % 10**9), grid.frame_id)
    return GridMap(header, info, list(layers), [], data, 0, 0)


def write_gridmap_bag(
    path: Path, layers: dict[str, np.ndarray], grid, topic: str = "/grid_map"
) -> None:
    """Write one GridMap message with ``layers`` into a new ROS 2 bag folder ``path``."""
    from rosbags.rosbag2 import Writer

    store = _typestore()
    msg = elevation_to_gridmap(layers, grid, store)
    path = Path(path)
    if path.exists():
        raise MtrmapError(f"{path} exists; ROS 2 bags are folders and are never overwritten")
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    shutil.rmtree(tmp)
    try:
        with Writer(tmp, version=8) as writer:
            conn = writer.add_connection(topic, GRID_MAP_TYPE, typestore=store)
            writer.write(conn, 0, store.serialize_cdr(msg, GRID_MAP_TYPE))
        tmp.rename(path)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
