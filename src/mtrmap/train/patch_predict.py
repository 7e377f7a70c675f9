"""The student on single patches: P(traversable) of dataset cells, for validation during
distillation (evaluation scores the student through its whole-tile MTrMap instead, as
``mtrmap map`` makes it).

A cell (tile, row, col) has the plain 45 x 45 crop centred on it as its student input, and
the student's 8 outputs for it as its prediction.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from mtrmap.data.dataset import Dataset
from mtrmap.data.patches import multi_patches
from mtrmap.grid import NUM_DIRECTIONS
from mtrmap.models.multitcnn import RECEPTIVE_FIELD, traversable_probability


def crops_for(ds: Dataset, cells: dict, size: int = RECEPTIVE_FIELD) -> np.ndarray:
    """(N, size, size) multi-directional crops centred on cells (tile_index, row, col)."""
    out = np.empty((len(cells["row"]), size, size), np.float32)
    for tile in np.unique(cells["tile_index"]):
        sel = cells["tile_index"] == tile
        out[sel] = multi_patches(ds.tile(int(tile))[0], cells["row"][sel], cells["col"][sel], size)
    return out


def student_probabilities(
    model: nn.Module, crops: np.ndarray, device, batch: int = 2048, precision: str = "fp32"
) -> np.ndarray:
    """(N, 8) P(traversable) of (N, 45, 45) crops (``precision`` bf16: bf16 convolutions)."""
    model.eval()
    out = []
    device = torch.device(device)
    with torch.no_grad(), torch.autocast(device.type, torch.bfloat16, enabled=precision == "bf16"):
        for s in range(0, len(crops), batch):
            logits = model(torch.as_tensor(crops[s : s + batch], device=device))
            out.append(traversable_probability(logits.float())[:, :, 0, 0].cpu().numpy())
    return np.concatenate(out) if out else np.zeros((0, NUM_DIRECTIONS), np.float32)
