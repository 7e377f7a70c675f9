"""Exact symmetry of the student under the square's 8 symmetries (models/symmetry.py)."""

import numpy as np
import pytest
import torch

from mtrmap.errors import MtrmapError
from mtrmap.grid import NUM_DIRECTIONS
from mtrmap.models.encoding import NEIGHBOUR_STEPS
from mtrmap.models.multitcnn import MultiTCNN, MultiTCNNConfig, macs_per_cell
from mtrmap.models.symmetry import (
    GROUP,
    SymmetricConv2d,
    direction_permutations,
    regular_permutations,
)

K = torch.arange(NUM_DIRECTIONS)


def turned(x: torch.Tensor, turns: int, mirror: bool) -> torch.Tensor:
    """(B, H, W) or (B, 8, 2, H, W) maps turned CCW ``turns`` times (rows grow north), then
    mirrored across the rows; direction channels move with them (k -> k + 2, then k -> -k)."""
    directional = x.dim() == 5
    if turns:
        if directional:
            x = x[:, (K - 2 * turns) % NUM_DIRECTIONS]
        x = torch.rot90(x, -turns, dims=(-2, -1))
    if mirror:
        if directional:
            x = x[:, (-K) % NUM_DIRECTIONS]
        x = x.flip(-2)
    return x


def train_steps(net, x, opt, steps: int) -> None:
    """A few optimiser steps on a made-up loss, so the free weights move."""
    net.train()
    for _ in range(steps):
        opt.zero_grad()
        net(x).square().mean().backward()
        opt.step()
    net.eval()


def test_the_group_acts_on_directions_as_turns_and_mirrors():
    perms = direction_permutations()
    # quarter turns add 2, the mirror negates: the augmentation's convention (train/distill.py)
    assert [perms[q].tolist() for q in range(4)] == [((K + 2 * q) % 8).tolist() for q in range(4)]
    assert perms[4].tolist() == ((-K) % 8).tolist()
    # and it is a group action: composing matrices composes permutations
    reg = regular_permutations()
    for a in range(8):
        for b in range(8):
            ab = reg[a, b]
            assert (perms[ab] == perms[a][perms[b]]).all()
    assert len({m.tobytes() for m in GROUP}) == 8
    for a, m in enumerate(GROUP):
        assert all(
            np.array_equal(m @ NEIGHBOUR_STEPS[k], NEIGHBOUR_STEPS[perms[a, k]]) for k in range(8)
        )


@pytest.mark.parametrize("mask_input", [False, True])
def test_symmetric_student_commutes_with_all_8_symmetries(mask_input):
    torch.manual_seed(0)
    cfg = MultiTCNNConfig(residual_blocks=1, hdc_dilations=(3, 5, 10), mask_input=mask_input)
    sym = MultiTCNN(MultiTCNNConfig(**{**cfg.__dict__, "symmetric": True})).eval()
    free = MultiTCNN(cfg).eval()
    heights = torch.randn(2, 61, 61) * 0.15
    if mask_input:
        heights[0, ::3, 4:30] = float("nan")  # unknown rows must be turned like the rest
        heights[1, 40:, 10:14] = float("nan")
    with torch.no_grad():
        out = {m: net(heights).reshape(2, 8, 2, 17, 17) for m, net in (("s", sym), ("f", free))}
        errors = {"s": [], "f": []}
        for turns in range(4):
            for mirror in (False, True):
                for m, net in (("s", sym), ("f", free)):
                    got = net(turned(heights, turns, mirror)).reshape(2, 8, 2, 17, 17)
                    errors[m].append(float((got - turned(out[m], turns, mirror)).abs().max()))
    scale = float(out["s"].abs().max())
    assert scale > 0.05  # a network that outputs ~0 would pass trivially
    assert max(errors["s"]) < 1e-5 * max(scale, 1.0)
    assert max(errors["f"][1:]) > 1e-3  # the free one does not: the check can fail


def test_symmetric_student_costs_the_same_and_keeps_its_numbers_through_a_reload(tmp_path):
    cfg = MultiTCNNConfig(residual_blocks=1, hdc_dilations=(3, 5, 10), mask_input=True)
    sym_cfg = MultiTCNNConfig(**{**cfg.__dict__, "symmetric": True})
    assert macs_per_cell(sym_cfg) == macs_per_cell(cfg)
    torch.manual_seed(1)
    net = MultiTCNN(sym_cfg)
    opt = torch.optim.Adam(net.parameters(), lr=1e-2)
    x = torch.randn(4, 49, 49) * 0.1
    train_steps(net, x, opt, 3)  # the free weights move, the forward stays tied
    with torch.no_grad():
        before = net(x)
        for m in net.modules():
            if isinstance(m, SymmetricConv2d):
                m.project_()  # the projection is idempotent: nothing changes
        assert torch.allclose(net(x), before, atol=1e-6)
    torch.save(net.state_dict(), tmp_path / "w.pt")
    again = MultiTCNN(sym_cfg).eval()
    again.load_state_dict(torch.load(tmp_path / "w.pt"))
    with torch.no_grad():
        assert torch.allclose(again(x), before, atol=1e-6)


def test_symmetric_student_needs_whole_fields():
    with pytest.raises(MtrmapError, match="multiple of 8"):
        MultiTCNNConfig(width=12, symmetric=True)
    with pytest.raises(MtrmapError, match="groups 1"):
        MultiTCNNConfig(width=16, groups=2, symmetric=True)


def test_symmetric_student_exports_to_onnx_as_plain_convolutions(tmp_path):
    onnx = pytest.importorskip("onnx")
    pytest.importorskip("onnxruntime")
    from mtrmap.mapping.export import export_model, max_difference

    cfg = MultiTCNNConfig(
        residual_blocks=1, hdc_dilations=(3, 5, 10), mask_input=True, symmetric=True
    )
    net = MultiTCNN(cfg).eval()
    export_model(net, tmp_path / "s.onnx")
    graph = onnx.load(str(tmp_path / "s.onnx")).graph
    constants = {i.name for i in graph.initializer}
    constants |= {o for n in graph.node if n.op_type == "Constant" for o in n.output}
    convs = [n for n in graph.node if n.op_type == "Conv"]
    assert len(convs) == 7  # stem, 2 block convs, 3 dilated, output: plain convolutions
    assert all(n.input[1] in constants for n in convs)  # whose kernels are stored, not computed
    heights = (np.random.default_rng(0).normal(size=(1, 80, 90)) * 0.1).astype(np.float32)
    heights[0, 3:9] = np.nan
    assert max_difference(net, tmp_path / "s.onnx", heights) < 1e-4


def test_a_symmetric_mask_student_maps_turned_lidar_maps_exactly_turned(tmp_path):
    """Through the whole mapper: NaN padding of the edge, the footprint policy (observed
    shares per heading) and the unseen penalty all commute with the square's symmetries."""
    import json

    from mtrmap.config import to_dict
    from mtrmap.grid import ElevationMap
    from mtrmap.mapping.mtrmapper import MTrMapper
    from mtrmap.models.checkpoint import META
    from mtrmap.robot import RobotSpec
    from mtrmap.train.checkpoint import save_checkpoint

    cfg = MultiTCNNConfig(
        residual_blocks=1, hdc_dilations=(3, 5, 10), mask_input=True, symmetric=True
    )
    torch.manual_seed(3)
    meta = {
        "kind": "student",
        "model": to_dict(cfg),
        "resolution": 0.04,
        "robot": to_dict(RobotSpec()),
    }
    save_checkpoint(tmp_path / "s", MultiTCNN(cfg), meta)
    saved = json.loads((tmp_path / "s" / META).read_text())
    (tmp_path / "s" / META).write_text(json.dumps({**saved, "unseen_penalty": {"value": 1.5}}))
    mapper = MTrMapper.from_checkpoint(tmp_path / "s", backend="torch", precision="fp32")
    rng = np.random.default_rng(0)
    heights = (rng.normal(size=(91, 91)).cumsum(0).cumsum(1) * 0.002).astype(np.float32)
    heights[::3, 20:70] = np.nan  # lidar-like rings over part of the map
    heights[60:, :25] = np.nan  # and a region never seen
    base = mapper(ElevationMap.from_array(heights, 0.04))
    k = np.arange(8)
    for turns, mirror in [(t, m) for t in range(4) for m in (False, True)][1:]:
        h = np.rot90(heights, -turns)
        want = np.rot90(base.trav[(k - 2 * turns) % 8], -turns, axes=(1, 2))
        if mirror:
            h, want = h[::-1], want[(-k) % 8][:, ::-1]
        got = mapper(ElevationMap.from_array(np.ascontiguousarray(h), 0.04)).trav
        assert np.array_equal(np.isnan(got), np.isnan(want))
        assert np.nanmax(np.abs(got - want)) < 1e-5
    assert np.isfinite(base.trav).mean() > 0.5 and np.isnan(base.trav).any()


def test_the_projected_kernel_is_never_stale_after_training_steps():
    """A fused optimiser updates the weights without bumping their version: validation after
    training (eval mode, no autograd) must still see the new weights."""
    torch.manual_seed(0)
    cfg = MultiTCNNConfig(residual_blocks=1, hdc_dilations=(3, 5, 10), symmetric=True)
    net = MultiTCNN(cfg)
    x = torch.randn(2, 49, 49) * 0.1
    net.eval()
    with torch.no_grad():
        before = net(x).clone()
    train_steps(net, x, torch.optim.Adam(net.parameters(), lr=0.05, fused=True), 2)
    with torch.no_grad():
        after = net(x)
        for m in net.modules():
            if isinstance(m, SymmetricConv2d):
                m._cached = None
        fresh = net(x)
    assert not torch.allclose(after, before)
    assert torch.equal(after, fresh)
