import numpy as np
import pytest
import torch

from mtrmap.errors import MtrmapError
from mtrmap.grid import NUM_DIRECTIONS
from mtrmap.models.encoding import NEIGHBOUR_STEPS
from mtrmap.models.multitcnn import (
    RECEPTIVE_FIELD,
    MultiTCNN,
    MultiTCNNConfig,
    traversable_probability,
)
from mtrmap.train.distill import augment, require_teacher


def test_receptive_field_is_exactly_45():
    model = MultiTCNN()
    assert model.cfg.receptive_field == RECEPTIVE_FIELD
    assert model(torch.zeros(2, 45, 45)).shape == (2, 16, 1, 1)
    # the input cells that influence output cell (5, 5) are exactly its 45 x 45 window
    torch.manual_seed(0)
    x = (torch.randn(1, 60, 60) * 0.1).requires_grad_()
    model(x)[0, :, 5, 5].sum().backward()
    rows, cols = torch.nonzero(x.grad[0].abs() > 0, as_tuple=True)
    assert (int(rows.min()), int(rows.max()), int(cols.min()), int(cols.max())) == (5, 49, 5, 49)
    with pytest.raises(MtrmapError, match="receptive field"):
        MultiTCNN(MultiTCNNConfig(hdc_dilations=(1, 2, 3)))


def test_map_output_equals_patch_output_cell_for_cell():
    torch.manual_seed(0)
    model = MultiTCNN().eval()
    heights = torch.randn(1, 70, 83) * 0.1
    with torch.no_grad():
        full = model(heights)[0]  # (16, 26, 39)
        patches = heights[0].unfold(0, 45, 1).unfold(1, 45, 1).reshape(-1, 45, 45)
        per_patch = model(patches)[:, :, 0, 0]
    torch.testing.assert_close(full.reshape(16, -1).T, per_patch, atol=1e-5, rtol=1e-5)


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
