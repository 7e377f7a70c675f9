"""The tiny preset end to end: every stage, the report, and an interrupted run that resumes to
the same final model as an uninterrupted one."""

import json

import pytest
import torch

from mtrmap.evaluation.bench import format_bench
from mtrmap.evaluation.evaluate import evaluate
from mtrmap.models.registry import load_model
from mtrmap.workflows.pipeline import pipeline_config, run_pipeline


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    out = tmp_path_factory.mktemp("pipe") / "run"
    run_pipeline(out, pipeline_config("tiny"), workers=2)
    return out


MODELS = ("teacher", "student", "geometric")


def test_tiny_pipeline_writes_report_models_and_figures(finished):
    report = json.loads((finished / "report.json").read_text())
    for split in ("val", "test"):
        assert set(MODELS) <= set(report[split])
        saved = json.loads((finished / f"eval_{split}.json").read_text())
        assert json.dumps(report[split], sort_keys=True) == json.dumps(saved, sort_keys=True)
        # the tiny teacher and the fitted baseline clearly beat any constant answer (0.5); the
        # tiny student trains 6 steps and is not held to it (distillation: test_training.py)
        for name in ("teacher", "geometric"):
            assert report[split][name]["balanced_accuracy"] > 0.7, (split, name)
    again = evaluate(finished / "student" / "best", finished / "data", "test")
    for name in MODELS:  # the report's figures are those of the models in the run folder
        for key in ("n_samples", "accuracy", "balanced_accuracy"):
            assert again[name][key] == pytest.approx(report["test"][name][key]), (name, key)
    assert set(report["bench"]["student_fps"]) == {"10", "15", "20"}
    markdown = (finished / "report.md").read_text()
    rows = {cells[0]: cells for cells in _table_rows(markdown)}
    for name in MODELS:  # accuracy table: val / test, %, from report.json
        val, test = report["val"][name], report["test"][name]
        for key in ("accuracy", "balanced_accuracy"):
            assert f"{100 * val[key]:.2f} / {100 * test[key]:.2f}" in rows[name], (name, key)
    assert format_bench(report["bench"]) in markdown
    assert (finished / "figures" / "showcase_mtrmap.png").stat().st_size > 20_000


def _table_rows(markdown: str) -> list[list[str]]:
    """The cells of every Markdown table row."""
    return [
        [cell.strip() for cell in line.strip().strip("|").split("|")]
        for line in markdown.splitlines()
        if line.startswith("|")
    ]


def test_interrupted_pipeline_resumes_to_the_same_model(finished, tmp_path):
    from mtrmap.train import loop

    out = tmp_path / "run"
    original = loop.Trainer._train_step

    def die_in_distillation(self, indices):
        if self.meta.get("kind") == "student" and self.step == 5:
            raise KeyboardInterrupt
        return original(self, indices)

    loop.Trainer._train_step = die_in_distillation
    try:
        with pytest.raises(KeyboardInterrupt):
            run_pipeline(out, pipeline_config("tiny"), workers=2)
    finally:
        loop.Trainer._train_step = original
    assert (out / "teacher" / "best").exists() and not (out / "report.json").exists()
    run_pipeline(out, pipeline_config("tiny"), workers=2)
    a, b = load_model(finished / "student" / "last"), load_model(out / "student" / "last")
    for (name, p), (_, q) in zip(a.state_dict().items(), b.state_dict().items(), strict=True):
        torch.testing.assert_close(p, q, atol=0, rtol=0, msg=name)


def test_pipeline_refuses_another_config_in_the_same_folder(finished):
    from mtrmap.errors import MtrmapError

    with pytest.raises(MtrmapError, match="another pipeline config"):
        run_pipeline(finished, pipeline_config("tiny", seed=5))


def test_a_stage_trained_with_another_thread_count_counts_as_finished(finished):
    """Threads are how a run was executed, not its recipe (`--threads 2` against the preset's
    0); any other change of the training config still refuses the folder."""
    from dataclasses import replace

    from mtrmap.errors import MtrmapError
    from mtrmap.workflows.pipeline import _finished

    teacher = pipeline_config("tiny").teacher
    run = finished / "teacher"
    assert _finished(run, replace(teacher, train=replace(teacher.train, threads=2)))
    with pytest.raises(MtrmapError, match="another config"):
        _finished(run, replace(teacher, train=replace(teacher.train, lr=0.5)))
