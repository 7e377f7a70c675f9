"""MultiTCNN, the fully convolutional student (DESIGN §6).

    heights (B, H, W)
      -> gradient encoding (B, 8, H-2, W-2)                      receptive field 3
      -> backbone: a 3x3 stem conv + residual blocks of 3x3 convs   (5 conv layers)
      -> HDC head: 3x3 convs with hybrid dilations (1, 2, 5, 1, 2, 5)
      -> 1x1 conv to 16 channels: (traversable, non-traversable) logits for k = 0..7
    output (B, 16, H-44, W-44); P(traversable in direction k) = softmax over channels 2k, 2k+1

No padding anywhere: every output cell sees exactly its 45 x 45 neighbourhood, so one 45 x 45
patch gives a 1 x 1 output and a whole map gives the map minus a 22-cell border, with the same
weights and the same numbers. Residual skips are centre-cropped to match.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from mtrmap.errors import MtrmapError
from mtrmap.grid import NUM_DIRECTIONS
from mtrmap.models.encoding import DEFAULT_SIGMA_M, GradientEncoding

RECEPTIVE_FIELD = 45


@dataclass(frozen=True)
class MultiTCNNConfig:
    """MultiTCNN hyper-parameters.

    Attributes:
        width: channels of every hidden layer (speed scales with width^2).
        residual_blocks: blocks of two 3x3 convs after the stem (stem + 2 blocks = 5 layers).
        hdc_dilations: dilations of the head's 3x3 convs (hybrid, no common factor > 1).
        grad_mu_m, grad_sigma_m: gradient-encoding normalisation (metres).
    """

    width: int = 16
    residual_blocks: int = 2
    hdc_dilations: tuple[int, ...] = (1, 2, 5, 1, 2, 5)
    grad_mu_m: float = 0.0
    grad_sigma_m: float = DEFAULT_SIGMA_M

    @property
    def receptive_field(self) -> int:
        convs = 1 + 2 * self.residual_blocks  # stem + blocks, dilation 1
        return 3 + 2 * convs + 2 * sum(self.hdc_dilations)  # encoding adds 2


def _crop(x: torch.Tensor, cells: int) -> torch.Tensor:
    """Remove ``cells`` from every side (the skip of an unpadded residual block)."""
    return x[..., cells:-cells, cells:-cells] if cells else x


class ResidualBlock(nn.Module):
    """Two unpadded 3x3 convs with a centre-cropped identity skip."""

    def __init__(self, width: int):
        super().__init__()
        self.conv1 = nn.Conv2d(width, width, 3)
        self.conv2 = nn.Conv2d(width, width, 3)
        self.act = nn.ReLU(inplace=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.conv2(self.act(self.conv1(x)))
        return self.act(y + _crop(x, 2))


class MultiTCNN(nn.Module):
    """(B, H, W) heights (m) -> (B, 16, H - 44, W - 44) logits, H, W >= 45."""

    def __init__(self, cfg: MultiTCNNConfig = MultiTCNNConfig()):
        super().__init__()
        if cfg.receptive_field != RECEPTIVE_FIELD:
            raise MtrmapError(
                f"MultiTCNN receptive field must be {RECEPTIVE_FIELD}, this config gives "
                f"{cfg.receptive_field}: adjust residual_blocks or hdc_dilations"
            )
        self.cfg = cfg
        w = cfg.width
        self.encode = GradientEncoding(cfg.grad_mu_m, cfg.grad_sigma_m)
        self.stem = nn.Sequential(nn.Conv2d(8, w, 3), nn.ReLU(inplace=True))
        self.blocks = nn.Sequential(*[ResidualBlock(w) for _ in range(cfg.residual_blocks)])
        head = []
        for d in cfg.hdc_dilations:
            head += [nn.Conv2d(w, w, 3, dilation=d), nn.ReLU(inplace=True)]
        self.hdc = nn.Sequential(*head)
        self.out = nn.Conv2d(w, 2 * NUM_DIRECTIONS, 1)

    def forward(self, heights: torch.Tensor) -> torch.Tensor:
        g = self.encode(heights)
        if not torch.onnx.is_in_onnx_export():
            g = g.contiguous(memory_format=torch.channels_last)  # oneDNN's fast layout on CPU
        return self.out(self.hdc(self.blocks(self.stem(g))))


def traversable_probability(logits: torch.Tensor) -> torch.Tensor:
    """(B, 16, h, w) logits -> (B, 8, h, w) P(traversable) per direction (pairwise softmax)."""
    b, _, h, w = logits.shape
    pairs = logits.reshape(b, NUM_DIRECTIONS, 2, h, w)
    return torch.softmax(pairs, dim=2)[:, :, 0]


def direction_log_probs(logits: torch.Tensor) -> torch.Tensor:
    """(B, 16, h, w) -> (B, 8, 2, h, w) log-probabilities, for the KL loss."""
    b, _, h, w = logits.shape
    return torch.log_softmax(logits.reshape(b, NUM_DIRECTIONS, 2, h, w), dim=2)
