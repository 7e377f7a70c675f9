"""mtrmap evaluate on any dataset: thresholds that ship with the model, the map's unknown
policy with coverage and one common sample set, calibration, and clear errors."""

import json
import shutil

import numpy as np
import pytest

from conftest import write_clean_student
from mtrmap.cli import main
from mtrmap.config import save_config
from mtrmap.data.dataset import MANIFEST, Dataset, save_dataset_tile, sha256_file
from mtrmap.errors import MtrmapError
from mtrmap.evaluation.baseline import BASELINE_KEY, attach_baseline, fit_baseline
from mtrmap.evaluation.evaluate import evaluate, format_table, load_split, student_outputs
from mtrmap.models.multitcnn import RECEPTIVE_FIELD
from mtrmap.pretrained import pretrained_student, pretrained_teacher
from mtrmap.sim.batch import SimulateConfig, simulate_dataset
from mtrmap.sim.sampling import PlanConfig
from mtrmap.terrain.batch import write_tiles
from mtrmap.terrain.tile import TileConfig
from mtrmap.train.metrics import THRESHOLD_GRID, balanced_threshold, binary_metrics, calibration
from mtrmap.train.teacher import manifest_sha256
from mtrmap.workflows.pipeline import pipeline_config
from mtrmap.workflows.release import ship

HOLE_OFFSET_CELLS = 15  # east of a sample cell: inside the student's 45-cell field


pytestmark = pytest.mark.usefixtures("cache_dir")  # a user cache of its own per test


@pytest.fixture(scope="module")
def tiles(tmp_path_factory):
    out = tmp_path_factory.mktemp("eval_tiles")
    write_tiles(out, TileConfig(size_m=5.0), 2, seed=3, workers=1)
    return out


def simulate(tiles, out, split, samples=96):
    plan = PlanConfig(samples=samples, shard_size=48, edge_margin_m=1.2, force_split=split)
    return simulate_dataset(tiles, out, SimulateConfig(plan=plan), workers=1)


@pytest.fixture(scope="module")
def test_only(tiles, tmp_path_factory):
    """A dataset with nothing but a test split (``mtrmap simulate --split test``)."""
    return simulate(tiles, tmp_path_factory.mktemp("test_only") / "data", "test")


@pytest.fixture(scope="module")
def train_only(tiles, tmp_path_factory):
    return simulate(tiles, tmp_path_factory.mktemp("train_only") / "data", "train", 64)


@pytest.fixture(scope="module")
def holed(test_only, tmp_path_factory):
    """The test-only dataset with a 3 x 3 hole of unknown cells 15 cells east of every other
    sample cell; returns (dataset, {tile: (H, W) bool unknown})."""
    root = tmp_path_factory.mktemp("holed") / "data"
    shutil.copytree(test_only, root)
    ds, holes = Dataset(root), {}
    s = ds.samples("test")
    manifest = json.loads((root / MANIFEST).read_text())
    for entry in manifest["tiles"]:
        t = entry["index"]
        emap, kind_map, kinds = ds.tile(t)
        heights = emap.heights.copy()
        sel = s["tile_index"] == t
        cells = sorted(set(zip(s["row"][sel].tolist(), s["col"][sel].tolist(), strict=True)))
        for row, col in cells[::2]:
            c = col + HOLE_OFFSET_CELLS
            heights[row - 1 : row + 2, c - 1 : c + 2] = np.nan
        holes[t] = np.isnan(heights)
        path = root / "tiles" / entry["file"]
        save_dataset_tile(path, emap.replace(heights=heights), kind_map, kinds)
        entry["sha256"] = sha256_file(path)
    (root / MANIFEST).write_text(json.dumps(manifest, indent=2))
    Dataset(root).verify()
    return root, holes


@pytest.fixture
def shipped_copy(tmp_path):
    """The shipped student and teacher side by side, as in the package's pretrained/."""
    for name, src in (("student", pretrained_student()), ("teacher", pretrained_teacher())):
        shutil.copytree(src, tmp_path / "models" / name)
        meta_path = tmp_path / "models" / name / "checkpoint.json"
        meta = json.loads(meta_path.read_text())
        meta.pop(BASELINE_KEY, None)
        meta_path.write_text(json.dumps(meta, indent=2))
    return tmp_path / "models" / "student", tmp_path / "models" / "teacher"


@pytest.fixture
def clean_copy(shipped_copy):
    """A clean-map student (the strict receptive-field rule) of the shipped architecture with
    seeded random weights, beside the shipped teacher."""
    student, teacher = shipped_copy
    folder = student.parent.parent / "clean"
    shutil.copytree(teacher, folder / "teacher")
    write_clean_student(folder / "student", student)
    return folder / "student", folder / "teacher"


def pretend_trained_on(checkpoint, data):
    """Mark a copied checkpoint as trained on ``data`` (so a baseline may be fitted there)."""
    path = checkpoint / "checkpoint.json"
    meta = json.loads(path.read_text())
    path.write_text(json.dumps({**meta, "dataset_sha256": manifest_sha256(data)}, indent=2))


def test_test_only_dataset_is_scored_with_the_thresholds_in_the_checkpoint(
    test_only, train_only, shipped_copy
):
    student, _ = shipped_copy
    pretend_trained_on(student, train_only)
    entry = attach_baseline(student, train_only)
    assert entry["fitted_on"] == manifest_sha256(train_only) and entry["samples"] > 0
    results = evaluate(student, test_only, "test")
    assert results["geometric"]["thresholds"] == entry["thresholds"]
    assert "shipped with the student" in results["geometric_source"]
    assert results["samples_total"] == Dataset(test_only).manifest["counts"]["test"]["samples"]
    assert {"teacher", "student", "geometric"} <= set(results)
    assert "coverage" in format_table(results)


def test_the_teachers_thresholds_when_the_student_has_none(test_only, train_only, shipped_copy):
    student, teacher = shipped_copy
    with pytest.raises(MtrmapError, match="trained on dataset"):
        attach_baseline(teacher, train_only)  # not the teacher's own training data
    pretend_trained_on(teacher, train_only)
    entry = attach_baseline(teacher, train_only)
    results = evaluate(student, test_only, "test")
    assert "shipped with the teacher" in results["geometric_source"]
    assert results["geometric"]["thresholds"] == entry["thresholds"]


def test_without_thresholds_anywhere_it_says_to_pass_baseline_fit(test_only, shipped_copy):
    results = evaluate(shipped_copy[0], test_only, "test")
    assert "geometric" not in results and "student" in results
    assert "--baseline-fit" in results["geometric_source"]
    assert "--baseline-fit" in format_table(results)


def test_unknown_cells_give_coverage_below_one_and_one_common_sample_set(
    holed, train_only, clean_copy
):
    data, _ = holed
    student = clean_copy[0]
    pretend_trained_on(student, train_only)
    attach_baseline(student, train_only)
    results = evaluate(student, data, "test")
    cov = {name: results[name]["coverage"] for name in ("teacher", "student", "geometric")}
    assert 0 < cov["student"] < 1
    # a hole east of a cell is in the student's field for every heading, but in the teacher's
    # patch (behind the robot) only for headings that point away from it
    assert cov["teacher"] > cov["student"]
    assert cov["geometric"] == cov["teacher"]  # the same patch
    assert results["samples_scored"] < results["samples_total"]
    for name in ("teacher", "student", "geometric"):
        assert results[name]["n_samples"] == results["samples_scored"]
    assert f"{100 * cov['student']:.1f}%" in format_table(results)


def test_the_shipped_student_is_unknown_exactly_where_its_footprint_is_less_than_half_seen(
    holed, shipped_copy
):
    from mtrmap.data.observed import observed_fraction

    data, holes = holed
    samples = load_split(Dataset(data), "test")
    prob, _ = student_outputs(shipped_copy[0], samples, "cpu", "fp32")
    cols = samples.cols
    seen = np.zeros(len(prob), bool)
    for t in np.unique(cols["tile_index"]):
        sel = cols["tile_index"] == t
        obs = observed_fraction(~holes[int(t)], 0.04, 0.82, 0.69)  # off the tile: unseen
        seen[sel] = (
            obs[cols["direction"][sel].astype(int), cols["row"][sel], cols["col"][sel]] >= 0.5
        )
    np.testing.assert_array_equal(np.isfinite(prob), seen)


def test_the_student_is_unknown_exactly_where_its_field_touches_a_hole(holed, clean_copy):
    data, holes = holed
    samples = load_split(Dataset(data), "test")
    prob, _ = student_outputs(clean_copy[0], samples, "cpu", "fp32")
    half = RECEPTIVE_FIELD // 2
    cols = samples.cols
    touches = np.array(
        [
            holes[t][r - half : r + half + 1, c - half : c + half + 1].any()
            for t, r, c in zip(cols["tile_index"], cols["row"], cols["col"], strict=True)
        ]
    )
    assert touches.any() and not touches.all()
    np.testing.assert_array_equal(np.isnan(prob), touches)


def test_filling_holes_as_mtrmap_map_does_restores_coverage(holed, clean_copy):
    data, _ = holed
    results = evaluate(clean_copy[0], data, "test", fill_holes_cells=9)
    assert results["student"]["coverage"] == 1.0
    assert results["samples_scored"] == results["samples_total"]


def test_calibration_error_of_known_cases():
    p = np.repeat(np.arange(10) / 10 + 0.05, 100)  # bin centres, 100 samples each
    truth = np.concatenate([np.arange(100) < round(100 * q) for q in np.unique(p)])
    perfect = calibration(truth, p)
    assert perfect["ece"] == pytest.approx(0, abs=1e-12)
    assert [b["count"] for b in perfect["bins"]] == [100] * 10
    constant = calibration(np.arange(1000) % 2 == 0, np.full(1000, 0.9))
    assert constant["ece"] == pytest.approx(0.4)
    assert constant["bins"][9]["count"] == 1000 and constant["bins"][9]["observed"] == 0.5
    assert constant["bins"][0]["mean_p"] is None
    assert calibration(np.array([True]), np.array([1.0]))["bins"][9]["count"] == 1


def test_the_balanced_operating_point_is_the_best_grid_threshold():
    """Against every grid value: no threshold has a higher balanced accuracy, ties go to the
    lowest; a model whose P is the label shifted by 0.2 is split exactly; NaN P is left out."""
    rng = np.random.default_rng(3)
    truth = rng.random(4000) < 0.7
    p = np.clip(0.55 * truth + 0.45 * rng.random(4000), 0, 1)  # traversable: P in [0.55, 1]
    tau = balanced_threshold(truth, p)
    best = max(binary_metrics(truth, p >= t)["balanced_accuracy"] for t in THRESHOLD_GRID)
    assert binary_metrics(truth, p >= tau)["balanced_accuracy"] == best
    earlier = [t for t in THRESHOLD_GRID if t < tau]
    assert all(binary_metrics(truth, p >= t)["balanced_accuracy"] < best for t in earlier)
    # every threshold above the highest non-traversable P (< 0.45) separates the classes
    assert tau == min(t for t in THRESHOLD_GRID if t > p[~truth].max())
    shifted = np.where(truth, 0.8, 0.6)
    assert balanced_threshold(truth, shifted) == pytest.approx(0.61)
    with_nan = np.concatenate([shifted, [np.nan, np.nan]])
    assert balanced_threshold(np.concatenate([truth, [True, False]]), with_nan) == 0.61
    with pytest.raises(ValueError, match="both classes"):
        balanced_threshold(np.ones(10, bool), np.full(10, 0.9))


def test_evaluate_reports_calibration_and_draws_the_reliability_diagram(
    test_only, shipped_copy, tmp_path
):
    plot = tmp_path / "reliability.png"
    results = evaluate(shipped_copy[0], test_only, "test", plot=plot)
    for name in ("teacher", "student"):
        cal = results[name]["calibration"]
        n = results["samples_scored"]
        assert sum(b["count"] for b in cal["bins"]) == n
        # the ECE is the count-weighted gap of the bins it reports
        gaps = sum(
            b["count"] / n * abs(b["observed"] - b["mean_p"]) for b in cal["bins"] if b["count"]
        )
        assert cal["ece"] == pytest.approx(gaps, abs=1e-9)
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_baseline_fit_on_a_dataset_without_a_train_split_is_a_clear_error(
    test_only, shipped_copy, capsys
):
    with pytest.raises(MtrmapError, match="no training samples .*test \\(96 samples\\)"):
        evaluate(shipped_copy[0], test_only, "test", baseline_fit=test_only)
    code = main(
        [
            "evaluate",
            "--model",
            str(shipped_copy[0]),
            "--data",
            str(test_only),
            "--baseline-fit",
            str(test_only),
        ]
    )
    assert code != 0
    assert "train split" in capsys.readouterr().err


def test_a_split_the_dataset_lacks_is_a_clear_error_naming_its_splits(test_only, shipped_copy):
    with pytest.raises(MtrmapError, match="no samples in split 'val'.*its splits: test"):
        evaluate(shipped_copy[0], test_only, "val")


def test_refit_is_cached_by_its_inputs_outside_the_dataset(train_only, cache_dir):
    before = sorted(p.relative_to(train_only) for p in train_only.rglob("*"))
    first = fit_baseline(train_only)
    assert fit_baseline(train_only) == first
    fit_baseline(train_only, patch_cells=21)  # another input, another cache entry
    assert len(list((cache_dir / "geometric_baseline").glob("*.json"))) == 2
    assert sorted(p.relative_to(train_only) for p in train_only.rglob("*")) == before
    Dataset(train_only).verify()


def test_refit_on_the_command_line_uses_the_given_data(test_only, train_only, shipped_copy, capsys):
    code = main(
        [
            "evaluate",
            "--model",
            str(shipped_copy[0]),
            "--data",
            str(test_only),
            "--baseline-fit",
            str(train_only),
        ]
    )
    out = capsys.readouterr().out
    assert code == 0, out
    assert f"refitted on the train split of {train_only}" in out and "coverage" in out


def test_evaluate_default_model_on_a_test_only_dataset(test_only, capsys):
    assert (
        main(["evaluate", "--model", "default", "--data", str(test_only), "--split", "test"]) == 0
    )
    out = capsys.readouterr().out
    assert "coverage" in out and "teacher" in out and "student" in out


def test_ship_adds_the_baseline_a_run_lacks_and_prints_it_in_the_model_card(
    train_only, shipped_copy, tmp_path
):
    run = tmp_path / "run"
    shutil.copytree(train_only, run / "data")
    for checkpoint in shipped_copy:  # trained before checkpoints carried the baseline
        pretend_trained_on(checkpoint, run / "data")
        shutil.copytree(checkpoint, run / checkpoint.name / "best")
    report = json.loads((pretrained_student().parent / "report.json").read_text())
    report["bench"].setdefault("machine_line", "a test machine")
    (run / "report.json").write_text(json.dumps(report))
    save_config(pipeline_config("tiny"), run / "pipeline.yaml")
    target = ship(run, tmp_path / "shipped")
    entries = [
        json.loads((target / name / "checkpoint.json").read_text())[BASELINE_KEY]
        for name in ("teacher", "student")
    ]
    assert entries[0] == entries[1] and entries[0]["fitted_on"] == manifest_sha256(run / "data")
    card = (target / "MODEL_CARD.md").read_text()
    step_cm = 100 * entries[0]["thresholds"]["step_max_m"]
    assert "## Geometric baseline" in card and f"| {step_cm:.1f} cm |" in card
    assert BASELINE_KEY not in json.loads(
        (run / "student" / "best" / "checkpoint.json").read_text()
    )
