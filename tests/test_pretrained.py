"""Behaviour of the shipped model on purpose-built scenes (none of them from its training set).

The paper's qualitative findings (Fig. 5, 6) must hold for the model we ship: a steep slope is
traversable down but not up, a narrow path only lengthwise, a large step not going up, flat
ground everywhere, a wall nowhere.
"""

import math

import numpy as np
import pytest

from mtrmap.mapping.mtrmapper import MTrMapper
from mtrmap.terrain import probes as probe_terrains


@pytest.fixture(scope="module")
def mapper() -> MTrMapper:
    """The shipped student. A missing or unreadable model fails every test here, never skips:
    mtrmap ships with its model, and these tests are what stands between a bad one and users."""
    return MTrMapper.from_pretrained()


def centre_probabilities(mapper, emap, cell=None):
    mtr = mapper(emap)
    row, col = cell or probe_terrains.centre_cell(emap)
    return mtr.trav[:, row, col]


def test_flat_ground_is_traversable_wherever_the_footprint_is_mostly_on_the_map(mapper):
    """Everywhere the map gives a value, without the unseen penalty; with it (the default),
    wherever at least 60 % of the footprint lies on the map. In the outermost band part of
    the footprint is off the map, unseen, and the penalty may lower P below 0.5 there (v0.5:
    b = 1.34, 0.47 where 48 % is off): a robot does not know what lies past its map."""
    emap = probe_terrains.flat()
    plain = MTrMapper.from_pretrained(unseen_penalty=0.0)(emap)
    known = np.isfinite(plain.trav)
    assert known.any() and (plain.trav[known] > 0.5).all()
    mtr = mapper(emap)
    assert np.array_equal(np.isfinite(mtr.trav), known)
    mostly = known & (mtr.observed >= 0.6)
    assert (mtr.trav[mostly] > 0.5).all()
    assert (mtr.trav[known] <= 0.5).mean() < 1e-3  # only a few edge cells
    assert (mtr.trav[known] <= plain.trav[known] + 1e-6).all()


@pytest.mark.parametrize("k", range(8))
def test_a_wall_is_traversable_in_no_direction(mapper, k):
    heading = k * math.pi / 4
    p = centre_probabilities(mapper, probe_terrains.wall(heading, height_m=0.5))
    assert p[k] < 0.5


def test_steep_slope_is_traversable_down_but_not_up(mapper):
    emap = probe_terrains.slope(32.0, rising_heading_rad=0.0)  # rises toward +x (k=0)
    p = centre_probabilities(mapper, emap)
    assert p[0] < 0.5 < p[4]


def assert_lengthwise_only(p: np.ndarray, along: int) -> None:
    """P(traversable) > 0.5 toward the path's two headings ``along``, ``along + 4``, < 0.5 else."""
    ends = [along, along + 4]
    assert (p[ends] > 0.5).all(), p
    assert (np.delete(p, ends) < 0.5).all(), p


# Raised 0.3 m paths from 0.68 m (1 cm to spare each side of the 0.67 m wheel span) to 1.0 m.
# The simulation labels the centre cell of each [1, 0, 0, 0, 1, 0, 0, 0] for k = 0..7 along x
# (benchmarks/behaviour.py prints it).
@pytest.mark.parametrize("width_cells", [17, 19, 21, 25])
def test_narrow_path_is_traversable_only_lengthwise(mapper, width_cells):
    p = centre_probabilities(
        mapper, probe_terrains.narrow_path(width_cells, height_m=0.3, axis_rad=0.0)
    )
    assert_lengthwise_only(p, along=0)


@pytest.mark.parametrize("width_cells", [17, 19, 21, 25])
def test_diagonal_narrow_path_is_traversable_only_lengthwise(mapper, width_cells):
    emap = probe_terrains.narrow_path(width_cells, height_m=0.3, axis_rad=math.pi / 4)
    p = centre_probabilities(mapper, emap)
    assert_lengthwise_only(p, along=1)


def test_large_step_is_not_traversable_going_up(mapper):
    emap = probe_terrains.step(0.35, offset_m=0.0)
    p = centre_probabilities(mapper, emap)
    assert p[0] < 0.5


def test_the_model_card_is_shipped_with_the_weights_and_quotes_their_report():
    """The card beside the weights gives each model's test accuracy and balanced accuracy as
    the shipped report.json has them, and the calibration the checkpoint carries."""
    import json
    import re

    from mtrmap.models.checkpoint import read_meta
    from mtrmap.pretrained import pretrained_student

    folder = pretrained_student().parent
    card = (folder / "MODEL_CARD.md").read_text()
    report = json.loads((folder / "report.json").read_text())["test"]
    rows = {"teacher": "teacher (UniTraT)", "student": "student (MultiTCNN, shipped)"}
    rows["geometric"] = "geometric baseline"
    for name, label in rows.items():
        row = next(line for line in card.splitlines() if line.startswith(f"| {label} |"))
        shown = [float(x) for x in re.findall(r"(\d+\.\d+) %", row)]
        want = [100 * report[name]["accuracy"], 100 * report[name]["balanced_accuracy"]]
        assert shown == pytest.approx(want, abs=0.005), (name, shown, want)
    student = read_meta(folder / "student")
    assert f"b = {student['unseen_penalty']['value']:.2f}" in card
    assert f"T = {student['temperature']['value']:.3f}" in card


def test_the_package_version_is_the_shipped_models_release():
    """pyproject.toml, ``mtrmap.__version__`` and the shipped checkpoints name one release."""
    from pathlib import Path

    import tomllib

    import mtrmap
    from mtrmap.models.checkpoint import read_meta
    from mtrmap.pretrained import pretrained_student, pretrained_teacher
    from mtrmap.workflows.release import release_name

    pyproject = Path(__file__).resolve().parents[1] / "pyproject.toml"
    assert tomllib.loads(pyproject.read_text())["project"]["version"] == mtrmap.__version__
    for folder in (pretrained_student(), pretrained_teacher()):
        assert read_meta(folder)["release"] == release_name(mtrmap.__version__) == "v0.5"


def test_the_shipped_onnx_export_is_the_shipped_weights():
    """The runtime install maps with ``student/student.onnx``: it must be an export of the
    shipped weights (stamped with their hash) that gives PyTorch's logits within the export
    bound, on maps of other sizes than it was checked on."""
    import torch

    from mtrmap.mapping.export import MAX_LOGIT_DIFFERENCE, ONNX_NAME, WEIGHTS_KEY, cached_session
    from mtrmap.mapping.onnx_runtime import _checked_beside
    from mtrmap.models.checkpoint import weights_sha256
    from mtrmap.models.registry import load_model
    from mtrmap.pretrained import pretrained_student
    from mtrmap.terrain.showcase import showcase_scene

    student = pretrained_student()
    onnx = _checked_beside(student)
    assert isinstance(onnx, bytes) and (student / ONNX_NAME).read_bytes() == onnx
    session = cached_session(onnx, weights_sha256(student))
    assert session is not None, f"{ONNX_NAME} is not stamped with the shipped weights' hash"
    assert session.get_modelmeta().custom_metadata_map[WEIGHTS_KEY] == weights_sha256(student)
    model = load_model(student, "cpu")
    rng = np.random.default_rng(3)
    (scene, _), random_map = showcase_scene(), rng.normal(size=(97, 211)) * 0.1
    for heights in (scene.heights, random_map):
        x = np.ascontiguousarray(heights[None], np.float32)
        with torch.no_grad():
            ref = model(torch.from_numpy(x)).numpy()
        assert np.abs(session.run(None, {"heights": x})[0] - ref).max() < MAX_LOGIT_DIFFERENCE


def test_beyond_the_edge_of_a_drop_seen_from_above_nothing_is_confidently_traversable(mapper):
    """The border of the unknown (README, "Maps as robots see them"): a robot drives toward a
    0.5 m drop and its lidar sees the top but barely the ground below the edge (a shadow).
    Heading west, off the drop, the cell at x decides where the front wheels (0.135 m behind
    the front end, radius 0.1375 m) are while the front end crosses the cell's circle:

    - x = +0.08 m: they stay on top, 0.19 m or more from the edge: traversable, with margin;
    - x = -0.40 and -0.48 m: they start 0.24-0.32 m past the edge, more than their radius, so
      they hang over the 0.5 m drop while the rear wheels are still on top: not traversable,
      with 4 cells of margin to the first zero of any MuJoCo measured (x = -0.24 with 4.1.0,
      -0.28 with 4.2.0) and 4 to the far end of the zeros (-0.64 / -0.68, where the whole
      robot is placed below);
    - x = -0.20 to -0.28 m: the wheels rest on the edge's corner, the borderline. Either label
      is right there, and it moves with the simulator's version; where the simulation says 0,
      the student must not say P >= 0.5.

    The student must give the first cell a value and none of the others a P(traversable) >=
    0.5 where they are not traversable: unknown, never confidently traversable."""
    from mtrmap.grid import ElevationMap
    from mtrmap.labels import LabelThresholds
    from mtrmap.sensing.lidar import lidar_preset
    from mtrmap.sensing.scan import scan_terrain
    from mtrmap.sim.config import SimConfig
    from mtrmap.sim.poses import simulate_poses

    res, size = 0.04, 301  # 12 m; the drop runs along x = 0, the top is x > 0
    x = (np.arange(size) - size // 2) * res
    heights = np.tile(np.where(x > 0, 0.5, 0.0), (size, 1)).astype(np.float32)
    origin = (-(size // 2 + 0.5) * res, -(size // 2 + 0.5) * res)
    terrain = ElevationMap.from_array(heights, res, origin)
    poses = np.array([(px, 0.0, math.pi) for px in np.arange(5.0, 1.9, -0.5)])
    seen = scan_terrain(terrain, poses, lidar_preset("vlp16"), rng=np.random.default_rng(0))
    rows = np.arange(size // 2 - 25, size // 2 + 26)
    below = seen.elevation.heights[rows][:, size // 2 - 40 : size // 2 - 4]
    assert np.isnan(below).mean() > 0.8  # a shadow: the ground below the edge is barely seen
    trav = mapper(seen.elevation).trav[4]  # heading west: off the drop
    sim_cfg = SimConfig()

    def simulated(col: int) -> list[int]:
        cells = [(float(x[col]), float(y), 180.0) for y in (-0.4, 0.0, 0.4)]
        return [lab for _, lab in simulate_poses(terrain, cells, sim_cfg, LabelThresholds())]

    for col, label in ((size // 2 + 2, 1), (size // 2 - 10, 0), (size // 2 - 12, 0)):
        assert simulated(col) == [label] * 3, x[col]
        p = trav[rows, col]
        if label:
            assert np.isfinite(p).mean() > 0.9 and (p[np.isfinite(p)] > 0.5).all(), p
        else:
            assert not (p >= 0.5).any(), (x[col], p)
    for col in (size // 2 - 5, size // 2 - 6, size // 2 - 7):  # the borderline
        got = simulated(col)
        assert len(set(got)) == 1, (x[col], got)  # the same all along the edge
        if got[0] == 0:
            assert not (trav[rows, col] >= 0.5).any(), (x[col], trav[rows, col])


@pytest.mark.slow
def test_the_behaviour_command_reproduces_the_committed_behaviour_table(tmp_path):
    """``mtrmap behaviour`` on the shipped student gives the committed table's simulated labels
    and the student's count (docs/bench/behaviour_v05.json, MuJoCo 4.1.0)."""
    import json
    from pathlib import Path

    from mtrmap.cli import main

    out = tmp_path / "behaviour.json"
    assert main(["behaviour", "--json", str(out)]) == 0
    got = json.loads(out.read_text())
    bench = Path(__file__).resolve().parents[1] / "docs" / "bench" / "behaviour_v05.json"
    want = json.loads(bench.read_text())
    assert [r["sim"] for r in got["rows"]] == [r["sim"] for r in want["rows"]]
    assert got["right"]["student"] == want["right"]["student"]
