"""``mtrmap demo``: the showcase scene (or a user's map), its MTrMap from the shipped model,
the elevation and 8-direction figures, and a per-feature summary of traversable headings."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from mtrmap.errors import MtrmapError
from mtrmap.grid import COMPASS, NUM_DIRECTIONS, ElevationMap, MTrMap
from mtrmap.io import save_elevation
from mtrmap.terrain.showcase import Feature, showcase_scene
from mtrmap.viz import plot_elevation, plot_mtrmap, save_figure


def feature_summary(mtr: MTrMap, feature: Feature) -> str:
    """Which headings are traversable on most of a feature's cells."""
    crop_rows, crop_cols = _box_cells(mtr, feature.box)
    trav = mtr.trav[:, crop_rows, crop_cols].reshape(NUM_DIRECTIONS, -1)
    known = np.isfinite(trav[0])
    if not known.any():
        return f"{feature.name}: unknown (outside the map's known area)"
    share = (trav[:, known] >= 0.5).mean(axis=1)
    yes = [COMPASS[k] for k in range(NUM_DIRECTIONS) if share[k] >= 0.5]
    no = [COMPASS[k] for k in range(NUM_DIRECTIONS) if share[k] < 0.5]
    return (
        f"{feature.name} ({feature.description}): traversable toward "
        f"{', '.join(yes) or 'no heading'}; not toward {', '.join(no) or 'none'}"
    )


def _box_cells(grid, box):
    x0, x1, y0, y1 = box
    rows, cols = grid.shape
    r0, c0 = (int(v) for v in grid.world_to_index(x0, y0))
    r1, c1 = (int(v) for v in grid.world_to_index(x1, y1))
    return slice(max(r0, 0), min(r1 + 1, rows)), slice(max(c0, 0), min(c1 + 1, cols))


def run_demo(
    out: Path,
    input_path: str | None,
    load: Callable[[str], ElevationMap],
    model: Path | None = None,
) -> None:
    """Write elevation.png, mtrmap.png, mtrmap.npz and summary.txt into ``out``."""
    from mtrmap.mapping.mtrmapper import MTrMapper, save_mtrmap

    if input_path:
        emap, features, name = load(input_path), [], Path(input_path).name
    else:
        (emap, features), name = showcase_scene(), "showcase scene"
    try:
        mapper = MTrMapper.from_checkpoint(model) if model else MTrMapper.from_pretrained()
    except MtrmapError as err:
        raise MtrmapError(f"{err}") from err
    mapper.check(emap)
    mapper.map(emap)  # warm-up, so the rate below is the steady state
    start = time.perf_counter()
    result = mapper.map(emap)
    seconds = time.perf_counter() - start
    out.mkdir(parents=True, exist_ok=True)
    save_elevation(emap, out / "elevation.npz")
    save_mtrmap(result, out / "mtrmap.npz")
    save_figure(plot_elevation(emap, title=f"{name}: {emap.describe()}"), out / "elevation.png")
    save_figure(plot_mtrmap(result.mtrmap, emap, title=f"{name}: MTrMap"), out / "mtrmap.png")
    lines = [f"{name}: {emap.describe()}"]
    lines += [f"  {feature_summary(result.mtrmap, f)}" for f in features]
    width, height = emap.size_m
    lines.append(
        f"MTrMap ({width:.0f} x {height:.0f} m, 8 directions) in {seconds * 1000:.0f} ms "
        f"= {1 / seconds:.1f} maps/s on this machine"
    )
    lines.append(f"figures: {out / 'mtrmap.png'}, {out / 'elevation.png'}")
    (out / "summary.txt").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
