"""Maps as robots see them: the unknown-mask student, the footprint policy and privileged
distillation on lidar maps."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from scipy import ndimage

from mtrmap.config import to_dict
from mtrmap.data.observed import footprint_offsets, observed_fraction
from mtrmap.errors import MtrmapError
from mtrmap.grid import ElevationMap
from mtrmap.mapping.mtrmapper import MTrMapper, save_mtrmap
from mtrmap.mapping.rolling import RollingMTrMapper
from mtrmap.models.encoding import GradientEncoding, MaskedGradientEncoding
from mtrmap.models.multitcnn import MultiTCNN, MultiTCNNConfig
from mtrmap.robot import RobotSpec
from mtrmap.train.checkpoint import save_checkpoint
from mtrmap.train.distill import StudentConfig
from mtrmap.train.sensor_views import SensorTrainingConfig

MASKED = MultiTCNNConfig(residual_blocks=1, hdc_dilations=(3, 5, 10), mask_input=True)


def test_masked_encoding_zeroes_what_touches_unknown_and_adds_the_mask():
    h = torch.randn(2, 30, 40) * 0.1
    plain, masked = GradientEncoding()(h), MaskedGradientEncoding()(h)
    assert masked.shape == (2, 9, 28, 38)
    assert torch.equal(masked[:, :8], plain) and bool((masked[:, 8] == 1).all())
    h[0, 10, 10] = float("nan")
    enc = MaskedGradientEncoding()(h)
    assert torch.isfinite(enc).all()
    # the unknown cell is the centre of output (9, 9) and a neighbour of the 8 cells around it
    assert enc[0, 8, 9, 9] == 0 and bool((enc[0, :8, 9, 9] == 0).all())
    assert enc[0, 0, 9, 8] == 0  # its west neighbour's east difference (k = 0)
    assert enc[0, 4, 9, 8] != 0  # ... but not that cell's west difference
    assert enc[0, 8, 9, 8] == 1


def test_clipped_encoding_reads_every_taller_jump_as_one_of_the_limit():
    h = torch.zeros(1, 9, 9)
    h[0, :, 5:] = 1.0  # a 1 m wall east of column 4
    low = h.clone() * 0.5
    for cls in (GradientEncoding, MaskedGradientEncoding):
        clipped = cls(0.01, 0.05, clip_m=0.5)
        assert torch.equal(clipped(h), clipped(low))  # 1 m reads as 0.5 m
        assert torch.equal(cls(0.01, 0.05)(h), cls(0.01, 0.05, clip_m=2.0)(h))  # below the limit
        assert not torch.equal(cls(0.01, 0.05)(h), clipped(h))
    h[0, 4, 4] = float("nan")  # unknown cells still read as the mean, after the clip too
    enc = MaskedGradientEncoding(0.01, 0.05, clip_m=0.5)(h)
    plain = MaskedGradientEncoding(0.01, 0.05)(h * 0.5)
    assert torch.isfinite(enc).all() and torch.equal(enc, plain)
    assert bool((enc[0, :8, 3, 3] == 0).all()) and enc[0, 8, 3, 3] == 0


def test_clipped_masked_student_exports_to_onnx_with_unknown_cells(tmp_path, rng):
    pytest.importorskip("onnxruntime")
    student = _student_checkpoint(
        tmp_path / "student", dataclasses.replace(MASKED, grad_clip_m=0.5)
    )
    heights = _terrain(rng).heights.copy()
    heights[40:80, 60:] += 1.2  # a wall taller than the limit
    heights[rng.random(heights.shape) < 0.2] = np.nan
    emap = ElevationMap.from_array(heights, 0.04)
    ref = MTrMapper.from_checkpoint(student, backend="torch", precision="fp32")
    onnx = MTrMapper.from_checkpoint(student, backend="onnx")
    a, b = ref(emap).trav, onnx(emap).trav
    assert np.array_equal(np.isnan(a), np.isnan(b)) and np.isfinite(a).any()
    assert np.nanmax(np.abs(a - b)) < 1e-4


def test_observed_fraction_equals_the_rasterised_footprint_sum(rng):
    known = rng.random((70, 93)) < 0.6
    res, length, width = 0.04, 0.82, 0.69
    got = observed_fraction(known, res, length, width)
    m = 30
    padded = np.pad(known, m).astype(np.float64)
    for k in range(8):
        cells = np.array(footprint_offsets(res, length, width, k))
        kernel = np.zeros((2 * m + 1, 2 * m + 1))
        kernel[cells[:, 0] + m, cells[:, 1] + m] = 1
        want = ndimage.correlate(padded, kernel, mode="constant")[m:-m, m:-m] / len(cells)
        np.testing.assert_allclose(got[k], want, atol=1e-6)
    # the footprint lies behind the cell: heading 0 (east) sees only cells west of it
    assert all(dc <= 0 for _, dc in footprint_offsets(res, length, width, 0))
    assert all(dr + dc <= 1 for dr, dc in footprint_offsets(res, length, width, 1))


def _student_checkpoint(path, cfg: MultiTCNNConfig):
    """A random-weight (seed 0) student checkpoint of ``cfg`` at ``path``."""
    torch.manual_seed(0)
    meta = {
        "kind": "student",
        "model": to_dict(cfg),
        "resolution": 0.04,
        "robot": to_dict(RobotSpec()),
    }
    save_checkpoint(path, MultiTCNN(cfg), meta)
    return path


@pytest.fixture(scope="module")
def masked_student(tmp_path_factory):
    return _student_checkpoint(tmp_path_factory.mktemp("masked") / "student", MASKED)


def _terrain(rng, shape=(120, 150)):
    h = ndimage.gaussian_filter(rng.normal(size=shape), 4).astype(np.float32) * 0.3
    return ElevationMap.from_array(h, 0.04)


def test_footprint_policy_gives_values_where_the_footprint_was_seen(masked_student, rng, tmp_path):
    emap = _terrain(rng)
    heights = emap.heights.copy()
    heights[:, 100:] = np.nan  # the east part was never seen
    heights[::3, :] = np.nan  # lidar rings: every third row missing
    mapper = MTrMapper.from_checkpoint(masked_student, backend="torch", precision="fp32")
    result = mapper.map(emap.replace(heights=heights))
    trav, observed = result.mtrmap.trav, result.mtrmap.observed
    assert observed.shape == trav.shape == (8, 120, 150)
    assert np.array_equal(np.isnan(trav), observed < 0.5)
    # rings alone leave 2/3 of every footprint: known everywhere, also at the map edge
    # where the footprint stays on the map (heading east at the west edge is off the map)
    assert np.isfinite(trav[:, 30:90, 30:75]).all()
    assert np.isfinite(trav[4, 30:90, 2]).all() and np.isnan(trav[0, 30:90, 2]).all()
    # deep in the unseen part: unknown for every heading
    assert np.isnan(trav[:, :, 125:]).all()
    # heading east (k = 0) looks back west: cells just past the seen edge still have it
    assert np.isfinite(trav[0, 30:90, 102]).all() and np.isnan(trav[4, 30:90, 102]).all()
    save_mtrmap(result, tmp_path / "m.npz")
    with np.load(tmp_path / "m.npz") as data:
        assert np.array_equal(data["observed"], observed)
    strict = MTrMapper.from_checkpoint(masked_student, backend="torch", observed_threshold=1.0)
    assert np.isnan(strict.map(emap.replace(heights=heights)).mtrmap.trav[:, 30:90, 30:75]).all()


def test_masked_student_onnx_and_rolling_equal_the_torch_full_map(masked_student, rng):
    emap = _terrain(rng)
    heights = emap.heights.copy()
    heights[rng.random(heights.shape) < 0.3] = np.nan
    emap = emap.replace(heights=heights)
    ref = MTrMapper.from_checkpoint(masked_student, backend="torch", precision="fp32")(emap)
    onnx = MTrMapper.from_checkpoint(masked_student, backend="onnx")(emap)
    assert np.array_equal(np.isnan(ref.trav), np.isnan(onnx.trav))
    assert np.nanmax(np.abs(ref.trav - onnx.trav)) < 1e-4
    rolling = RollingMTrMapper(MTrMapper.from_checkpoint(masked_student, backend="torch"), 0.0)
    rolling.update(emap)
    moved = heights.copy()
    moved[40:50, 60:70] += 0.2  # a change in the middle: only its neighbourhood is recomputed
    frame = rolling.update(emap.replace(heights=moved)).mtrmap
    assert rolling.stats.recomputed_fraction < 0.5
    full = MTrMapper.from_checkpoint(masked_student, backend="torch", precision="fp32")
    want = full(emap.replace(heights=moved)).trav
    assert np.array_equal(np.isnan(frame.trav), np.isnan(want))
    assert np.nanmax(np.abs(frame.trav - want)) < 2e-2  # bf16 where native, else < 1e-5


def test_sensor_training_needs_the_mask_input_and_sane_ranges():
    with pytest.raises(MtrmapError, match="mask_input"):
        StudentConfig(sensor=SensorTrainingConfig(fraction=0.5))
    StudentConfig(model=MASKED, sensor=SensorTrainingConfig(fraction=0.5))
    with pytest.raises(MtrmapError, match="poses"):
        SensorTrainingConfig(poses=(5, 2))
    with pytest.raises(MtrmapError, match="no preset"):
        SensorTrainingConfig(lidars=("hdl64",))


def test_temperature_scaling_recovers_an_overconfidence_and_the_mapper_applies_it(
    masked_student, rng, tmp_path
):
    import json
    import shutil

    from mtrmap.evaluation.calibrate import apply_temperature, fit_temperature
    from mtrmap.models.checkpoint import META

    z = rng.normal(0, 2, 40_000)
    truth = rng.random(z.size) < 1 / (1 + np.exp(-z))
    overconfident = 1 / (1 + np.exp(-3 * z))
    t = fit_temperature(truth, overconfident)
    assert t == pytest.approx(3.0, rel=0.05)
    np.testing.assert_allclose(
        apply_temperature(overconfident, t), 1 / (1 + np.exp(-3 * z / t)), atol=1e-5
    )
    calibrated = tmp_path / "calibrated"
    shutil.copytree(masked_student, calibrated)
    meta = json.loads((calibrated / META).read_text())
    (calibrated / META).write_text(json.dumps({**meta, "temperature": {"value": 2.0}}))
    emap = _terrain(rng)
    plain = MTrMapper.from_checkpoint(masked_student, backend="torch", precision="fp32")(emap)
    hot = MTrMapper.from_checkpoint(calibrated, backend="torch", precision="fp32")(emap)
    np.testing.assert_allclose(hot.trav, apply_temperature(plain.trav, 2.0), atol=2e-5)


@pytest.mark.parametrize("shape", [(89, 89), (97, 211), (260, 130)])
def test_complete_maps_take_the_observed_band_from_a_small_map_exactly(shape):
    from mtrmap.data.observed import map_observed

    want = observed_fraction(np.ones(shape, bool), 0.04, 0.82, 0.69)
    assert np.array_equal(map_observed(np.zeros(shape, bool), 0.04, 0.82, 0.69), want)
    assert want.min() < 0.5 and (want[:, 22:-22, 22:-22] == 1).all()


def test_unseen_penalty_target_is_the_lower_clean_rate_of_seen_samples_and_split():
    from mtrmap.evaluation.calibrate import unseen_target

    truth_seen = np.array([False, False, False, False, True])
    clean_seen = np.array([0.9, 0.8, 0.1, 0.2, 0.9])  # 2 of 4 non-traversable called "go"
    truth = np.array([False] * 8 + [True] * 2)
    clean = np.array([0.9, 0.1, 0.1, 0.1, 0.2, 0.3, np.nan, 0.4, 0.9, 0.9])  # 1 of 7 known
    assert unseen_target(truth_seen, clean_seen, truth, clean) == (1 / 7, 0.5, 1 / 7)
    # seen samples that are easier than the split set the target
    assert unseen_target(truth_seen, np.zeros(5), truth, clean) == (0.0, 0.0, 1 / 7)


def _penalty_samples(rng, n=20_000):
    """(truth, P, observed): a lidar student's samples, less sure where less was seen."""
    truth = rng.random(n) < 0.6
    observed = np.where(rng.random(n) < 0.3, 1.0, rng.uniform(0.5, 1.0, n))
    # the unseen share hides what stops the robot: non-traversable samples look better there
    z = np.where(truth, 1.5, -1.0 + 4.0 * (1 - observed)) + rng.normal(0, 1.5, n)
    return truth, (1 / (1 + np.exp(-z))).astype(np.float32), observed


def _every_switch(prob, observed) -> np.ndarray:
    """Every b at which some decision changes, and a b between each two (float64)."""
    p = np.clip(prob.astype(np.float64), 1e-7, 1 - 1e-7)
    z, u = np.log(p / (1 - p)), 1 - observed
    t = np.unique((z / np.where(u > 0, u, np.nan))[(z >= 0) & (u > 0)])
    return np.unique(np.concatenate([[0.0], t, (t[1:] + t[:-1]) / 2, t * 1.001, [t.max() + 1]]))


def test_the_balanced_penalty_is_the_smallest_b_of_the_best_balanced_accuracy(rng):
    from mtrmap.evaluation.calibrate import balanced_after, most_balanced_penalty

    truth, prob, observed = _penalty_samples(rng)
    b = most_balanced_penalty(truth, prob, observed)
    best = balanced_after(truth, prob, observed, b)
    grid = np.linspace(0, 8, 801)
    on_grid = np.array([balanced_after(truth, prob, observed, g) for g in grid])
    assert 0 < b < 8 and best >= on_grid.max() - 1e-12  # no b on a fine grid does better
    assert best > balanced_after(truth, prob, observed, 0.0) + 0.01
    # nothing to gain where the unseen share does not mislead: b stays near 0
    calm = np.where(truth, 1.25, -1.25) + rng.normal(0, 1.5, len(truth))  # best at P = 0.5
    calm_p = (1 / (1 + np.exp(-calm))).astype(np.float32)
    assert most_balanced_penalty(truth, calm_p, observed) < b / 4
    assert most_balanced_penalty(np.ones(5, bool), prob[:5], observed[:5]) == 0.0


@pytest.mark.parametrize("case", ["random", "ties", "half"])
def test_the_balanced_penalty_beats_every_switching_point_as_the_mapper_computes(rng, case):
    """Brute force on small sets, in the mapper's float32: no b at or between the switching
    points scores higher, and every smaller one scores lower."""
    from mtrmap.evaluation.calibrate import balanced_after, most_balanced_penalty

    for _ in range(20):
        truth, prob, observed = _penalty_samples(rng, 60)
        if case == "ties":  # repeated P and shares: several samples switch at the same b
            prob, observed = np.round(prob, 1).astype(np.float32), np.round(observed, 1)
        if case == "half":  # P = 0.5 exactly: "go" until any penalty
            prob[:10] = 0.5
        if truth.all() or not truth.any():
            continue
        b = most_balanced_penalty(truth, prob, observed)
        got = balanced_after(truth, prob, observed, b)
        every = _every_switch(prob, observed)
        scores = np.array([balanced_after(truth, prob, observed, c) for c in every])
        assert got >= scores.max() - 1e-12
        assert (scores[every < b * (1 - 1e-5)] < got).all()  # the smallest b that scores so


def test_the_penalty_is_the_safer_of_the_safety_and_the_balanced_b(rng):
    from mtrmap.evaluation.calibrate import (
        _false_rate,
        balanced_after,
        choose_unseen_penalty,
        fit_unseen_penalty,
        most_balanced_penalty,
    )

    truth, prob, observed = _penalty_samples(rng)
    before = _false_rate(truth, prob, observed, 0.0)
    balanced = most_balanced_penalty(truth, prob, observed)
    best = balanced_after(truth, prob, observed, balanced)
    for target in (before, 0.9 * before, 0.3 * before):
        b, safe, _ = choose_unseen_penalty(truth, prob, observed, target)
        assert _false_rate(truth, prob, observed, b) <= target  # safety is never given away
        assert safe >= fit_unseen_penalty(truth, prob, observed, target)
        # the most balanced b whenever it is safe enough; never less safe than the target
        assert b == balanced if balanced >= safe else b == safe
        assert balanced_after(truth, prob, observed, b) <= best + 1e-12
    assert choose_unseen_penalty(truth, prob, observed, before)[0] == balanced  # loose target
    strict, safe, _ = choose_unseen_penalty(truth, prob, observed, 0.3 * before)
    assert strict == safe > balanced  # a strict target sets b
    assert balanced_after(truth, prob, observed, strict) < best  # and costs balanced accuracy


def test_unseen_penalty_fit_meets_its_target_exactly_and_the_mapper_applies_it(
    masked_student, rng, tmp_path
):
    import json
    import shutil

    from mtrmap.evaluation.calibrate import fit_unseen_penalty
    from mtrmap.models.checkpoint import META

    n = 20_000
    truth = rng.random(n) < 0.6
    observed = np.where(rng.random(n) < 0.3, 1.0, rng.uniform(0.5, 1.0, n))
    z = np.where(truth, 1.5, -1.0) + rng.normal(0, 1.5, n)
    prob = (1 / (1 + np.exp(-z))).astype(np.float32)
    p64 = np.clip(prob.astype(np.float64), 1e-7, 1 - 1e-7)
    z = np.log(p64 / (1 - p64))  # the logits the float32 P carries
    before = (z[~truth] >= 0).mean()
    for target in (before, 0.8 * before, 0.5 * before):
        b = fit_unseen_penalty(truth, prob, observed, target)
        after = z - b * (1 - observed) >= 0
        assert after[~truth].mean() <= target + 1e-12
        # the smallest such b: a little less lets one more false "go" through
        assert (z - 0.999 * b * (1 - observed) >= 0)[~truth].mean() > target or b == 0.0
    assert fit_unseen_penalty(truth, prob, observed, before) == 0.0
    # fully seen samples cannot be moved: an unreachable target gives the largest useful b
    assert np.isfinite(fit_unseen_penalty(truth, prob, observed, 0.0))

    penalised = tmp_path / "penalised"
    shutil.copytree(masked_student, penalised)
    meta = json.loads((penalised / META).read_text())
    (penalised / META).write_text(json.dumps({**meta, "unseen_penalty": {"value": 2.0}}))
    emap = _terrain(rng)
    heights = emap.heights.copy()
    heights[::3, :] = np.nan
    heights[:, 110:] = np.nan
    gappy = emap.replace(heights=heights)
    plain = MTrMapper.from_checkpoint(masked_student, backend="torch", precision="fp32")
    strict = MTrMapper.from_checkpoint(penalised, backend="torch", precision="fp32")
    assert strict.unseen_penalty == 2.0
    base, got = plain.map(gappy).mtrmap, strict.map(gappy).mtrmap
    obs = base.observed
    expect = 1 / (1 + np.exp(-(np.log(base.trav / (1 - base.trav)) - 2.0 * (1 - obs))))
    np.testing.assert_allclose(got.trav, expect, atol=1e-5)
    assert np.array_equal(np.isnan(got.trav), np.isnan(base.trav))
    partial = (obs < 1) & np.isfinite(base.trav)
    assert partial.sum() > 1000 and (got.trav[partial] < base.trav[partial]).all()
    # a complete map: the same numbers away from the edge, where the footprint is all seen
    np.testing.assert_array_equal(
        strict(emap).trav[:, 30:-30, 30:-30], plain(emap).trav[:, 30:-30, 30:-30]
    )
    # the rolling mapper keeps unpenalised outputs between frames and penalises in result()
    rolled = RollingMTrMapper(strict, 0.0).update(gappy).mtrmap.trav
    np.testing.assert_allclose(rolled, got.trav, atol=1e-5)
    off = MTrMapper.from_checkpoint(penalised, backend="torch", precision="fp32", unseen_penalty=0)
    np.testing.assert_array_equal(off.map(gappy).mtrmap.trav, base.trav)
    with pytest.raises(MtrmapError, match="unseen_penalty"):
        MTrMapper.from_checkpoint(penalised, unseen_penalty=-1.0)
