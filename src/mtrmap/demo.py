"""``mtrmap demo``: the showcase scene (or a user's map), its figures and a short summary.

Until a trained model ships, the demo plots the terrain; the MTrMap panels come with the model.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from mtrmap.grid import ElevationMap
from mtrmap.io import save_elevation
from mtrmap.terrain.showcase import showcase_scene
from mtrmap.viz import plot_elevation, save_figure


def run_demo(out: Path, input_path: str | None, load: Callable[[str], ElevationMap]) -> None:
    """Write ``elevation.png``, ``elevation.npz`` and ``summary.txt`` into ``out``."""
    start = time.perf_counter()
    if input_path:
        emap, features, name = load(input_path), [], Path(input_path).name
    else:
        (emap, features), name = showcase_scene(), "showcase scene"
    out.mkdir(parents=True, exist_ok=True)
    save_elevation(emap, out / "elevation.npz")
    save_figure(plot_elevation(emap, title=f"{name}: {emap.describe()}"), out / "elevation.png")
    lines = [f"{name}: {emap.describe()}"]
    lines += [
        f"  {f.name}: {f.description}, x {f.box[0]:g}..{f.box[1]:g} m, "
        f"y {f.box[2]:g}..{f.box[3]:g} m"
        for f in features
    ]
    lines.append(f"figures in {out}/ ({time.perf_counter() - start:.1f} s)")
    (out / "summary.txt").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
