"""``mtrmap demo``: the showcase scene (or a user's map), its MTrMap from the shipped model,
the elevation and 8-direction figures, and a per-feature summary of traversable headings.

On the showcase scene each feature is also driven in the MuJoCo simulation that made the
training labels (a few cells x 8 headings, about a second), so the summary shows what the model
says beside what the physics says, and how often they agree."""

from __future__ import annotations

import importlib.util
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from tqdm import tqdm

from mtrmap.config import from_dict
from mtrmap.errors import MtrmapError
from mtrmap.grid import COMPASS, NUM_DIRECTIONS, ElevationMap, MTrMap
from mtrmap.io import save_elevation
from mtrmap.labels import LabelThresholds
from mtrmap.mapping.mtrmapper import MTrMapper, save_mtrmap
from mtrmap.models.checkpoint import read_meta
from mtrmap.pretrained import pretrained_student
from mtrmap.robot import RobotSpec
from mtrmap.terrain.showcase import Feature, showcase_scene
from mtrmap.viz import plot_elevation, plot_mtrmap, save_figure


def model_verdict(mtr: MTrMap, feature: Feature) -> np.ndarray | None:
    """(8,) bool: heading k is traversable on most of the feature's known cells (None: none
    known)."""
    crop_rows, crop_cols = _box_cells(mtr, feature.box)
    trav = mtr.trav[:, crop_rows, crop_cols].reshape(NUM_DIRECTIONS, -1)
    known = np.isfinite(trav[0])
    if not known.any():
        return None
    return (trav[:, known] >= 0.5).mean(axis=1) >= 0.5


def simulated_verdict(
    emap: ElevationMap, feature: Feature, robot: RobotSpec, cells: int = 3
) -> np.ndarray:
    """(8,) bool: the simulation labels heading k traversable on most of ``cells`` cells spread
    along the feature box's longer side (through its middle)."""
    x0, x1, y0, y1 = feature.box
    t = (np.arange(cells) + 0.5) / cells
    if x1 - x0 >= y1 - y0:
        xs, ys = x0 + t * (x1 - x0), np.full(cells, (y0 + y1) / 2)
    else:
        xs, ys = np.full(cells, (x0 + x1) / 2), y0 + t * (y1 - y0)
    rows, cols = (np.asarray(v, int) for v in emap.world_to_index(xs, ys))
    xs, ys = emap.cell_to_world(rows, cols)  # cell centres, where samples are simulated
    poses = [(x, y, 45.0 * k) for x, y in zip(xs, ys, strict=True) for k in range(NUM_DIRECTIONS)]
    from mtrmap.sim.config import SimConfig  # the sim extra: MuJoCo
    from mtrmap.sim.poses import simulate_poses

    results = simulate_poses(emap, poses, SimConfig(robot=robot), LabelThresholds())
    labels = np.array([label for _, label in results]).reshape(cells, NUM_DIRECTIONS)
    return (labels == 1).mean(axis=0) > 0.5


def _headings(verdict: np.ndarray) -> str:
    yes = [COMPASS[k] for k in range(NUM_DIRECTIONS) if verdict[k]]
    no = [COMPASS[k] for k in range(NUM_DIRECTIONS) if not verdict[k]]
    return (
        f"traversable toward {', '.join(yes) or 'no heading'}; not toward {', '.join(no) or 'none'}"
    )


def feature_summary(mtr: MTrMap, feature: Feature) -> str:
    """Which headings are traversable on most of a feature's cells."""
    verdict = model_verdict(mtr, feature)
    if verdict is None:
        return f"{feature.name}: unknown (outside the map's known area)"
    return f"{feature.name} ({feature.description}): {_headings(verdict)}"


def _feature_lines(mtr: MTrMap, emap: ElevationMap, features, robot: RobotSpec) -> list[str]:
    """Per feature: the model's headings, the simulation's, and the agreement over all."""
    if not features:
        return []
    if importlib.util.find_spec("mujoco") is None:  # a runtime install: no simulation
        return [f"  {feature_summary(mtr, f)}" for f in features] + [
            "  (pip install 'mtrmap[sim]' to check each feature in the MuJoCo simulation)"
        ]
    lines, agree = [], 0
    for feature in tqdm(features, desc="simulating the features", unit="feature", leave=False):
        lines.append(f"  {feature_summary(mtr, feature)}")
        model, sim = model_verdict(mtr, feature), simulated_verdict(emap, feature, robot)
        lines.append(f"    simulation: {_headings(sim)}")
        agree += 0 if model is None else int((model == sim).sum())
    total = len(features) * NUM_DIRECTIONS
    lines.append(f"  model and simulation agree on {agree} of {total} feature headings")
    return lines


def _model_robot(model: Path | None) -> RobotSpec:
    """The robot the student was trained for (its checkpoint says)."""
    meta = read_meta(model or pretrained_student())
    return from_dict(RobotSpec, meta.get("robot", {}), where="model robot")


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
    lines += _feature_lines(result.mtrmap, emap, features, _model_robot(model))
    width, height = emap.size_m
    lines.append(
        f"MTrMap ({width:.0f} x {height:.0f} m, 8 directions) in {seconds * 1000:.0f} ms "
        f"= {1 / seconds:.1f} maps/s on this machine"
    )
    lines.append(f"figures: {out / 'mtrmap.png'}, {out / 'elevation.png'}")
    (out / "summary.txt").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
