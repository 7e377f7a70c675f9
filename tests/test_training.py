"""Training: losses fall, resume is exact, foreign or corrupt checkpoints are refused."""

import json
import math

import numpy as np
import pytest
import torch

from mtrmap.checkpoint import load_weights
from mtrmap.errors import MtrmapError
from mtrmap.models.registry import load_model
from mtrmap.models.unitrat import UniTraT, UniTraTConfig
from mtrmap.sim.batch import SimulateConfig, simulate_dataset
from mtrmap.sim.plan import PlanConfig
from mtrmap.terrain.batch import write_tiles
from mtrmap.terrain.tile import TileConfig
from mtrmap.train.distill import StudentConfig, distill
from mtrmap.train.loop import TrainConfig, cosine_schedule
from mtrmap.train.teacher import TeacherConfig, train_teacher

TINY_TEACHER = UniTraTConfig(token_patch=5, embed_dim=32, mlp_dim=64, depth=1, heads=2)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("train")
    write_tiles(root / "tiles", TileConfig(size_m=6.0), 4, seed=11, workers=1)
    cfg = SimulateConfig(plan=PlanConfig(samples=480, shard_size=60))
    return simulate_dataset(root / "tiles", root / "data", cfg, workers=2)


def teacher_cfg(epochs=2, **train):
    return TeacherConfig(
        model=TINY_TEACHER,
        train=TrainConfig(epochs=epochs, batch_size=32, lr=2e-3, lr_min=1e-4, **train),
    )


def test_cosine_schedule_gives_the_closed_form_rates():
    """The former hand-written schedule, lr_min + (lr - lr_min) (1 + cos(pi s / S)) / 2, at
    every step s <= S: lr at the start, lr_min at the end."""
    cfg = TrainConfig(lr=5e-4, lr_min=5e-6)
    opt = torch.optim.Adam([torch.nn.Parameter(torch.zeros(1))], lr=cfg.lr)
    total = 37
    sched = cosine_schedule(opt, cfg, total)
    for s in range(total + 1):
        expect = cfg.lr_min + (cfg.lr - cfg.lr_min) * 0.5 * (1 + math.cos(math.pi * s / total))
        assert sched.get_last_lr()[0] == pytest.approx(expect, rel=1e-9, abs=1e-15), s
        opt.step()
        sched.step()


def test_unitrat_shapes_for_both_tokenisations():
    x = torch.randn(3, 27, 27) * 0.05
    assert UniTraT(UniTraTConfig(token_patch=1, depth=1)).forward(x).shape == (3, 2)
    model = UniTraT(UniTraTConfig(token_patch=5))
    assert model.cfg.tokens == 25 and model(x).shape == (3, 2)
    with pytest.raises(MtrmapError, match="token_patch"):
        UniTraTConfig(token_patch=4)


def test_teacher_loss_falls_on_a_tiny_real_dataset(dataset, tmp_path):
    train_teacher(dataset, tmp_path / "t", teacher_cfg(epochs=4))
    rows = [json.loads(json.dumps(r)) for r in _csv(tmp_path / "t" / "log.csv")]
    losses = np.array([float(r["loss"]) for r in rows])
    first, last = losses[: len(losses) // 4].mean(), losses[-len(losses) // 4 :].mean()
    assert last < first - 0.05, (first, last)
    assert (tmp_path / "t" / "best" / "model.safetensors").is_file()


def test_resume_after_a_kill_gives_the_uninterrupted_weights(dataset, tmp_path):
    full = tmp_path / "full"
    train_teacher(dataset, full, teacher_cfg(epochs=2))
    cut = tmp_path / "cut"
    # a run killed just after its mid-epoch checkpoint at step 3, then restarted
    _train_until(dataset, cut, teacher_cfg(epochs=2, checkpoint_every_steps=3), stop_step=3)
    train_teacher(dataset, cut, teacher_cfg(epochs=2, checkpoint_every_steps=3))
    a, b = load_model(full / "last"), load_model(cut / "last")
    for (name, p), (_, q) in zip(a.state_dict().items(), b.state_dict().items(), strict=True):
        torch.testing.assert_close(p, q, atol=0, rtol=0, msg=name)


def test_checkpoint_from_another_config_or_corrupt_file_is_refused(dataset, tmp_path):
    run = tmp_path / "r"
    train_teacher(dataset, run, teacher_cfg(epochs=1))
    with pytest.raises(MtrmapError, match="another"):
        train_teacher(dataset, run, teacher_cfg(epochs=3))
    other = UniTraT(UniTraTConfig(token_patch=5, embed_dim=64))
    with pytest.raises(MtrmapError, match="another model configuration"):
        load_weights(run / "best", other)
    (run / "best" / "model.safetensors").write_bytes(b"garbage")
    with pytest.raises(MtrmapError, match="corrupt"):
        load_model(run / "best")


def test_distillation_loss_falls_and_student_scores(dataset, tmp_path):
    train_teacher(dataset, tmp_path / "t", teacher_cfg(epochs=3))
    cfg = StudentConfig(
        train=TrainConfig(epochs=4, batch_size=32, lr=2e-3, lr_min=1e-4), crops_per_tile=20
    )
    distill(dataset, tmp_path / "t" / "best", tmp_path / "s", cfg)
    losses = np.array([float(r["loss"]) for r in _csv(tmp_path / "s" / "log.csv")])
    assert losses[-len(losses) // 4 :].mean() < losses[: len(losses) // 4].mean()
    assert len(list((tmp_path / "s" / "soft_labels").glob("chunk_*.npy"))) >= 1
    from mtrmap.workflows.evaluate import evaluate

    results = evaluate(
        tmp_path / "s" / "best",
        dataset,
        "test",
        teacher=tmp_path / "t" / "best",
        baseline_fit=dataset,
    )
    assert {"teacher", "student", "geometric"} <= set(results)
    assert results["student"]["n_samples"] == results["geometric"]["n_samples"] > 0
    assert 0 <= results["student"]["balanced_accuracy"] <= 1


def _csv(path):
    import csv

    with open(path) as f:
        return list(csv.DictReader(f))


def _train_until(dataset, out, cfg, stop_step):
    """Run the trainer but stop (like a kill) right after the checkpoint at ``stop_step``."""
    from mtrmap.train import loop

    original = loop.Trainer._train_step

    def step_then_maybe_die(self, indices):
        result = original(self, indices)
        if self.step == stop_step + 1:
            raise KeyboardInterrupt
        return result

    loop.Trainer._train_step = step_then_maybe_die
    try:
        with pytest.raises(KeyboardInterrupt):
            train_teacher(dataset, out, cfg)
    finally:
        loop.Trainer._train_step = original


@pytest.mark.slow
def test_torchrun_ddp_on_two_cpu_processes(dataset, tmp_path):
    import subprocess
    import sys

    out = tmp_path / "ddp"
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--standalone",
        "--nproc_per_node",
        "2",
        "-m",
        "mtrmap",
        "train-teacher",
        "--data",
        str(dataset),
        "--out",
        str(out),
        "--preset",
        "tiny",
        "--threads",
        "1",
    ]
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-2000:]
    assert (out / "best" / "model.safetensors").is_file()
