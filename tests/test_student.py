import numpy as np
import pytest
import torch
from torch import nn

from mtrmap.errors import MtrmapError
from mtrmap.grid import NUM_DIRECTIONS
from mtrmap.models.encoding import NEIGHBOUR_STEPS
from mtrmap.models.multitcnn import (
    RECEPTIVE_FIELD,
    MultiTCNN,
    MultiTCNNConfig,
    covering,
    macs_per_cell,
    macs_per_map,
    traversable_probability,
)
from mtrmap.train.distill import augment, require_teacher

# The shipped v0.1 student, the cheaper candidates of the cost frontier, grouped and separable.
CONFIGS = {
    "v0.1": MultiTCNNConfig(),
    "b1-h3510": MultiTCNNConfig(residual_blocks=1, hdc_dilations=(3, 5, 10)),
    "d6": MultiTCNNConfig(residual_blocks=0, hdc_dilations=(2, 3, 4, 5, 6)),
    "g4": MultiTCNNConfig(groups=4),
    "sep24": MultiTCNNConfig(width=24, groups=24),
}


@pytest.mark.parametrize("name", CONFIGS)
def test_receptive_field_is_exactly_45(name):
    model = MultiTCNN(CONFIGS[name])
    assert model.cfg.receptive_field == RECEPTIVE_FIELD
    assert model(torch.zeros(2, 45, 45)).shape == (2, 16, 1, 1)
    # the input cells that influence output cell (5, 5) are exactly its 45 x 45 window
    torch.manual_seed(0)
    x = (torch.randn(1, 60, 60) * 0.1).requires_grad_()
    model(x)[0, :, 5, 5].sum().backward()
    rows, cols = torch.nonzero(x.grad[0].abs() > 0, as_tuple=True)
    assert (int(rows.min()), int(rows.max()), int(cols.min()), int(cols.max())) == (5, 49, 5, 49)


def test_fields_too_small_for_the_robot_or_widths_split_badly_are_refused():
    """Another field than 45 cells builds (a larger robot needs one), but distillation refuses
    a student whose field does not cover its robot's sweep, and names the field that would."""
    from mtrmap.robot import RobotSpec, check_patch_sizes

    small = MultiTCNNConfig(hdc_dilations=(1, 2, 3))
    assert MultiTCNN(small)(torch.zeros(1, 40, 40)).shape[-1] == 40 - small.receptive_field + 1
    with pytest.raises(MtrmapError, match="receptive field of 45 cells covers"):
        check_patch_sizes(RobotSpec(), 0.04, multi=small.receptive_field)
    with pytest.raises(MtrmapError, match="groups must divide width"):
        MultiTCNNConfig(width=16, groups=3)


@pytest.mark.parametrize("name", CONFIGS)
def test_map_output_equals_patch_output_cell_for_cell(name):
    torch.manual_seed(0)
    model = MultiTCNN(CONFIGS[name]).eval()
    heights = torch.randn(1, 70, 83) * 0.1
    with torch.no_grad():
        full = model(heights)[0]  # (16, 26, 39)
        patches = heights[0].unfold(0, 45, 1).unfold(1, 45, 1).reshape(-1, 45, 45)
        per_patch = model(patches)[:, :, 0, 0]
    torch.testing.assert_close(full.reshape(16, -1).T, per_patch, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("name", CONFIGS)
def test_multiply_adds_are_what_the_convolutions_compute(name):
    """macs_per_map (analytic) equals a count over the convolutions PyTorch actually runs."""
    cfg = CONFIGS[name]
    model = MultiTCNN(cfg).eval()
    counted = 0

    def count(module, _inputs, out):
        nonlocal counted
        k = module.kernel_size[0] * module.kernel_size[1]
        counted += out[0].numel() * module.in_channels // module.groups * k

    hooks = [m.register_forward_hook(count) for m in model.modules() if isinstance(m, nn.Conv2d)]
    with torch.no_grad():
        model(torch.zeros(1, 97, 120))
    for h in hooks:
        h.remove()
    encoding = 8 * 9 * 95 * 118  # the fixed 3x3 difference convolution (a functional conv)
    assert macs_per_map(cfg, 97, 120) == counted + encoding
    # per output cell on a large map it tends to macs_per_cell (the edges' extra cells vanish)
    assert macs_per_map(cfg, 4044, 4044) / 4000**2 == pytest.approx(macs_per_cell(cfg), rel=0.025)


def test_the_cheaper_students_need_at_most_60_percent_of_v01s_multiply_adds():
    """Per output cell, v0.1 costs what its layers say: each convolution's input channels per
    group x output channels x kernel cells, plus the encoding's fixed 3 x 3 differences (8
    directions); the cheaper students at most 60 % of that."""
    model = MultiTCNN(CONFIGS["v0.1"])
    layers = [m for m in model.modules() if isinstance(m, nn.Conv2d)]
    from_layers = sum(
        m.in_channels // m.groups * m.out_channels * m.kernel_size[0] * m.kernel_size[1]
        for m in layers
    )
    v01 = macs_per_cell(CONFIGS["v0.1"])
    assert v01 == from_layers + 8 * 9
    assert macs_per_cell(CONFIGS["b1-h3510"]) <= 0.6 * v01
    assert macs_per_cell(CONFIGS["d6"]) <= 0.6 * v01


def test_pairwise_softmax_per_direction():
    logits = torch.randn(3, 16, 2, 2)
    p = traversable_probability(logits)
    assert p.shape == (3, 8, 2, 2)
    expected = torch.sigmoid(logits[:, 0] - logits[:, 1])
    torch.testing.assert_close(p[:, 0], expected)


def directional_feature(crops: torch.Tensor) -> torch.Tensor:
    """(B, 8): height 5 cells away in direction k minus the centre height (direction-aware)."""
    c = crops.shape[-1] // 2
    return torch.stack(
        [crops[:, c + 5 * dr, c + 5 * dc] - crops[:, c, c] for dr, dc in NEIGHBOUR_STEPS], 1
    )


@pytest.mark.parametrize("seed", range(6))
def test_augmentation_moves_soft_labels_with_the_terrain(seed):
    crops = torch.randn(4, 45, 45)
    soft = directional_feature(crops)
    x, s = augment(crops, soft, torch.Generator().manual_seed(seed))
    torch.testing.assert_close(s, directional_feature(x))
    assert s.shape == (4, NUM_DIRECTIONS)


def test_distillation_refuses_to_start_without_a_teacher(tmp_path):
    with pytest.raises(MtrmapError, match="no trained teacher"):
        require_teacher(tmp_path / "missing")


def test_fill_small_holes_and_unknown_propagation():
    from mtrmap.mapping.mtrmapper import fill_small_holes, receptive_field_unknown

    h = np.zeros((100, 100), np.float32)
    h[30, 30] = np.nan
    h[5:20, 40:55] = np.nan
    filled, mask = fill_small_holes(h, 4)
    assert mask[30, 30] and not mask[10, 45] and np.isnan(filled[10, 45])
    unknown = receptive_field_unknown(np.isnan(filled))
    assert unknown[:22].all() and unknown[:, -22:].all()  # border
    assert unknown[30, 30] and unknown[35, 45] and not unknown[70, 30]


def directional_feature_map(crops: torch.Tensor, outputs: int) -> torch.Tensor:
    """(B, 8, S, S): the directional feature at every output cell of a crop."""
    half = RECEPTIVE_FIELD // 2
    maps = []
    for dr, dc in NEIGHBOUR_STEPS:
        a = crops[
            :, half + 5 * dr : half + 5 * dr + outputs, half + 5 * dc : half + 5 * dc + outputs
        ]
        maps.append(a - crops[:, half : half + outputs, half : half + outputs])
    return torch.stack(maps, dim=1)


@pytest.mark.parametrize("seed", range(6))
def test_augmentation_moves_soft_label_grids_with_the_terrain(seed):
    s = 16
    crops = torch.randn(3, RECEPTIVE_FIELD + s - 1, RECEPTIVE_FIELD + s - 1)
    x, soft = augment(crops, directional_feature_map(crops, s), torch.Generator().manual_seed(seed))
    torch.testing.assert_close(soft, directional_feature_map(x, s))


def test_kl_loss_is_zero_when_the_student_matches_and_ignores_unsupervised_cells():
    from mtrmap.train.distill import kl_loss

    p = torch.rand(2, 8, 4, 4) * 0.8 + 0.1
    logits = torch.stack([p.log(), (1 - p).log()], dim=2).reshape(2, 16, 4, 4)
    loss, agree = kl_loss(logits, p)
    assert float(loss) < 1e-5 and agree == 1.0
    masked = p.clone()
    masked[:, :, 0, 0] = float("nan")
    wrong = logits.clone()
    wrong[:, :, 0, 0] = 5.0
    assert float(kl_loss(wrong, masked)[0]) < 1e-5
    assert float(kl_loss(wrong, p)[0]) > 0.01


def test_augmentation_turns_loss_weights_with_the_label_grids():
    s, half = 16, RECEPTIVE_FIELD // 2
    crops = torch.randn(3, RECEPTIVE_FIELD + s - 1, RECEPTIVE_FIELD + s - 1)
    centre = crops[:, half : half + s, half : half + s]  # a per-cell scalar: turns with the crop
    for seed in range(6):
        gen = torch.Generator().manual_seed(seed)
        x, _, w = augment(crops, directional_feature_map(crops, s), gen, centre.clone())
        torch.testing.assert_close(w, x[:, half : half + s, half : half + s])


def lengthwise_grid(pairs: list[tuple[int, int]]) -> np.ndarray:
    """(1, 8, 1, n) soft labels: cell i traversable exactly toward the headings pairs[i]."""
    grid = np.full((1, NUM_DIRECTIONS, 1, len(pairs)), 0.1, np.float32)
    for i, pair in enumerate(pairs):
        grid[0, list(pair), 0, i] = 0.9
    return grid


def test_pattern_codes_are_the_same_up_to_turns_and_mirrors():
    from mtrmap.train.distill import pattern_codes

    grid = lengthwise_grid([(0, 4), (2, 6), (1, 5), (3, 7), (0, 1)])
    grid[0, 3, 0, 4] = np.nan
    code = pattern_codes(grid)[0, 0]
    assert code[0] == code[1]  # along x and along y: one quarter turn apart
    assert code[2] == code[3] != code[0]  # the diagonals are another pattern on a grid
    assert code[4] == -1  # unsupervised


def test_pattern_weights_lift_rare_patterns_with_mean_one_and_a_cap():
    from mtrmap.train.distill import pattern_weights

    grid = lengthwise_grid([(0, 4)] * 99 + [(1, 5)])  # one rare diagonal cell
    w = pattern_weights(grid, balance=0.5, cap=5.0)[0, 0]
    assert w[-1] > w[0] and np.isclose(w.mean(), 1.0, atol=0.05) and w.max() <= 5.0
    assert np.allclose(pattern_weights(grid, balance=0.0, cap=5.0), 1.0)


def test_kl_loss_weights_cells():
    from mtrmap.train.distill import kl_loss

    p = torch.full((1, 8, 2, 2), 0.8)
    logits = torch.stack([p.log(), (1 - p).log()], dim=2).reshape(1, 16, 2, 2)
    logits[:, :, 0, 0] = -5.0  # wrong at one cell
    weight = torch.ones(1, 2, 2)
    assert float(kl_loss(logits, p, weight)[0]) > 0.01
    weight[0, 0, 0] = 0.0
    assert float(kl_loss(logits, p, weight)[0]) < 1e-5


class KindTiles:
    """A dataset stand-in for crop sampling: two training tiles, left half 'flat', right
    half 'narrow_path'."""

    root = "kind-tiles"

    def __init__(self, side: int = 120):
        from types import SimpleNamespace

        from mtrmap.grid import ElevationMap

        self.tiles = [SimpleNamespace(index=i, split="train") for i in range(2)]
        self.kind_map = np.zeros((side, side), np.uint8)
        self.kind_map[:, side // 2 :] = 1
        self.emap = ElevationMap(0.04, (0.0, 0.0), heights=np.zeros((side, side), np.float32))

    def tile(self, index):
        return self.emap, self.kind_map, ("flat", "narrow_path")


def test_crop_kind_weights_choose_crop_centres_by_terrain_type():
    from mtrmap.train.distill import StudentConfig, distillation_crops

    ds = KindTiles()
    cfg = StudentConfig(crops_per_tile=300, crop_kind_weights={"flat": 0.0})
    crops = distillation_crops(ds, cfg, seed=0)
    centre_cols = crops["col0"] + cfg.crop_cells // 2
    assert len(centre_cols) == 600 and (ds.kind_map[0, centre_cols] == 1).all()
    uniform = distillation_crops(ds, StudentConfig(crops_per_tile=300), seed=0)
    assert (ds.kind_map[0, uniform["col0"] + cfg.crop_cells // 2] == 0).mean() > 0.3
    with pytest.raises(MtrmapError, match="not terrain types of this dataset"):
        distillation_crops(ds, StudentConfig(crop_kind_weights={"lava": 2.0}), seed=0)


def test_numpy_probabilities_match_the_sigmoid_also_far_in_the_tails():
    """The runtime's P (outputs.py) is the network's softmax pair in float32: to 1e-7 absolute
    and, for small P a planner may take the log of, to 1e-5 relative; never NaN or overflow."""
    from mtrmap.models.outputs import traversable_probability as numpy_probability

    d = np.array([-80.0, -30.0, -17.0, -5.0, -1e-3, 0.0, 1e-3, 5.0, 17.0, 30.0, 80.0])
    logits = np.zeros((16, 1, d.size), np.float32)
    logits[0, 0] = d  # heading 0: logit difference d; the other headings 0
    p = numpy_probability(logits)[0, 0].astype(np.float64)
    ref = 1 / (1 + np.exp(-d))
    assert np.isfinite(p).all() and np.abs(p - ref).max() < 1e-7
    assert (np.abs(p - ref) / ref)[d < 0].max() < 1e-5
    torch_p = traversable_probability(torch.from_numpy(logits[None]))[0, 0, 0].double().numpy()
    assert np.abs(p - torch_p).max() < 1e-7


def test_a_larger_robots_student_grows_its_last_dilation_and_reads_exactly_its_field():
    """The release head (3, 5, 10) grown to cover a 51-cell field (the Scout 2.0's at 0.04 m,
    mtrmap.robot.receptive_field_for): only the last dilation changes, to 13, and an output
    reads exactly its 51 x 51 window, mapped by MTrMapper with a 25-cell margin."""
    from mtrmap.grid import ElevationMap
    from mtrmap.mapping.mtrmapper import MTrMapper

    base = MultiTCNNConfig(residual_blocks=1, hdc_dilations=(3, 5, 10), mask_input=True)
    cfg = covering(base, 51)
    assert cfg.hdc_dilations == (3, 5, 13) and cfg.receptive_field == 51
    assert covering(base, 45) is base  # a robot the field covers keeps the preset's student
    model = MultiTCNN(cfg)
    torch.manual_seed(0)
    x = (torch.randn(1, 66, 66) * 0.1).requires_grad_()
    model(x)[0, :, 5, 5].sum().backward()
    rows, cols = torch.nonzero(x.grad[0].abs() > 0, as_tuple=True)
    assert (int(rows.min()), int(rows.max()), int(cols.min()), int(cols.max())) == (5, 55, 5, 55)
    from mtrmap.robots import HUNTER_SE_FILE, load_robot

    scout = load_robot(HUNTER_SE_FILE.with_name("scout_v2.yaml")).robot
    footprint = (scout.length_m, scout.width_m)
    mapper = MTrMapper.from_model(model.eval(), 0.04, footprint_m=footprint, mask_input=True)
    assert mapper.receptive_field == 51 and mapper.half == 25
    heights = np.random.default_rng(0).normal(0, 0.05, (70, 80)).astype(np.float32)
    trav = mapper.map(ElevationMap.from_array(heights, 0.04)).mtrmap.trav
    with torch.no_grad():  # the map's centre cell is the network on its own 51 x 51 window
        direct = traversable_probability(model(torch.from_numpy(heights[10:61, 15:66])[None]))
    assert np.allclose(trav[:, 35, 40], direct[0, :, 0, 0].numpy(), atol=1e-5)
    with pytest.raises(MtrmapError, match="at least 51 x 51"):
        mapper.map(ElevationMap.from_array(heights[:50, :60], 0.04))
    with pytest.raises(MtrmapError, match="without gaps"):
        covering(base, 81)  # the last dilation would exceed the 25-cell field before it
