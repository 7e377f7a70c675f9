"""Training: losses fall, resume is exact, foreign or corrupt checkpoints are refused."""

import json
import math
import warnings
from dataclasses import replace

import numpy as np
import pytest
import torch

from mtrmap.data import Dataset
from mtrmap.data.patches import near_kinds, split_patches, uni_patch_reach_m
from mtrmap.errors import MtrmapError
from mtrmap.evaluation.baseline import fit_baseline
from mtrmap.mapping.mtrmapper import MTrMapper
from mtrmap.models.checkpoint import load_weights, read_meta
from mtrmap.models.registry import load_model
from mtrmap.models.unitrat import UniTraT, UniTraTConfig, predict_traversable
from mtrmap.robot import RobotSpec
from mtrmap.sim.batch import SimulateConfig, simulate_dataset
from mtrmap.sim.sampling import PlanConfig
from mtrmap.terrain.batch import write_tiles
from mtrmap.terrain.generators import KINDS  # v0.1's mix: the losses below are tuned on it
from mtrmap.terrain.tile import TileConfig
from mtrmap.train.distill import StudentConfig, distill
from mtrmap.train.loop import TrainConfig, cosine_schedule
from mtrmap.train.metrics import binary_metrics
from mtrmap.train.teacher import TeacherConfig, TeacherTask, train_teacher

TINY_TEACHER = UniTraTConfig(token_patch=5, embed_dim=32, mlp_dim=64, depth=1, heads=2)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("train")
    write_tiles(root / "tiles", TileConfig(size_m=6.0, kinds=KINDS), 4, seed=11, workers=1)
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


def test_auto_precision_is_bf16_only_where_the_cpu_computes_it(monkeypatch):
    """auto follows the CPU; bf16 asked for where it is emulated still runs, with a warning
    that names the fix; an unknown precision names the choices."""
    from mtrmap.train import loop

    cpu = torch.device("cpu")
    for native in (False, True):
        monkeypatch.setattr(loop, "native_bf16", lambda native=native: native)
        assert loop.autocast_bf16("auto", cpu) is native
        assert loop.autocast_bf16("fp32", cpu) is False
    monkeypatch.setattr(loop, "native_bf16", lambda: False)
    with pytest.warns(UserWarning, match="emulated.*use precision auto or fp32"):
        assert loop.autocast_bf16("bf16", cpu) is True
    monkeypatch.setattr(loop, "native_bf16", lambda: True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert loop.autocast_bf16("bf16", cpu) is True
    with pytest.raises(MtrmapError, match="fp32, bf16, auto"):
        TrainConfig(precision="fp16")


def test_same_recipe_ignores_how_a_run_ran_and_fields_it_predates():
    from mtrmap.config import to_dict
    from mtrmap.train.loop import same_recipe

    preset = TrainConfig(epochs=30, precision="auto")
    ran = to_dict(replace(preset, precision="bf16", threads=2))
    del ran["ema_decay"]  # a run from before the field
    assert same_recipe(ran, preset)
    assert not same_recipe(to_dict(replace(preset, epochs=29)), preset)
    assert not same_recipe(to_dict(TrainConfig(precision="fp32")), TrainConfig(precision="bf16"))
    assert not same_recipe(None, preset)


def test_trainer_under_auto_records_the_precision_it_ran(dataset, tmp_path, monkeypatch):
    from mtrmap.train import loop

    monkeypatch.setattr(loop, "native_bf16", lambda: True)
    train_teacher(dataset, tmp_path / "t", teacher_cfg(epochs=1, precision="auto"))
    assert read_meta(tmp_path / "t" / "last")["precision_used"] == "bf16"
    # the same run resumed on a CPU without native bf16 goes on in fp32, and says so
    cfg = teacher_cfg(epochs=2, precision="auto", checkpoint_every_steps=3)
    _train_until(dataset, tmp_path / "cut", cfg, stop_step=3)
    monkeypatch.setattr(loop, "native_bf16", lambda: False)
    with pytest.warns(UserWarning, match="bf16 so far and this device continues in fp32"):
        train_teacher(dataset, tmp_path / "cut", cfg)
    assert read_meta(tmp_path / "cut" / "last")["precision_used"] == "fp32"


def test_unitrat_shapes_for_both_tokenisations():
    x = torch.randn(3, 27, 27) * 0.05
    assert UniTraT(UniTraTConfig(token_patch=1, depth=1)).forward(x).shape == (3, 2)
    model = UniTraT(UniTraTConfig(token_patch=5))
    assert model.cfg.tokens == 25 and model(x).shape == (3, 2)
    with pytest.raises(MtrmapError, match="token_patch"):
        UniTraTConfig(token_patch=4)


def test_unitrat_height_channel_is_relative_and_clipped():
    cfg = UniTraTConfig(token_patch=5, height_channel=True, height_scale_m=0.25, height_clip_m=1.0)
    model = UniTraT(cfg).eval()
    assert model.project.in_features == 9 * 25
    x = torch.zeros(2, 27, 27)
    x[0, 1:-1, 20:] = 0.5  # a 0.5 m step: 6 of the inner 25 columns up
    x[1, 1:-1, 20:] = 5.0  # a 5 m wall: clipped at 1 m from the mean
    rel = model.relative_height(x)
    assert rel.shape == (2, 1, 25, 25)
    mean0 = 0.5 * 6 / 25  # columns 20..25 of the inner patch (inner cols 19..24) are up
    assert rel[0, 0, 0, 0].item() == pytest.approx(-mean0 / 0.25, abs=1e-5)
    assert rel[0, 0, 0, 24].item() == pytest.approx((0.5 - mean0) / 0.25, abs=1e-5)
    assert rel[1].max().item() == pytest.approx(1.0 / 0.25)
    # invariant to the absolute height, like the gradient encoding
    with torch.no_grad():
        assert torch.allclose(model(x), model(x + 1.7), atol=1e-5)
    with pytest.raises(MtrmapError, match="height_scale_m"):
        UniTraTConfig(height_channel=True, height_scale_m=0.0)


@pytest.fixture(scope="module")
def teacher(dataset, tmp_path_factory):
    """A tiny teacher trained for 10 epochs (80 steps): the loss test's, and the one the
    distillation test distils."""
    run = tmp_path_factory.mktemp("teacher") / "t"
    train_teacher(dataset, run, teacher_cfg(epochs=10))
    return run


def test_teacher_loss_falls_on_a_tiny_real_dataset(dataset, teacher):
    first, last = first_and_last_quarter_loss(teacher / "log.csv")
    labels = Dataset(dataset).samples("train")["label"]
    share = (labels[labels >= 0] == 1).mean()
    constant = -(share * np.log(share) + (1 - share) * np.log(1 - share))  # best constant's loss
    assert last < 0.8 * first and last < 0.9 * constant, (first, last, constant)
    truth, prob = held_out(teacher / "best", dataset)
    assert auc(truth, prob) > 0.8  # any constant answer: 0.5
    m = binary_metrics(truth, prob >= 0.5)
    assert m["balanced_accuracy"] > 0.7
    (_, _), (false_go, true_no) = m["confusion"]
    assert m["false_traversable_rate"] == pytest.approx(false_go / (false_go + true_no))


def test_resume_after_a_kill_gives_the_uninterrupted_weights(dataset, tmp_path):
    """Also from a checkpoint written before TrainConfig had ema_decay (its field defaults),
    and without EMA nothing of it is written."""
    full = tmp_path / "full"
    train_teacher(dataset, full, teacher_cfg(epochs=2))
    assert not (full / "ema").exists()
    assert not any(k.startswith("raw_") for k in _csv(full / "metrics.csv")[0])
    cut = tmp_path / "cut"
    # a run killed just after its mid-epoch checkpoint at step 3, then restarted
    _train_until(dataset, cut, teacher_cfg(epochs=2, checkpoint_every_steps=3), stop_step=3)
    meta_path = cut / "last" / "checkpoint.json"
    meta = json.loads(meta_path.read_text())
    del meta["train"]["ema_decay"]
    meta_path.write_text(json.dumps(meta))
    train_teacher(dataset, cut, teacher_cfg(epochs=2, checkpoint_every_steps=3))
    a, b = load_model(full / "last"), load_model(cut / "last")
    for (name, p), (_, q) in zip(a.state_dict().items(), b.state_dict().items(), strict=True):
        torch.testing.assert_close(p, q, atol=0, rtol=0, msg=name)


def test_ema_is_the_moving_average_of_the_raw_weights_and_resumes_exactly(dataset, tmp_path):
    """ema/ = e_t with e_1 = w_1, e_t = d e_(t-1) + (1 - d) w_t over the raw weights w_t after
    every optimiser step; a run killed mid-epoch and resumed ends with the same average; best/
    holds the average of its epoch and metrics.csv logs the raw weights' scores beside it."""
    from mtrmap.train import loop

    decay, trail = 0.8, []
    original = loop.Trainer._train_step

    def step_and_record(self, indices):
        result = original(self, indices)
        trail.append({k: v.detach().clone() for k, v in self.model.state_dict().items()})
        return result

    full = tmp_path / "full"
    loop.Trainer._train_step = step_and_record
    try:
        train_teacher(dataset, full, teacher_cfg(epochs=2, ema_decay=decay))
    finally:
        loop.Trainer._train_step = original
    averages = [dict(trail[0])]
    for w in trail[1:]:
        averages.append({k: decay * averages[-1][k] + (1 - decay) * w[k] for k in w})
    expect = averages[-1]
    best_step = read_meta(full / "best")["step"]
    for name, value in load_model(full / "best").state_dict().items():
        if value.is_floating_point():  # best/ is the average at its epoch's last step
            torch.testing.assert_close(value, averages[best_step - 1][name], atol=1e-6, rtol=1e-5)
    ema = load_model(full / "ema").state_dict()
    raw = load_model(full / "last").state_dict()
    for name, value in ema.items():
        if value.is_floating_point() and name in expect:
            torch.testing.assert_close(value, expect[name], atol=1e-6, rtol=1e-5, msg=name)
    assert any(not torch.equal(ema[k], raw[k]) for k in ema)  # the average is not the last step
    assert read_meta(full / "last")["precision_used"] == "fp32"
    rows = _csv(full / "metrics.csv")
    assert {"balanced_accuracy", "raw_balanced_accuracy"} <= set(rows[0])
    best = read_meta(full / "best")["metrics"]["balanced_accuracy"]
    assert best == pytest.approx(max(float(r["balanced_accuracy"]) for r in rows), abs=1e-5)

    cut = tmp_path / "cut"
    cfg = teacher_cfg(epochs=2, ema_decay=decay, checkpoint_every_steps=3)
    _train_until(dataset, cut, cfg, stop_step=3)
    train_teacher(dataset, cut, cfg)
    resumed = load_model(cut / "ema").state_dict()
    for name, value in ema.items():
        torch.testing.assert_close(resumed[name], value, atol=0, rtol=0, msg=name)
    with pytest.raises(MtrmapError, match="another training config"):
        train_teacher(dataset, cut, teacher_cfg(epochs=2, checkpoint_every_steps=3))


def test_leave_kind_out_drops_every_sample_whose_patch_reaches_the_kind(dataset):
    """exclude_kinds: the teacher's training and validation samples, and the baseline's fit,
    leave out exactly the samples within the patch's reach of a held-out cell (checked against
    brute-force distances), and an unknown kind name is refused by name."""
    ds = Dataset(dataset)
    train = ds.samples("train")
    kind = str(max(set(train["kind"].tolist()), key=list(train["kind"]).count))
    reach = uni_patch_reach_m(TINY_TEACHER.patch_cells, ds, ds.robot())
    near = near_kinds(ds, train, (kind,), reach)
    assert near[train["kind"] == kind].all() and not near.all()
    for i in np.random.default_rng(0).choice(len(near), 200, replace=False):
        emap, kind_map, names = ds.tile(int(train["tile_index"][i]))
        rows, cols = np.nonzero(kind_map == names.index(kind))
        d = np.hypot(rows - train["row"][i], cols - train["col"][i]).min() * emap.resolution
        assert near[i] == (d <= reach), (i, d, reach)
    valid = train["label"] >= 0
    _, trav, kept = split_patches(ds, "train", 27, ds.robot(), 0, (kind,))
    assert len(trav) == int((valid & ~near).sum())
    assert not near_kinds(ds, kept, (kind,), reach).any()
    cfg = replace(teacher_cfg(), exclude_kinds=(kind,))
    assert TeacherTask(ds, cfg, ds.robot()).n_train == len(trav)
    held_out, everything = fit_baseline(dataset, exclude_kinds=(kind,)), fit_baseline(dataset)
    assert held_out["exclude_kinds"] == [kind] and "exclude_kinds" not in everything
    assert held_out["samples"] < everything["samples"]
    with pytest.raises(MtrmapError, match="teacher.exclude_kinds.*'lava'"):
        TeacherConfig(exclude_kinds=("lava",))


def test_leave_kind_out_student_crops_never_show_the_kind(dataset):
    """student.exclude_kinds: no training crop, grown by the reach of its supervised cells'
    teacher patches, holds a cell of the held-out kind (brute force over every crop), the
    corner rule matches a direct count, validation drops the samples the receptive field
    would see it from, and leaving every kind out is a clear error."""
    from mtrmap.train.distill import (
        _teacher_margin_cells,
        _val_set,
        distillation_crops,
        excluded_centres,
    )

    ds = Dataset(dataset)
    kind_map = np.random.default_rng(3).integers(0, 3, (30, 34))
    kind_map[:, :20] = 0  # a region of kind 0 only, so some crops are allowed
    bad = excluded_centres(kind_map, ("a", "b", "c"), ("b",), crop=8, margin=2)
    for r in range(30):
        for q in range(34):
            r0, q0 = r - 4, q - 4
            if r0 < 0 or q0 < 0 or r0 + 8 > 30 or q0 + 8 > 34:
                assert bad[r, q]  # no crop is centred there
                continue
            window = kind_map[max(r0 - 2, 0) : r0 + 10, max(q0 - 2, 0) : q0 + 10]
            assert bad[r, q] == (window == 1).any(), (r, q)
    assert not bad.all()
    train = ds.samples("train")
    kind = str(min(set(train["kind"].tolist()), key=list(train["kind"]).count))
    cfg = StudentConfig(crops_per_tile=30, exclude_kinds=(kind,))
    crops = distillation_crops(ds, cfg, 0, teacher_patch_cells=27)
    margin = _teacher_margin_cells(ds, 27, ds.robot())
    assert margin > 0 and len(crops["row0"]) > 0
    c = cfg.crop_cells
    for t, r0, q0 in zip(crops["tile_index"], crops["row0"], crops["col0"], strict=True):
        _, kmap, names = ds.tile(int(t))
        window = kmap[max(r0 - margin, 0) : r0 + c + margin, max(q0 - margin, 0) : q0 + c + margin]
        assert not (window == names.index(kind)).any()
    everything = distillation_crops(ds, replace(cfg, exclude_kinds=()), 0)
    assert len(everything["row0"]) >= len(crops["row0"])
    val = ds.samples("val")
    n_val = int((val["label"] >= 0).sum())
    assert len(_val_set(ds, 10_000)[1]) == n_val
    for k in set(val["kind"].tolist()):  # each kind of the validation tiles drops its samples
        reach = 22 * ds.tile(0)[0].resolution * np.sqrt(2)  # the 45-cell field's half diagonal
        near = near_kinds(ds, val, (k,), reach) & (val["label"] >= 0)
        held = _val_set(ds, 10_000, (k,))
        assert (0 if held is None else len(held[1])) == n_val - int(near.sum()) < n_val
    with pytest.raises(MtrmapError, match="no training tile .* has a crop without"):
        distillation_crops(ds, replace(cfg, exclude_kinds=tuple(KINDS)), 0)
    with pytest.raises(MtrmapError, match="student.exclude_kinds.*'lava'"):
        StudentConfig(exclude_kinds=("lava",))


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


def test_distillation_loss_falls_and_student_scores(dataset, teacher, tmp_path):
    cfg = StudentConfig(
        train=TrainConfig(epochs=8, batch_size=8, lr=3e-3, lr_min=1.5e-4), crops_per_tile=40
    )
    distill(dataset, teacher / "best", tmp_path / "s", cfg)
    first, last = first_and_last_quarter_loss(tmp_path / "s" / "log.csv")
    assert last < 0.75 * first, (first, last)
    assert len(list((tmp_path / "s" / "soft_labels").glob("chunk_*.npy"))) >= 1
    # Scored by ranking, on the last weights: after 80 steps the student ranks held-out samples
    # almost as well as its teacher, but its P(traversable) still sits below 0.5 nearly
    # everywhere, so thresholded scores (and the best/ they select) stay near chance.
    truth, prob = held_out(tmp_path / "s" / "last", dataset)
    assert auc(truth, prob) > max(0.8, auc(*held_out(teacher / "best", dataset)) - 0.1)
    from mtrmap.evaluation.evaluate import evaluate

    results = evaluate(
        tmp_path / "s" / "best",
        dataset,
        "test",
        teacher=teacher / "best",
        baseline_fit=dataset,
    )
    assert {"teacher", "student", "geometric"} <= set(results)
    assert results["student"]["n_samples"] == results["geometric"]["n_samples"] > 0


def first_and_last_quarter_loss(log_csv) -> tuple[float, float]:
    """Mean training loss over the first and the last quarter of the logged steps."""
    losses = np.array([float(r["loss"]) for r in _csv(log_csv)])
    quarter = max(len(losses) // 4, 1)
    return float(losses[:quarter].mean()), float(losses[-quarter:].mean())


def held_out(run, data) -> tuple[np.ndarray, np.ndarray]:
    """(traversable (N,) bool, P(traversable) (N,)) of a checkpoint on the val and test samples,
    tiles it never saw: a teacher on its patches, a student through its MTrMap of each tile."""
    ds = Dataset(data)
    if read_meta(run)["kind"] == "teacher":
        model = load_model(run)
        parts = [split_patches(ds, s, model.cfg.patch_cells, ds.robot()) for s in ("val", "test")]
        truth = np.concatenate([trav for _, trav, _ in parts])
        prob = predict_traversable(model, np.concatenate([x for x, _, _ in parts]), "cpu")
        return truth, prob
    mapper = MTrMapper.from_checkpoint(run)
    truth, prob = [], []
    for split in ("val", "test"):
        s = ds.samples(split)
        s = {k: v[s["label"] >= 0] for k, v in s.items()}
        for tile in np.unique(s["tile_index"]):
            at = s["tile_index"] == tile
            trav = mapper(ds.tile(int(tile))[0]).trav
            prob.append(trav[s["direction"][at].astype(int), s["row"][at], s["col"][at]])
            truth.append(s["label"][at] == 1)
    truth, prob = np.concatenate(truth), np.concatenate(prob)
    assert np.isfinite(prob).all(), "held-out samples lie 1.2 m inside their tiles: all mapped"
    return truth, prob


def auc(truth: np.ndarray, prob: np.ndarray) -> float:
    """Area under the ROC curve: the chance that a traversable sample gets a higher P than a
    non-traversable one (0.5 for any constant answer; blind to where the 0.5 threshold falls)."""
    from scipy.stats import mannwhitneyu

    return float(mannwhitneyu(prob[truth], prob[~truth]).statistic / (truth.sum() * (~truth).sum()))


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


def test_privileged_distillation_trains_on_cached_lidar_views(dataset, teacher, tmp_path):
    """sensor.fraction of the crops read lidar views of their tile (unknown cells and all),
    the views are simulated once and reused by a rerun, and a lidar crop supervises only the
    headings whose footprint it observed enough."""
    from mtrmap.data.dataset import Dataset
    from mtrmap.models.multitcnn import MultiTCNNConfig
    from mtrmap.robot import RobotSpec
    from mtrmap.train.distill import distillation_crops, training_crops
    from mtrmap.train.sensor_views import SensorTrainingConfig, SensorViews
    from mtrmap.train.teacher import manifest_sha256

    sensor = SensorTrainingConfig(fraction=0.5, views_per_tile=2, poses=(3, 4), step_m=(0.5, 1.0))
    cfg = StudentConfig(
        model=MultiTCNNConfig(residual_blocks=1, hdc_dilations=(3, 5, 10), mask_input=True),
        train=TrainConfig(epochs=2, batch_size=8, lr=3e-3, lr_min=1.5e-4),
        crops_per_tile=20,
        sensor=sensor,
    )
    run = tmp_path / "s"
    distill(dataset, teacher / "best", run, cfg)
    ds = Dataset(dataset)
    n_train = len({t.index for t in ds.tiles if t.split == "train"})
    views = sorted((run / "lidar_views").glob("tile_*.npz"))
    assert len(views) == 2 * n_train
    folder = SensorViews(run / "lidar_views", sensor, {"dataset_sha256": manifest_sha256(dataset)})
    crops = distillation_crops(ds, cfg, cfg.train.seed, folder, RobotSpec())
    lidar = crops["view"] >= 0
    assert lidar.sum() == 10 * n_train
    x = training_crops(ds, crops, cfg, folder)
    assert np.isnan(x[lidar]).any() and not np.isnan(x[~lidar]).any()
    assert crops["supervise"][~lidar].all() and not crops["supervise"][lidar].all()
    mtimes = [p.stat().st_mtime_ns for p in views]
    distill(dataset, teacher / "best", run, cfg)  # finished: resumes, simulates nothing
    assert [p.stat().st_mtime_ns for p in views] == mtimes
    # scored on lidar maps of the test tiles: the mask student covers every observed sample
    # (its policy is the observation rule), the clean-map one, even with holes filled, fewer
    from mtrmap.cli import main

    out = tmp_path / "sensor.json"
    argv = ["evaluate", "--model", str(run / "best"), "--data", str(dataset), "--sensor"]
    from conftest import write_clean_student
    from mtrmap.pretrained import pretrained_student

    clean = write_clean_student(tmp_path / "clean", pretrained_student())
    argv += ["--compare", str(clean), "--fill-holes", "50", "--trajectories", "2"]
    assert main([*argv, "--poses", "4", "--json", str(out)]) == 0
    results = json.loads(out.read_text())
    mask, clean = results["models"]["model (mask)"], results["models"]["compare1 (clean)"]
    assert results["observed_samples"] > 0 and mask["coverage"] == 1.0
    assert clean["coverage"] < 0.9 and clean["fill_holes_cells"] == 50
    assert 0 <= mask["false_traversable_rate"] <= 1 and "balanced_accuracy" in mask["clean"]
    assert "geometric" in results["models"]
    # at an operating point: 0.5 gives the plain scores, one above every P never says "go"
    from mtrmap.evaluation.sensor_eval import SensorEvalConfig, evaluate_sensor
    from mtrmap.sensing.lidar import lidar_preset

    same = {"half": (run / "best", 0), "never": (run / "best", 0)}
    scan = SensorEvalConfig(trajectories=1, poses=4)
    r = evaluate_sensor(
        same, dataset, lidar_preset("vlp16"), scan, thresholds={"half": 0.5, "never": 1.01}
    )
    half, never = r["models"]["half"], r["models"]["never"]["operating_point"]
    for key in ("accuracy", "balanced_accuracy", "false_traversable_rate"):
        assert half["operating_point"][key] == half[key]
        assert half["operating_point"]["clean"][key] == half["clean"][key]
    assert never["false_traversable_rate"] == 0 and never["balanced_accuracy"] == 0.5
    assert never["clean"]["false_traversable_rate"] == 0
    # the operating point fitted on validation maps is the grid's best there, so no worse than 0.5
    from mtrmap.evaluation.evaluate import load_split, mapped_outputs
    from mtrmap.evaluation.sensor_eval import operating_points
    from mtrmap.train.metrics import THRESHOLD_GRID

    tau = operating_points({"half": same["half"]}, dataset)["half"]
    val = load_split(Dataset(dataset), "val")
    p = mapped_outputs(MTrMapper.from_checkpoint(run / "best"), val)
    assert tau in THRESHOLD_GRID
    at = [binary_metrics(val.traversable, p >= t)["balanced_accuracy"] for t in (tau, 0.5)]
    assert at[0] >= at[1]
    # the unseen penalty: both rules fitted on the validation lidar maps and stored with the
    # value; an entry is kept unless refitted, and the scans are seeded, so a refit agrees
    import shutil

    from mtrmap.evaluation.calibrate import attach_unseen_penalty
    from mtrmap.models.checkpoint import read_meta

    student = tmp_path / "penalised"
    shutil.copytree(run / "best", student)
    entry = attach_unseen_penalty(student, dataset)
    assert entry["samples"] > 0 and read_meta(student)["unseen_penalty"] == entry
    assert entry["value"] == max(entry["safety_value"], entry["balanced_value"])
    assert entry["false_traversable_rate_after"] <= entry["clean_false_traversable_rate"]
    assert entry["balanced_accuracy_after"] >= entry["balanced_accuracy_before"] or (
        entry["value"] == entry["safety_value"] > entry["balanced_value"]
    )
    assert attach_unseen_penalty(student, dataset) == entry
    again = attach_unseen_penalty(student, dataset, refit=True, note="refitted in a test")
    assert again == {**entry, "note": "refitted in a test"}
    assert MTrMapper.from_checkpoint(student).unseen_penalty == entry["value"]


def test_unlabelled_tiles_enter_distillation_with_the_teacher_targets_and_never_evaluation(
    dataset, teacher, tmp_path, monkeypatch
):
    """student.unlabelled: tiles nobody simulated (new streams, other block sizes) add their
    crops to training with the teacher's soft labels as targets, never to validation or
    evaluation; a rerun makes nothing again, another ratio in the same folder is refused
    before anything is written, and the dataset's own crops are those of ratio 0."""
    import mtrmap.train.distill as distill_module
    from mtrmap.evaluation.evaluate import evaluate
    from mtrmap.train.distill import (
        _teacher_grid,
        _val_set,
        dense_labels,
        distillation_crops,
        training_crops,
    )
    from mtrmap.train.unlabelled import STREAM, UnlabelledConfig, UnlabelledTiles

    tasks = []
    real_task = distill_module.DistillTask
    monkeypatch.setattr(
        distill_module, "DistillTask", lambda *a, **k: tasks.append(a) or real_task(*a, **k)
    )
    train = TrainConfig(epochs=1, batch_size=8, lr=3e-3, lr_min=1.5e-4)
    plain = StudentConfig(train=train, crops_per_tile=12)
    cfg = replace(plain, unlabelled=UnlabelledConfig(ratio=1.5, seed=4, blocks=(1, 2)))
    run = tmp_path / "s"
    distill(dataset, teacher / "best", run, cfg)
    distill(dataset, teacher / "best", tmp_path / "plain", plain)
    ds = Dataset(dataset)
    n_train = len({t.index for t in ds.tiles if t.split == "train"})
    tiles = UnlabelledTiles(run / "unlabelled")
    assert len(tiles.tiles) == round(1.5 * n_train)
    assert {t.name.split("/")[0] for t in tiles.tiles} == {"blocks_1", "blocks_2"}
    known = [ds.tile(t.index)[0].heights for t in ds.tiles]
    for i in range(len(tiles.tiles)):  # terrain of the dataset's size, none of its tiles
        h = tiles.tile(i)[0].heights
        assert h.shape == known[0].shape and not any(np.array_equal(h, k) for k in known)
    assert read_meta(run / "best")["unlabelled_tiles"] == len(tiles.tiles)
    (x, soft, val, _), (x0, soft0, _, _) = tasks[0], tasks[1]
    n_dataset = 12 * n_train
    assert len(x) == n_dataset + 12 * len(tiles.tiles) and len(x0) == n_dataset
    np.testing.assert_array_equal(x[:n_dataset], x0)  # ratio 0's crops, unchanged
    np.testing.assert_array_equal(soft[:n_dataset], soft0)
    crops = distillation_crops(tiles, cfg, cfg.train.seed, None, RobotSpec(), 27, STREAM)
    np.testing.assert_array_equal(x[n_dataset:], training_crops(tiles, crops, cfg))
    model = load_model(teacher / "best")
    grid = _teacher_grid(tiles, crops, model, RobotSpec(), cfg, "cpu")  # the teacher, directly
    np.testing.assert_allclose(soft[n_dataset:], dense_labels(grid, cfg), atol=1e-6)
    assert np.isfinite(grid).mean() > 0.9
    for got, want in zip(val, _val_set(ds, cfg.max_val_samples), strict=True):  # dataset only
        np.testing.assert_array_equal(got, want)
    scores = evaluate(run / "best", dataset, "test")
    assert scores["student"]["n_samples"] == int((ds.samples("test")["label"] >= 0).sum())
    with pytest.raises(MtrmapError, match="manifest"):
        Dataset(run / "unlabelled")  # no samples, no manifest: nothing can score on them
    files = sorted((run / "unlabelled").rglob("*.np[yz]"))
    stamps = [p.stat().st_mtime_ns for p in files]
    distill(dataset, teacher / "best", run, cfg)  # finished: resumes, makes nothing
    with pytest.raises(MtrmapError, match="another config"):
        distill(dataset, teacher / "best", run, replace(cfg, unlabelled=UnlabelledConfig(ratio=3)))
    assert sorted((run / "unlabelled").rglob("*.np[yz]")) == files
    assert [p.stat().st_mtime_ns for p in files] == stamps


def test_a_teacher_of_another_robot_or_cell_is_refused_before_distilling(dataset, teacher):
    from mtrmap.train.distill import check_teacher_fits

    meta = read_meta(teacher / "best")
    ds = Dataset(dataset)
    check_teacher_fits(meta, ds.robot(), ds, teacher)
    with pytest.raises(MtrmapError, match="0.05 m cells.*0.04 m"):
        check_teacher_fits({**meta, "resolution": 0.05}, ds.robot(), ds, teacher)
    other = replace(ds.robot(), name="small", mass_kg=30.0)
    with pytest.raises(MtrmapError, match="robot 'small'.*another body"):
        check_teacher_fits(meta, other, ds, teacher)


def test_a_non_finite_loss_stops_training_before_it_spoils_the_weights(tmp_path):
    """A step whose loss or gradient is not finite ends the run with an error that names it
    (and fp32 where bf16 ran), before the optimiser applies it; the last checkpoint stays."""
    from mtrmap.train.loop import Trainer

    class Task:
        n_train, val = 64, None

        def __init__(self, poison_at):
            self.calls, self.poison_at = 0, poison_at

        def batch(self, indices, step_seed, device):
            x = torch.ones(len(indices), 4)
            return x, torch.zeros(len(indices), 1)

        def loss(self, outputs, targets):
            self.calls += 1
            loss = ((outputs - targets) ** 2).mean()
            return (loss * math.nan if self.calls >= self.poison_at else loss), 1.0

        def validate(self, model, device):
            return {"balanced_accuracy": 0.5}

    cfg = TrainConfig(epochs=2, batch_size=16, lr=1e-2, lr_min=1e-3, precision="fp32")
    torch.manual_seed(0)
    model = torch.nn.Linear(4, 1)
    with pytest.raises(MtrmapError, match=r"step 6: the loss is not finite: lower the learning"):
        Trainer(model, Task(poison_at=6), cfg, tmp_path / "r", {"kind": "student"}).fit()
    saved = torch.nn.Linear(4, 1)
    load_weights(tmp_path / "r" / "last", saved)
    assert all(torch.isfinite(p).all() for p in saved.parameters())
    assert all(torch.isfinite(p).all() for p in model.parameters())  # the bad step not applied


def test_a_bad_unlabelled_config_is_refused_before_anything_is_written(
    dataset, teacher, tmp_path, capsys
):
    """An unknown kind, a ratio below 0 or a held-out kind among the unlabelled ones: exit 2,
    the message names the field, and a run folder's cached soft labels are untouched."""
    from mtrmap.cli import main

    run = tmp_path / "s"
    argv = ["distill", "--data", str(dataset), "--teacher", str(teacher / "best"), "--out"]
    cache = run / "soft_labels"
    cache.mkdir(parents=True)
    (cache / "chunk_00000.npy").write_bytes(b"cached")
    bad = {
        "lava.yaml": ("unlabelled: {ratio: 1, kinds: [lava]}", "unknown terrain kind(s) 'lava'"),
        "held.yaml": (
            "exclude_kinds: [stairs]\nunlabelled: {ratio: 1, kinds: [stairs, flat]}",
            "student.exclude_kinds holds out",
        ),
        "negative.yaml": ("unlabelled: {ratio: -1}", "ratio must be in [0, inf)"),
    }
    for name, (text, message) in bad.items():
        (tmp_path / name).write_text(text)
        assert main([*argv, str(run), "--config", str(tmp_path / name)]) == 2, name
        assert message in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_:
        main([*argv, str(run), "--unlabelled-ratio", "-1"])
    assert exit_.value.code == 2 and "expected a number >= 0" in capsys.readouterr().err
    assert sorted(p.name for p in run.rglob("*")) == ["chunk_00000.npy", "soft_labels"]
    assert (cache / "chunk_00000.npy").read_bytes() == b"cached"
