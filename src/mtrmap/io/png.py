"""Heightmap images: 8- and 16-bit grey PNGs in the elevation_mapping convention.

A pixel value p of an image with maximum value P (255 or 65535) is the height
``lo + p / P * (hi - lo)`` for the given ``height_range = (lo, hi)``; p = 0 means no data. An
alpha channel, where present, also marks no-data (alpha = 0). Neither the cell size nor the
height range is stored in a PNG, so the caller must supply both.

Two pixel layouts exist in the wild:

- ``"image"`` (default): north up. Image row 0 is the map's +y edge, column 0 its -x edge.
  This is what most heightmap exports and our writer use.
- ``"grid_map"``: grid_map's index order, as written by grid_map_cv and elevation_mapping:
  image row i runs along -x (row 0 at +x), column j along -y (column 0 at +y).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from mtrmap.errors import MissingArgumentError, MtrmapError
from mtrmap.fsutil import atomic_path
from mtrmap.grid import ElevationMap

LAYOUTS = ("image", "grid_map")


def image_to_map_order(pixels: np.ndarray, layout: str) -> np.ndarray:
    """Reorder an (rows, cols) image into ``heights[row=+y, col=+x]``."""
    if layout == "image":
        return pixels[::-1]
    if layout == "grid_map":
        return pixels[::-1, ::-1].T
    raise MtrmapError(f"unknown PNG layout {layout!r}; use one of {LAYOUTS}")


def map_to_image_order(heights: np.ndarray, layout: str) -> np.ndarray:
    """The inverse of :func:`image_to_map_order`."""
    if layout == "image":
        return heights[::-1]
    if layout == "grid_map":
        return heights.T[::-1, ::-1]
    raise MtrmapError(f"unknown PNG layout {layout!r}; use one of {LAYOUTS}")


def _require(path: Path, resolution, height_range) -> tuple[float, float]:
    missing = []
    if resolution is None:
        missing.append("resolution=METRES (--resolution)")
    if height_range is None:
        missing.append("height_range=(LO, HI) in metres (--height-range LO HI)")
    if missing:
        raise MissingArgumentError(
            f"{path} is a PNG heightmap, which stores neither cell size nor height scale: pass "
            + " and ".join(missing)
        )
    lo, hi = (float(v) for v in height_range)
    if not hi > lo:
        raise MtrmapError(f"height_range must be (lo, hi) with hi > lo, got {height_range}")
    return lo, hi


def _grey_and_alpha(image: Image.Image, path: Path) -> tuple[np.ndarray, np.ndarray, int]:
    """(grey values, valid mask, max value) of an image in any common PNG mode."""
    mode = image.mode
    if mode in ("I;16", "I;16B", "I;16L", "I"):
        grey = np.asarray(image, dtype=np.int64)
        return grey, np.ones(grey.shape, bool), 65535
    if mode in ("L", "P"):
        grey = np.asarray(image.convert("L"), dtype=np.int64)
        return grey, np.ones(grey.shape, bool), 255
    if mode in ("LA", "RGBA", "RGB", "PA"):
        rgba = np.asarray(image.convert("RGBA"), dtype=np.int64)
        if mode == "RGB" or mode == "RGBA":
            if not (
                np.array_equal(rgba[..., 0], rgba[..., 1])
                and np.array_equal(rgba[..., 1], rgba[..., 2])
            ):
                raise MtrmapError(
                    f"{path} is a colour image; a heightmap PNG must be grey (L, LA, I;16) "
                    "or grey RGB(A)"
                )
        return rgba[..., 0], rgba[..., 3] > 0, 255
    raise MtrmapError(f"{path} has PNG mode {mode!r}, not a grey heightmap")


def read_png(
    path: Path,
    resolution: float | None = None,
    height_range: tuple[float, float] | None = None,
    layout: str = "image",
    origin: tuple[float, float] = (0.0, 0.0),
) -> ElevationMap:
    """An elevation map from a heightmap PNG (see the module docstring for the encoding)."""
    lo, hi = _require(path, resolution, height_range)
    try:
        with Image.open(path) as image:
            image.load()
            grey, valid, top = _grey_and_alpha(image, path)
    except (UnidentifiedImageError, OSError, SyntaxError) as err:
        raise MtrmapError(f"{path} is not a readable PNG image ({err})") from err
    heights = lo + grey.astype(np.float64) / top * (hi - lo)
    heights[(grey == 0) | ~valid] = np.nan
    heights = image_to_map_order(heights, layout)
    return ElevationMap.from_array(heights, resolution, origin)


def write_png(
    emap: ElevationMap,
    path: Path,
    height_range: tuple[float, float] | None = None,
    bits: int = 16,
    layout: str = "image",
) -> None:
    """Write a heightmap PNG; unknown cells become 0 and valid ones 1..max.

    Args:
        height_range: (lo, hi) metres mapped to pixel 0..max; defaults to the map's own range.
        bits: 8 or 16. Quantisation step is (hi - lo) / (2**bits - 1).
    """
    if bits not in (8, 16):
        raise MtrmapError(f"PNG bit depth must be 8 or 16, got {bits}")
    valid = emap.valid
    if height_range is None:
        if not valid.any():
            raise MtrmapError("cannot write a PNG of a map with no known heights")
        height_range = (float(np.nanmin(emap.heights)), float(np.nanmax(emap.heights)))
        if height_range[1] <= height_range[0]:
            height_range = (height_range[0], height_range[0] + 1.0)
    lo, hi = height_range
    top = 2**bits - 1
    scaled = np.rint((np.nan_to_num(emap.heights, nan=lo) - lo) / (hi - lo) * top)
    pixels = np.clip(scaled, 1, top).astype(np.uint16 if bits == 16 else np.uint8)
    pixels[~valid] = 0
    pixels = np.ascontiguousarray(map_to_image_order(pixels, layout))
    image = Image.fromarray(pixels)  # uint16 -> "I;16", uint8 -> "L"
    with atomic_path(path) as tmp:
        image.save(tmp, format="PNG")
