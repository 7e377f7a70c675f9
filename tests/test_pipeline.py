"""The tiny preset end to end: every stage, the report, and an interrupted run that resumes to
the same final model as an uninterrupted one."""

import json

import pytest
import torch

from mtrmap.models.registry import load_model
from mtrmap.workflows.pipeline import pipeline_config, run_pipeline


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    out = tmp_path_factory.mktemp("pipe") / "run"
    run_pipeline(out, pipeline_config("tiny"), workers=2)
    return out


def test_tiny_pipeline_writes_report_models_and_figures(finished):
    report = json.loads((finished / "report.json").read_text())
    for split in ("val", "test"):
        assert {"teacher", "student", "geometric"} <= set(report[split])
        for name in ("teacher", "student", "geometric"):
            assert 0 <= report[split][name]["balanced_accuracy"] <= 1
    assert set(report["bench"]["student_fps"]) == {"10", "15", "20"}
    assert (finished / "report.md").read_text().count("|") > 20
    assert (finished / "figures" / "showcase_mtrmap.png").stat().st_size > 20_000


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
