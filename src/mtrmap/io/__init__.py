"""Reading and writing elevation maps in the formats real maps come in.

:func:`load_elevation` picks the reader by the file's format:

=====================  ==========================================  ======================
format                 what it needs besides the path              reader
=====================  ==========================================  ======================
``.npz`` (ours)        nothing (``resolution`` if not stored)      :mod:`mtrmap.io.npz`
``.npy``               ``resolution``                              :mod:`mtrmap.io.npz`
``.png`` 8/16-bit      ``resolution``, ``height_range``, layout    :mod:`mtrmap.io.png`
``.tif`` GeoTIFF       nothing                                     :mod:`mtrmap.io.geotiff`
ROS 1 ``.bag``         ``layer`` (default elevation), ``topic``    :mod:`mtrmap.io.gridmap`
ROS 2 bag directory    as ROS 1                                    :mod:`mtrmap.io.gridmap`
``.rda`` / ``.RData``  nothing (raster::RasterLayer)               :mod:`mtrmap.io.rdata`
=====================  ==========================================  ======================
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from mtrmap.errors import MtrmapError, UnknownFormatError
from mtrmap.grid import ElevationMap, MTrMap
from mtrmap.io import geotiff, gridmap, npz, png, rdata

FORMATS = ("npz", "npy", "png", "geotiff", "ros1", "ros2", "rdata")
_SUFFIXES = {
    ".npz": "npz",
    ".npy": "npy",
    ".png": "png",
    ".tif": "geotiff",
    ".tiff": "geotiff",
    ".bag": "ros1",
    ".rda": "rdata",
    ".rdata": "rdata",
}


def detect_format(path: str | Path) -> str:
    """The format name of ``path`` (one of :data:`FORMATS`), from its suffix or layout."""
    path = Path(path)
    if not path.exists():
        raise MtrmapError(f"{path} does not exist")
    if gridmap.is_ros2_bag(path):
        return "ros2"
    fmt = _SUFFIXES.get(path.suffix.lower())
    if fmt is None:
        raise UnknownFormatError(
            f"{path}: unknown elevation-map format {path.suffix or '(no suffix)'!r}; "
            f"readable: .npz .npy .png .tif/.tiff .bag, ROS 2 bag folders, .rda"
        )
    return fmt


def load_elevation(
    path: str | Path,
    *,
    resolution: float | None = None,
    height_range: tuple[float, float] | None = None,
    layer: str | None = None,
    topic: str | None = None,
    index: int = 0,
    png_layout: str = "image",
    origin: tuple[float, float] | None = None,
    format: str | None = None,
    height_scale: float | None = None,
) -> ElevationMap:
    """Read an elevation map from any supported format (see the module table).

    Args:
        resolution: cell size in metres; required where the file does not store it (PNG,
            .npy), and checked against the file's where it does.
        height_range: (lo, hi) metres a PNG's pixel range maps to.
        layer: grid_map layer (default ``elevation``), npz key or R object name.
        topic: the GridMap topic of a bag with several.
        index: which GridMap message of the topic (default 0).
        png_layout: ``image`` (north up) or ``grid_map`` (grid_map_cv index order).
        origin: map-frame corner of cell (0, 0) for formats that do not store one.
        format: force a reader instead of guessing from the path.
        height_scale: metres per stored unit for arrays of numbers (.npz, .npy, GeoTIFF), e.g.
            0.01 for centimetres; required where they are integers (their unit is not stored).

    Raises:
        MtrmapError: unreadable or unknown file, missing argument, no known heights.
    """
    path = Path(path)
    fmt = format or detect_format(path)
    if height_range is not None and fmt != "png":
        raise MtrmapError(
            f"height_range (--height-range) says what PNG pixel values mean; {path} is {fmt}, "
            "which stores heights: drop the option"
        )
    if height_scale is not None and fmt not in ("npz", "npy", "geotiff"):
        raise MtrmapError(
            f"height_scale (--height-scale) applies to arrays of numbers (.npz, .npy, GeoTIFF); "
            f"{path} is {fmt}, whose heights are metres"
            + (" from --height-range" if fmt == "png" else "")
        )
    if fmt == "npz":
        emap = npz.read_npz(path, resolution, layer, height_scale)
    elif fmt == "npy":
        emap = npz.read_npy(path, resolution, height_scale)
    elif fmt == "png":
        emap = png.read_png(path, resolution, height_range, png_layout)
    elif fmt == "geotiff":
        emap = geotiff.read_geotiff(path, resolution, height_scale)
    elif fmt in ("ros1", "ros2"):
        emap = gridmap.read_gridmap(path, layer or "elevation", topic, index, resolution)
    elif fmt == "rdata":
        emap = rdata.read_rdata(path, resolution, layer)
    else:
        raise UnknownFormatError(f"unknown format {fmt!r}; formats: {FORMATS}")
    if origin is not None:
        emap = emap.replace(origin=origin)
    if not emap.valid.any():
        raise MtrmapError(f"{path} holds no known heights (every cell is NaN / no-data)")
    return emap


def save_elevation(emap: ElevationMap, path: str | Path, **options) -> None:
    """Write ``emap`` by suffix: ``.npz``, ``.png`` or ``.tif``.

    PNG options: ``height_range``, ``bits`` (8 / 16), ``layout`` (see :mod:`mtrmap.io.png`).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".npz":
        npz.write_npz(emap, path)
    elif suffix == ".png":
        png.write_png(emap, path, **options)
    elif suffix in (".tif", ".tiff"):
        geotiff.write_geotiff(emap, path)
    else:
        raise UnknownFormatError(
            f"cannot write elevation maps as {suffix!r}; use .npz, .png or .tif"
        )


def is_mtrmap_file(path: str | Path) -> bool:
    """Whether ``path`` is an ``.npz`` holding an MTrMap (a ``trav`` array)."""
    path = Path(path)
    if path.suffix.lower() != ".npz" or not path.is_file():
        return False
    try:
        data = np.load(path, allow_pickle=False)
    except (OSError, EOFError, ValueError, zipfile.BadZipFile):  # not a readable npz archive
        return False
    if not isinstance(data, np.lib.npyio.NpzFile):  # a .npy array saved under .npz
        return False
    with data:
        return "trav" in data.files


def load_mtrmap(path: str | Path) -> MTrMap:
    """Read an MTrMap ``.npz`` (keys trav, resolution, origin, model_id, observed if there)."""
    path = Path(path)
    with np.load(path, allow_pickle=False) as data:
        if "trav" not in data.files:
            raise MtrmapError(f"{path} is not an MTrMap file (no 'trav' array)")
        return MTrMap(
            resolution=float(data["resolution"]),
            origin=tuple(data["origin"]),
            trav=data["trav"],
            model_id=str(data["model_id"]) if "model_id" in data.files else "",
            observed=data["observed"] if "observed" in data.files else None,
        )


__all__ = [
    "FORMATS",
    "detect_format",
    "is_mtrmap_file",
    "load_elevation",
    "load_mtrmap",
    "save_elevation",
]
