"""Gradient encoding (docs/design.md §6): 8 neighbour height differences per cell, normalised.

For a (B, H, W) height patch, channel k of the (B, 8, H-2, W-2) output is
``(h(cell + step_k) - h(cell) - mu) / sigma`` with step_k the neighbour in direction k
(k * 45 deg counter-clockwise from +col), so the encoding is invariant to the absolute height.

``clip_m`` > 0 first limits every difference to [-clip_m, clip_m]: a one-cell jump beyond what
the robot could climb or drive off reads as a wall or a cliff of that height, whatever it is
(MultiTCNNConfig.grad_clip_m says why that helps the student).
"""

from __future__ import annotations

import torch
from torch import nn

# (drow, dcol) of the neighbour in direction k: +col is k = 0, +row is k = 2.
NEIGHBOUR_STEPS = ((0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1))
DEFAULT_SIGMA_M = 0.0641  # the paper's sigma: 6.41 cm


def differences(h: torch.Tensor) -> torch.Tensor:
    """(B, 1, H, W) -> (B, 8, H - 2, W - 2): channel k is h(cell + step_k) - h(cell), by slicing
    (exact, and a fraction of a 1-channel convolution's time; NaN where either is NaN)."""
    rows, cols = h.shape[-2:]
    centre = h[..., 1 : rows - 1, 1 : cols - 1]
    return torch.cat(
        [
            h[..., 1 + dr : rows - 1 + dr, 1 + dc : cols - 1 + dc] - centre
            for dr, dc in NEIGHBOUR_STEPS
        ],
        dim=1,
    )


class GradientEncoding(nn.Module):
    """(B, H, W) metres -> (B, 8, H - 2, W - 2) normalised neighbour differences.

    Always in fp32, even under bf16 autocast: heights need more than bf16's 8 mantissa bits.
    """

    def __init__(self, mu_m: float = 0.0, sigma_m: float = DEFAULT_SIGMA_M, clip_m: float = 0.0):
        super().__init__()
        self.register_buffer("mu", torch.tensor(float(mu_m)))
        self.register_buffer("sigma", torch.tensor(float(sigma_m)))
        self.clip_m = float(clip_m)  # not a buffer: checkpoints without it load unchanged

    def _clip(self, d: torch.Tensor) -> torch.Tensor:
        return d.clamp_(-self.clip_m, self.clip_m) if self.clip_m > 0 else d

    def forward(self, heights: torch.Tensor) -> torch.Tensor:
        h = heights.unsqueeze(1) if heights.dim() == 3 else heights  # (B, 1, H, W)
        with torch.autocast(h.device.type, enabled=False):
            # in place: a fresh (B, 8, H, W) tensor per step costs more than the arithmetic
            return self._clip(differences(h.float())).sub_(self.mu).div_(self.sigma)


class MaskedGradientEncoding(GradientEncoding):
    """(B, H, W) metres, NaN = unknown -> (B, 9, H - 2, W - 2): the 8 normalised differences and
    the known mask of the centre cell.

    What an unknown cell contributes: a difference whose centre or neighbour is unknown is 0,
    the encoding's mean (mu = 0 after normalisation), so an unknown neighbour neither fakes a
    step nor a slope; channel 8 (1 known, 0 unknown) tells the network which zeros are
    unknown. On a complete map channel 8 is all ones and channels 0-7 equal
    :class:`GradientEncoding`'s.
    """

    def forward(self, heights: torch.Tensor) -> torch.Tensor:
        h = heights.unsqueeze(1) if heights.dim() == 3 else heights  # (B, 1, H, W)
        with torch.autocast(h.device.type, enabled=False):
            h = h.float()
            # unknown -> mu, so 0 once normalised; replaced before the clip, as what a Clip
            # makes of NaN is left open by ONNX (its CPU runtime keeps them; others may not).
            # Not in place: the ONNX export rewrites masked_fill_ with a semantics warning.
            diffs = differences(h)
            diffs = diffs.masked_fill(torch.isnan(diffs), self.mu)
            diffs = self._clip(diffs).sub_(self.mu).div_(self.sigma)
            rows, cols = h.shape[-2:]
            known = (~torch.isnan(h[..., 1 : rows - 1, 1 : cols - 1])).float()
            return torch.cat([diffs, known], dim=1)


def neighbour_differences(heights) -> torch.Tensor:
    """Raw (unnormalised) differences, (B, 8, H-2, W-2) metres: for statistics."""
    return GradientEncoding(0.0, 1.0)(torch.as_tensor(heights, dtype=torch.float32))
