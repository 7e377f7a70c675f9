"""Gradient encoding (DESIGN §6): 8 neighbour height differences per cell, normalised.

For a (B, H, W) height patch, channel k of the (B, 8, H-2, W-2) output is
``(h(cell + step_k) - h(cell) - mu) / sigma`` with step_k the neighbour in direction k
(k * 45 deg counter-clockwise from +col), so the encoding is invariant to the absolute height.
"""

from __future__ import annotations

import torch
from torch import nn

# (drow, dcol) of the neighbour in direction k: +col is k = 0, +row is k = 2.
NEIGHBOUR_STEPS = ((0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1))
DEFAULT_SIGMA_M = 0.0641  # the paper's sigma: 6.41 cm


def difference_kernels() -> torch.Tensor:
    """(8, 1, 3, 3) kernels with +1 at neighbour k and -1 at the centre."""
    kernels = torch.zeros(8, 1, 3, 3)
    for k, (dr, dc) in enumerate(NEIGHBOUR_STEPS):
        kernels[k, 0, 1 + dr, 1 + dc] = 1.0
        kernels[k, 0, 1, 1] = -1.0
    return kernels


class GradientEncoding(nn.Module):
    """(B, H, W) metres -> (B, 8, H - 2, W - 2) normalised neighbour differences.

    Computed as one fixed 3 x 3 convolution (each output is 1 * h_n - 1 * h_c, exact) and
    always in fp32, even under bf16 autocast: heights need more than bf16's 8 mantissa bits.
    """

    def __init__(self, mu_m: float = 0.0, sigma_m: float = DEFAULT_SIGMA_M):
        super().__init__()
        self.register_buffer("mu", torch.tensor(float(mu_m)))
        self.register_buffer("sigma", torch.tensor(float(sigma_m)))
        self.register_buffer("kernels", difference_kernels(), persistent=False)

    def forward(self, heights: torch.Tensor) -> torch.Tensor:
        h = heights.unsqueeze(1) if heights.dim() == 3 else heights  # (B, 1, H, W)
        with torch.autocast(h.device.type, enabled=False):
            diffs = nn.functional.conv2d(h.float(), self.kernels)
            return (diffs - self.mu) / self.sigma


class MaskedGradientEncoding(GradientEncoding):
    """(B, H, W) metres, NaN = unknown -> (B, 9, H - 2, W - 2): the 8 normalised differences and
    the known mask of the centre cell.

    What an unknown cell contributes: a difference whose centre or neighbour is unknown is 0,
    the encoding's mean (mu = 0 after normalisation), so an unknown neighbour neither fakes a
    step nor a slope; channel 8 (1 known, 0 unknown) tells the network which zeros are
    unknown. On a complete map channel 8 is all ones and channels 0-7 equal
    :class:`GradientEncoding`'s.
    """

    def __init__(self, mu_m: float = 0.0, sigma_m: float = DEFAULT_SIGMA_M):
        super().__init__(mu_m, sigma_m)
        neighbours = difference_kernels().clamp(min=0.0)  # +1 at neighbour k only
        self.register_buffer("neighbours", neighbours, persistent=False)

    def forward(self, heights: torch.Tensor) -> torch.Tensor:
        h = heights.unsqueeze(1) if heights.dim() == 3 else heights  # (B, 1, H, W)
        with torch.autocast(h.device.type, enabled=False):
            h = h.float()
            known = ~torch.isnan(h)
            h = torch.where(known, h, torch.zeros_like(h))
            k = known.float()
            diffs = (nn.functional.conv2d(h, self.kernels) - self.mu) / self.sigma
            centre = k[:, :, 1:-1, 1:-1]
            pair_known = nn.functional.conv2d(k, self.neighbours) * centre  # (B, 8, ...)
            return torch.cat([diffs * pair_known, centre], dim=1)


def neighbour_differences(heights) -> torch.Tensor:
    """Raw (unnormalised) differences, (B, 8, H-2, W-2) metres: for statistics."""
    return GradientEncoding(0.0, 1.0)(torch.as_tensor(heights, dtype=torch.float32))
