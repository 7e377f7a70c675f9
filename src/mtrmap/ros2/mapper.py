"""``mtrmap ros2 mapper``: GridMap elevation in, MTrMap GridMap out, at the sensor's rate.

For each ``grid_map_msgs/GridMap`` on the input topic (elevation_mapping's, or ``mtrmap ros2
elevation``'s), the node publishes one GridMap with the input's header (frame, stamp) and info
(resolution, lengths, pose) and the layers ``trav_k0`` .. ``trav_k7`` (P(traversable) toward
heading k * 45 deg counter-clockwise from the frame's x axis, NaN unknown) and ``observed``: the
layers ``mtrmap map`` writes for the same message in a bag, by the same code
(:func:`mtrmap.io.gridmap_stream.mtrmap_layers`).

The input may have any size, start indices and layer order; other layers are ignored. The
newest message wins (:class:`~mtrmap.ros2.node.Latest`): a map that takes longer than the
input period is never queued behind. Consecutive maps of a moving robot-centric window are
mapped by :class:`~mtrmap.mapping.rolling.RollingMTrMapper`, which recomputes only the cells
whose receptive field changed; with ``tolerance_m = 0`` (the default here) its output is the
full map's, to float rounding.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from mtrmap.errors import MtrmapError
from mtrmap.grid import MTrMap
from mtrmap.mapping.mtrmapper import MTrMapper, check_memory
from mtrmap.mapping.rolling import RollingMTrMapper
from mtrmap.ros2 import messages
from mtrmap.ros2.node import Complaints, Latest, StampOrder, Timings

NODE_NAME = "mtrmap_mapper"


@dataclass
class MapperOptions:
    """Attributes:
    input: the elevation GridMap topic.
    output: the MTrMap GridMap topic.
    layer: the input's elevation layer.
    resample: cell size (m) to resample inputs to, or None: inputs at another cell size
        than the model's are then refused (in the log, with the fix).
    tolerance_m: the rolling mapper's tolerance (0: exact).
    """

    input: str = "/elevation_map"
    output: str = "/mtrmap"
    layer: str = "elevation"
    resample: float | None = None
    tolerance_m: float = 0.0
    fill_holes: int = 0


class MapperNode:
    """The mapper wired into ``node`` (an rclpy node): subscription, worker, publisher."""

    def __init__(self, node, mapper: MTrMapper, opts: MapperOptions, qos):
        from grid_map_msgs.msg import GridMap

        self.node, self.opts = node, opts
        self.rolling = RollingMTrMapper(
            mapper, tolerance_m=opts.tolerance_m, fill_holes_cells=opts.fill_holes
        )
        self.complaints = Complaints(node.get_logger())
        self.publisher = node.create_publisher(GridMap, opts.output, qos)
        self.latest = Latest(self._map, "mtrmap-mapper", node)
        self.subscription = node.create_subscription(GridMap, opts.input, self._receive, qos)
        self.timings = Timings(node, "map", self.complaints,
                               "; crop the map, --resample coarser or give it more --threads")
        self.order = StampOrder(self.complaints, "GridMap")
        node.get_logger().info(
            f"mapping {opts.input} ({opts.layer}) -> {opts.output} at "
            f"{mapper.resolution:g} m cells"
        )

    def _receive(self, msg) -> None:
        self.timings.arrived()
        self.latest.put(msg)

    def _map(self, msg) -> None:
        stamp = messages.stamp_ns(msg.header.stamp)
        if not self.order.accept(stamp):
            return
        try:
            start = time.perf_counter()
            emap = self._elevation(msg)
            out = messages.mtrmap_msg(msg, self._mtrmap(emap), emap)
        except MtrmapError as err:
            self.complaints.warn("input", f"GridMap on {self.opts.input} not mapped: {err}")
            return
        self.complaints.clear("input")
        if np.isfinite(emap.heights).any():
            self.complaints.clear("unknown")
        else:
            self.complaints.warn("unknown", "the elevation layer is all NaN: published as unknown")
        self.publisher.publish(out)
        self.order.done(stamp)
        stats, figures = self.rolling.stats, {}
        if np.isfinite(emap.heights).any():  # an all-unknown map ran no network
            figures = {"recomputed_fraction": stats.recomputed_fraction,
                       "changed_fraction": stats.changed_fraction,
                       "new_fraction": stats.new_fraction}  # fmt: skip
        self.timings.add(time.perf_counter() - start, **figures)

    def _mtrmap(self, emap) -> MTrMap:
        """The rolling mapper's MTrMap, or an all-unknown one for a map with no known height
        (the network is not run on nothing, and the rolling state is kept for the next)."""
        if np.isfinite(emap.heights).any():
            return self.rolling.update(emap).mtrmap
        trav = np.full((8, *emap.shape), np.nan, np.float32)
        return MTrMap(resolution=emap.resolution, origin=emap.origin, trav=trav,
                      frame_id=emap.frame_id)  # fmt: skip

    def _elevation(self, msg):
        emap = messages.elevation_of(msg, self.opts.layer)
        check_memory(emap.shape)
        resolution = self.rolling.mapper.resolution
        if self.opts.resample is not None and not np.isclose(emap.resolution, self.opts.resample):
            emap = emap.resample(self.opts.resample)
        elif not np.isclose(emap.resolution, resolution):
            raise MtrmapError(
                f"its cells are {emap.resolution:g} m and the model works at {resolution:g} m: "
                f"start the node with --resample {resolution:g} (or -p resample:={resolution:g})"
            )
        return emap

    def close(self) -> None:
        self.latest.stop()
