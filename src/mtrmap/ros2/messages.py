"""ROS 2 messages to mtrmap's arrays and back, for the stock rclpy message classes.

Frames and units are ROS's (REP 103, REP 105): metres, radians, x forward / y left / z up in
``base_link``, the map and odometry frames ENU. A GridMap is grid_map's (column-major,
circular buffer; :mod:`mtrmap.io.gridmap` reads and writes it, the same code as for bags), a
PointCloud2 any cloud with float x, y, z fields. Float arrays go in and out through
``array.array`` and buffers, never per-element Python lists: a 9-layer 500 x 500 GridMap
(9 MB) is built in a few milliseconds.
"""

from __future__ import annotations

import array
import math

import numpy as np

from mtrmap.errors import MtrmapError
from mtrmap.grid import ElevationMap, MTrMap
from mtrmap.io.gridmap import gridmap_to_elevation, layer_matrix
from mtrmap.io.gridmap_stream import mtrmap_layers

# sensor_msgs/PointField datatypes that a coordinate may have, and their numpy types
_FIELD_TYPES = {7: "f4", 8: "f8"}  # FLOAT32, FLOAT64
_ALL_FIELD_TYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}


# --- time ---------------------------------------------------------------------------------------


def stamp_ns(stamp) -> int:
    """A ``builtin_interfaces/Time`` as integer nanoseconds."""
    return int(stamp.sec) * 10**9 + int(stamp.nanosec)


def time_msg(ns: int):
    from builtin_interfaces.msg import Time

    return Time(sec=int(ns // 10**9), nanosec=int(ns % 10**9))


def header(frame_id: str, ns: int):
    from std_msgs.msg import Header

    return Header(stamp=time_msg(ns), frame_id=frame_id)


# --- GridMap ------------------------------------------------------------------------------------


def float_array(matrix: np.ndarray):
    """grid_map's (n_x, n_y) layer ``matrix`` as a column-major ``Float32MultiArray``."""
    from std_msgs.msg import Float32MultiArray, MultiArrayDimension, MultiArrayLayout

    n_x, n_y = matrix.shape
    dims = [
        MultiArrayDimension(label="column_index", size=n_y, stride=n_x * n_y),
        MultiArrayDimension(label="row_index", size=n_x, stride=n_x),
    ]
    flat = np.ascontiguousarray(matrix.T, np.float32).ravel()
    return Float32MultiArray(layout=MultiArrayLayout(dim=dims, data_offset=0),
                             data=array.array("f", flat.tobytes()))  # fmt: skip


def layer_arrays(layers: dict[str, np.ndarray]) -> list:
    """(H, W) ``layers`` (row = +y, col = +x) as grid_map's matrices, ``Float32MultiArray``s."""
    return [float_array(np.asarray(v, np.float32).T[::-1, ::-1]) for v in layers.values()]


def gridmap_msg(layers: dict[str, np.ndarray], grid, hdr, pose_z: float = 0.0):
    """A GridMap of (H, W) ``layers`` (row = +y, col = +x) on ``grid``'s cells, start indices
    0, centred on the grid, with header ``hdr``: the inverse of :func:`elevation_of`."""
    from geometry_msgs.msg import Point, Pose, Quaternion
    from grid_map_msgs.msg import GridMap, GridMapInfo

    rows, cols = grid.shape
    x0, x1, y0, y1 = grid.extent
    pose = Pose(position=Point(x=(x0 + x1) / 2, y=(y0 + y1) / 2, z=pose_z),
                orientation=Quaternion(w=1.0))  # fmt: skip
    info = GridMapInfo(resolution=float(grid.resolution), length_x=cols * grid.resolution,
                       length_y=rows * grid.resolution, pose=pose)  # fmt: skip
    return GridMap(header=hdr, info=info, layers=list(layers), data=layer_arrays(layers))


def elevation_of(msg, layer: str = "elevation") -> ElevationMap:
    """Layer ``layer`` of a GridMap message as an ElevationMap in the message's frame (any
    size, start indices and layer order); :class:`MtrmapError` says what is wrong with it."""
    if msg.info.resolution <= 0 or not math.isfinite(msg.info.resolution):
        raise MtrmapError(f"GridMap resolution {msg.info.resolution} is not a positive number")
    if not msg.layers:
        raise MtrmapError("GridMap has no layers")
    cols, rows = (round(n / msg.info.resolution) for n in (msg.info.length_x, msg.info.length_y))
    if rows == 0 or cols == 0 or not any(len(a.data) for a in msg.data):
        raise MtrmapError(f"GridMap is empty ({cols} x {rows} cells)")
    return gridmap_to_elevation(msg, layer)


def layers_of(msg) -> dict[str, np.ndarray]:
    """Every layer of a GridMap as (H, W) float32 (row = +y, col = +x)."""
    return {name: layer_matrix(msg, name)[::-1, ::-1].T for name in msg.layers}


def mtrmap_msg(source, mtr: MTrMap, emap: ElevationMap):
    """The mapper's output for GridMap ``source``: its header and info (frame, stamp, geometry,
    position), layers ``trav_k0`` .. ``trav_k7`` and ``observed`` on its cells (the same layers
    as ``mtrmap map`` writes into a bag), start indices 0. A map resampled to the model's cell
    size (``emap``'s differs from the source's) gets ``emap``'s geometry instead, centred on
    it, at the source's pose height."""
    layers = mtrmap_layers(mtr, emap)
    if math.isclose(emap.resolution, source.info.resolution, rel_tol=1e-9):
        from grid_map_msgs.msg import GridMap

        return GridMap(header=source.header, info=source.info, layers=list(layers),
                       data=layer_arrays(layers))  # fmt: skip
    return gridmap_msg(layers, emap, source.header, source.info.pose.position.z)


def mtrmap_of(msg) -> MTrMap:
    """An MTrMap from a GridMap that carries ``trav_k0`` .. ``trav_k7`` (the mapper's output),
    with its ``observed`` layer where it has one."""
    from mtrmap.grid import DIRECTION_NAMES

    absent = [n for n in DIRECTION_NAMES if n not in msg.layers]
    if absent:
        raise MtrmapError(
            f"GridMap has no layers {absent}: expected an MTrMap (mtrmap ros2 mapper's output); "
            f"it has {list(msg.layers)}"
        )
    grid = elevation_of(msg, DIRECTION_NAMES[0])
    trav = np.stack([elevation_of(msg, n).heights for n in DIRECTION_NAMES]).astype(np.float32)
    return MTrMap(resolution=grid.resolution, origin=grid.origin, trav=trav,
                  frame_id=grid.frame_id)  # fmt: skip


# --- PointCloud2 --------------------------------------------------------------------------------


def points_of(cloud) -> np.ndarray:
    """(N, 3) float64 x, y, z of a PointCloud2 in its header's frame: fields at any offsets
    beside others, organised or not, either byte order; points with a NaN or inf dropped."""
    fields = {f.name: f for f in cloud.fields}
    absent = [n for n in "xyz" if n not in fields]
    if absent:
        raise MtrmapError(
            f"PointCloud2 has no field(s) {absent}; fields: {sorted(fields)} (expected x, y, z)"
        )
    bad = [f"{n} ({fields[n].datatype})" for n in "xyz" if fields[n].datatype not in _FIELD_TYPES]
    if bad:
        raise MtrmapError(
            f"PointCloud2 coordinates must be FLOAT32 (7) or FLOAT64 (8); got {', '.join(bad)}"
        )
    width, height = int(cloud.width), int(cloud.height)
    step, row_step = int(cloud.point_step), int(cloud.row_step)
    if width * height == 0:
        return np.zeros((0, 3))
    buf = np.frombuffer(memoryview(cloud.data).cast("B"), np.uint8)
    if step <= 0 or row_step < width * step or buf.size < (height - 1) * row_step + width * step:
        raise MtrmapError(
            f"PointCloud2 holds {buf.size} bytes, too few for {height} x {width} points of "
            f"{step} bytes (row_step {row_step})"
        )
    # each row's points, skipping the padding at a row's end (the last row may lack it)
    rows = np.lib.stride_tricks.as_strided(buf, (height, width * step), (row_step, 1))
    points = np.ascontiguousarray(rows).reshape(-1, step)
    order = ">" if cloud.is_bigendian else "<"
    out = np.empty((width * height, 3))
    for i, name in enumerate("xyz"):
        f = fields[name]
        dtype = np.dtype(order + _FIELD_TYPES[f.datatype])
        if f.offset + dtype.itemsize > step:
            raise MtrmapError(
                f"PointCloud2 field {name} at offset {f.offset} lies outside its {step}-byte point"
            )
        out[:, i] = points[:, f.offset : f.offset + dtype.itemsize].copy().view(dtype).ravel()
    return out[np.isfinite(out).all(axis=1)]


def cloud_msg(points: np.ndarray, hdr):
    """An unorganised PointCloud2 of (N, 3) ``points``, float32 x, y, z."""
    from sensor_msgs.msg import PointCloud2, PointField

    pts = np.ascontiguousarray(points, np.float32).reshape(-1, 3)
    fields = [PointField(name=n, offset=4 * i, datatype=7, count=1) for i, n in enumerate("xyz")]
    return PointCloud2(header=hdr, height=1, width=len(pts), fields=fields, is_bigendian=False,
                       point_step=12, row_step=12 * len(pts), data=pts.tobytes(),
                       is_dense=True)  # fmt: skip


# --- poses, paths, commands ---------------------------------------------------------------------


def yaw_of(q) -> float:
    """The yaw (rad, about z, counter-clockwise from x) of a quaternion message."""
    return math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))


def quaternion(roll: float, pitch: float, yaw: float):
    """The quaternion message of intrinsic z-y'-x'' angles (REP 103)."""
    from geometry_msgs.msg import Quaternion

    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return Quaternion(x=sr * cp * cy - cr * sp * sy, y=cr * sp * cy + sr * cp * sy,
                      z=cr * cp * sy - sr * sp * cy, w=cr * cp * cy + sr * sp * sy)  # fmt: skip


def quaternion_of(rotation: np.ndarray):
    """The quaternion message of a (3, 3) rotation matrix (child to parent)."""
    from geometry_msgs.msg import Quaternion

    r = np.asarray(rotation, float)
    w = math.sqrt(max(0.0, 1 + r[0, 0] + r[1, 1] + r[2, 2])) / 2
    x = math.copysign(math.sqrt(max(0.0, 1 + r[0, 0] - r[1, 1] - r[2, 2])) / 2, r[2, 1] - r[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1 - r[0, 0] + r[1, 1] - r[2, 2])) / 2, r[0, 2] - r[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1 - r[0, 0] - r[1, 1] + r[2, 2])) / 2, r[1, 0] - r[0, 1])
    return Quaternion(x=x, y=y, z=z, w=w)


def rotation_of(q) -> np.ndarray:
    """(3, 3) rotation matrix of a quaternion message (child to parent)."""
    x, y, z, w = q.x, q.y, q.z, q.w
    n = math.sqrt(x * x + y * y + z * z + w * w) or 1.0
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])  # fmt: skip


def planar_pose(pose) -> tuple[float, float, float]:
    """(x, y, yaw) of a ``geometry_msgs/Pose``."""
    return float(pose.position.x), float(pose.position.y), yaw_of(pose.orientation)


def path_msg(poses: np.ndarray, hdr):
    """A ``nav_msgs/Path`` of (N, 3) x, y, yaw poses. A pose driven backward into keeps its
    heading (the robot's, not the motion's), as Nav2's planners write reversing paths."""
    from geometry_msgs.msg import Point, Pose, PoseStamped
    from nav_msgs.msg import Path

    out = []
    for x, y, yaw in np.asarray(poses, float).reshape(-1, 3):
        pose = Pose(position=Point(x=float(x), y=float(y)), orientation=quaternion(0, 0, yaw))
        out.append(PoseStamped(header=hdr, pose=pose))
    return Path(header=hdr, poses=out)


def poses_of(path) -> np.ndarray:
    """(N, 3) x, y, yaw of a ``nav_msgs/Path``."""
    return np.array([planar_pose(p.pose) for p in path.poses], float).reshape(-1, 3)


def twist_msg(speed_mps: float = 0.0, yaw_rate_rad_s: float = 0.0):
    from geometry_msgs.msg import Twist, Vector3

    return Twist(linear=Vector3(x=float(speed_mps)), angular=Vector3(z=float(yaw_rate_rad_s)))
