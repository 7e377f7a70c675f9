"""Every GridMap message of a bag mapped into a bag of the same kind (``mtrmap map RUN.bag``).

Output message n is input message n (same topic, bag timestamp, header -- stamp and frame_id --
and info -- resolution, lengths, pose) with

- its layers unchanged, the circular buffer unwrapped (start indices 0; see
  :mod:`mtrmap.io.gridmap` for grid_map's conventions);
- ``trav_k0`` .. ``trav_k7``: the MTrMap's P(traversable) toward heading k*45 deg, NaN where
  unknown;
- ``observed``: the least observed share of the robot's footprint over the 8 headings
  (``MTrMap.observed``); where the MTrMap carries none, 1 where any ``trav_k`` is known, else 0.

A MTrMap on another grid than the message's (the elevation was resampled to the model's cell
size) is read back onto the message's cells by nearest cell centre, so the output keeps the
input's grid.

A ROS 1 ``.bag`` gives a ROS 1 ``.bag``; a ROS 2 bag folder gives a ROS 2 folder in the same
storage (sqlite3 or mcap). The bag is written into a hidden temporary sibling of the output and
renamed onto it once its writer is closed, so the output path only ever holds a complete bag:
an interrupted run (Ctrl-C) leaves a valid bag of the messages mapped so far, a bad message
leaves nothing, and a killed process at most the hidden sibling.
"""

from __future__ import annotations

import shutil
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from mtrmap.errors import MtrmapError
from mtrmap.grid import DIRECTION_NAMES, ElevationMap, MTrMap
from mtrmap.io.gridmap import (
    _damaged_bag_errors,
    _open_reader,
    gridmap_connections,
    gridmap_to_elevation,
    is_ros2_bag,
    layer_matrix,
    matrix_array,
)

MapFn = Callable[[ElevationMap], MTrMap]  # one message's elevation -> its MTrMap
Progress = Callable[[Iterator, int], Iterable]  # (items, total) -> the items, shown as they go
OBSERVED_LAYER = "observed"


@dataclass
class StreamSummary:
    """What a run wrote: ``written`` of ``total`` messages to ``out``, the mapping time of each
    (s), and whether it stopped early on Ctrl-C (``out`` then holds the ``written`` first)."""

    out: Path
    total: int
    mapping_s: list[float] = field(default_factory=list)
    interrupted: bool = False

    @property
    def written(self) -> int:
        return len(self.mapping_s)


# --- one message ------------------------------------------------------------------------------


def observed_layer(mtr: MTrMap) -> np.ndarray:
    """(H, W) float32: the minimum of ``mtr.observed`` over the 8 headings, or, for an MTrMap
    without it, 1 where any heading is known and 0 elsewhere."""
    observed = getattr(mtr, "observed", None)
    if observed is not None:
        return np.asarray(observed, np.float32).min(axis=0)
    return np.isfinite(mtr.trav).any(axis=0).astype(np.float32)


def on_grid(values: np.ndarray, src: MTrMap, dst: ElevationMap, fill: float) -> np.ndarray:
    """(..., H, W) ``values`` on ``src``'s cells read at the centres of ``dst``'s cells (nearest
    cell; ``fill`` outside ``src``). The same array where the grids are the same."""
    same = src.shape == dst.shape and np.allclose(
        (src.resolution, *src.origin), (dst.resolution, *dst.origin), rtol=0, atol=1e-9
    )
    if same:
        return values
    rows, cols = np.indices(dst.shape)
    row, col = src.world_to_index(*dst.cell_to_world(rows, cols))
    inside = (row >= 0) & (row < src.shape[0]) & (col >= 0) & (col < src.shape[1])
    out = values[..., np.clip(row, 0, src.shape[0] - 1), np.clip(col, 0, src.shape[1] - 1)]
    out[..., ~inside] = fill
    return out


def mtrmap_layers(mtr: MTrMap, grid: ElevationMap) -> dict[str, np.ndarray]:
    """The (H, W) float32 layers ``trav_k0`` .. ``trav_k7`` and ``observed`` on ``grid``."""
    trav = on_grid(mtr.trav, mtr, grid, np.nan)
    layers = {name: trav[k] for k, name in enumerate(DIRECTION_NAMES)}
    layers[OBSERVED_LAYER] = on_grid(observed_layer(mtr), mtr, grid, 0.0)
    return layers


def with_layers(msg, layers: dict[str, np.ndarray], types):
    """``msg`` with its layers unwrapped to start indices 0 and (H, W) ``layers`` (on the map's
    own cells, row = +y, col = +x) appended; header and info are the input's objects."""
    new = [name for name in layers if name in msg.layers]
    if new:
        raise MtrmapError(
            f"the GridMap already has layers {new}; map a bag of elevation maps, not an output "
            "of mtrmap map"
        )
    names = list(msg.layers)
    data = [matrix_array(layer_matrix(msg, name), types) for name in names]
    data += [matrix_array(np.asarray(v, np.float32).T[::-1, ::-1], types) for v in layers.values()]
    return replace(
        msg, layers=names + list(layers), data=data, outer_start_index=0, inner_start_index=0
    )


def map_messages(
    messages: Iterable[tuple[int, object]], to_mtrmap: MapFn, types, layer: str = "elevation"
) -> Iterator[tuple[int, object, float]]:
    """(timestamp_ns, output message, mapping seconds) for each (timestamp_ns, GridMap message)
    of ``messages``, in order; ``types`` is the typestore's ``types`` the messages come from.

    Raises:
        MtrmapError: a message that cannot be mapped, its index named.
    """
    for n, (timestamp, msg) in enumerate(messages):
        try:
            emap = gridmap_to_elevation(msg, layer)
            start = time.perf_counter()
            mtr = to_mtrmap(emap)
            seconds = time.perf_counter() - start
            out = with_layers(msg, mtrmap_layers(mtr, emap), types)
        except MtrmapError as err:
            raise MtrmapError(f"GridMap message {n}: {err}") from err
        yield timestamp, out, seconds


# --- bags -------------------------------------------------------------------------------------


def check_output_bag(src: Path, out: Path) -> None:
    """Refuse an output that exists (bags are never overwritten) or is not of ``src``'s kind:
    a ROS 1 ``.bag`` file for a ROS 1 bag, a folder (not ``.bag``) for a ROS 2 bag."""
    src, out = Path(src), Path(out)
    if out.exists() or out.is_symlink():
        raise MtrmapError(f"{out} exists; bags are never overwritten: remove it or choose another")
    if is_ros2_bag(src):
        if out.suffix.lower() in (".bag", ".db3", ".mcap"):
            raise MtrmapError(
                f"{src} is a ROS 2 bag, so the output is a ROS 2 bag folder; {out} names a "
                f"{out.suffix} file: give a folder name without it"
            )
    elif out.suffix.lower() != ".bag":
        raise MtrmapError(
            f"{src} is a ROS 1 bag, so the output is a ROS 1 bag; {out} does not end in .bag: "
            f"give NAME.bag"
        )


def map_gridmap_bag(
    src: Path,
    out: Path,
    to_mtrmap: MapFn,
    layer: str = "elevation",
    topic: str | None = None,
    progress: Progress | None = None,
) -> StreamSummary:
    """Map every GridMap message on ``topic`` of bag ``src`` into a new bag ``out`` (see the
    module docstring). The first message is mapped before anything is written, so a bag the
    model cannot read leaves nothing behind.

    Raises:
        MtrmapError: an unreadable bag, no such topic or layer, a message the model cannot map
            (then nothing is written), an existing output.
        KeyboardInterrupt: Ctrl-C before the first message was mapped (nothing written); later
            ones end the run early with ``interrupted`` set.
    """
    src, out = Path(src), Path(out)
    check_output_bag(src, out)
    tmp = _temporary_sibling(out)
    try:
        with _open_reader(src) as reader:
            conns = _connections(reader, src, topic)
            summary = StreamSummary(out, sum(c.msgcount for c in conns))
            inputs = _deserialized(reader, conns, src)
            outputs = map_messages(inputs, to_mtrmap, reader.typestore.types, layer)
            if progress is not None:
                outputs = iter(progress(outputs, summary.total))
            first = next(outputs, None)
            if first is None:
                raise MtrmapError(f"{src} has no GridMap messages on {conns[0].topic}")
            with _BagSink(tmp, reader, conns[0], _ros2_storage(src)) as sink:
                _write_all(sink, first, outputs, summary)
        if summary.interrupted and not summary.written:
            raise KeyboardInterrupt
        tmp.rename(out)
    except MtrmapError as err:
        raise MtrmapError(f"{err}; nothing was written to {out}") from err
    finally:
        _remove(tmp)
    return summary


def _write_all(sink: _BagSink, first, outputs: Iterator, summary: StreamSummary) -> None:
    """Write ``first`` and then ``outputs``; Ctrl-C stops it with ``summary.interrupted``."""
    try:
        for timestamp, msg, seconds in _chain(first, outputs):
            sink.write(timestamp, msg)
            summary.mapping_s.append(seconds)
    except KeyboardInterrupt:
        summary.interrupted = True


def _chain(first, rest: Iterator) -> Iterator:
    yield first
    yield from rest


def _connections(reader, src: Path, topic: str | None) -> list:
    try:
        return gridmap_connections(reader, src, topic)
    except _damaged_bag_errors() as err:
        raise _unreadable(src, err) from err


def _deserialized(reader, conns: list, src: Path) -> Iterator[tuple[int, object]]:
    """(bag timestamp ns, message) of ``conns``, in bag order; a damaged bag as MtrmapError."""
    try:
        for conn, timestamp, raw in reader.messages(connections=conns):
            yield timestamp, reader.deserialize(raw, conn.msgtype)
    except _damaged_bag_errors() as err:
        raise _unreadable(src, err) from err


def _unreadable(src: Path, err: BaseException) -> MtrmapError:
    return MtrmapError(f"{src} could not be read as a ROS bag ({type(err).__name__}: {err})")


def _ros2_storage(src: Path):
    """The rosbags StoragePlugin of ROS 2 bag ``src``; None for a ROS 1 bag."""
    if not is_ros2_bag(src):
        return None
    from rosbags.rosbag2 import StoragePlugin

    folder = src if src.is_dir() else src.parent
    return StoragePlugin.MCAP if any(folder.glob("*.mcap*")) else StoragePlugin.SQLITE3


class _BagSink:
    """A new bag at ``path`` with one connection like ``conn`` (ROS 1 when ``storage`` is None,
    else ROS 2 in that storage), messages serialised with ``reader``'s typestore."""

    def __init__(self, path: Path, reader, conn, storage) -> None:
        store = reader.typestore
        if storage is None:
            from rosbags.rosbag1 import Writer

            self.writer = Writer(path)
            self.writer.open()
            self.conn = self.writer.add_connection(
                conn.topic,
                conn.msgtype,
                msgdef=conn.msgdef.data,
                md5sum=conn.digest,
                callerid=getattr(conn.ext, "callerid", None),
                latching=getattr(conn.ext, "latching", None),
            )
            self.serialize = store.serialize_ros1
        else:
            from rosbags.rosbag2 import Writer

            self.writer = Writer(path, version=8, storage_plugin=storage)
            self.writer.open()
            self.conn = self.writer.add_connection(
                conn.topic,
                conn.msgtype,
                typestore=store,
                offered_qos_profiles=getattr(conn.ext, "offered_qos_profiles", ()),
            )
            self.serialize = store.serialize_cdr

    def write(self, timestamp: int, msg) -> None:
        self.writer.write(self.conn, timestamp, self.serialize(msg, self.conn.msgtype))

    def __enter__(self) -> _BagSink:
        return self

    def __exit__(self, *exc) -> None:
        self.writer.close()


def _temporary_sibling(out: Path) -> Path:
    """A free hidden path beside ``out`` (nothing is left there)."""
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
    tmp.rmdir()
    return tmp


def _remove(path: Path) -> None:
    if path.is_dir():
        shutil.rmtree(path)
    elif path.exists():
        path.unlink()
