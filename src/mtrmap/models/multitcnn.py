"""MultiTCNN, the fully convolutional student (docs/design.md §6).

    heights (B, H, W)
      -> gradient encoding (B, 8, H-2, W-2)                      receptive field 3
      -> backbone: a 3x3 stem conv + residual blocks of two 3x3 convs
      -> HDC head: 3x3 convs with hybrid dilations (default 1, 2, 5, 1, 2, 5)
      -> 1x1 conv to 16 channels: (traversable, non-traversable) logits for k = 0..7
    output (B, 16, H-44, W-44); P(traversable in direction k) = softmax over channels 2k, 2k+1

No padding anywhere: every output cell sees exactly its 45 x 45 neighbourhood, so one 45 x 45
patch gives a 1 x 1 output and a whole map gives the map minus a 22-cell border, with the same
weights and the same numbers. Residual skips are centre-cropped to match.

Cost is counted in multiply-adds per output cell (:func:`macs_per_cell`): every hidden 3 x 3
layer is a dense conv (``groups = 1``, 9 w^2 MACs) or a grouped 3 x 3 conv followed by a 1 x 1
conv that mixes the groups (``groups = g``: 9 w^2 / g + w^2; ``g = width`` is depthwise
separable). Dense convs with a width that is a multiple of the CPU's vector length (16 fp32
lanes on AVX-512, 8 on AVX2) are what oneDNN and ONNX Runtime run closest to peak.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import torch
from torch import nn

from mtrmap.errors import MtrmapError
from mtrmap.grid import NUM_DIRECTIONS
from mtrmap.models.encoding import DEFAULT_SIGMA_M, GradientEncoding, MaskedGradientEncoding
from mtrmap.models.outputs import RECEPTIVE_FIELD  # noqa: F401 (re-exported: the shipped student's)
from mtrmap.models.symmetry import SymmetricConv2d


@dataclass(frozen=True)
class MultiTCNNConfig:
    """MultiTCNN hyper-parameters.

    Attributes:
        width: channels of every hidden layer (cost scales with width^2).
        residual_blocks: blocks of two 3x3 convs (dilation 1) after the stem.
        hdc_dilations: dilations of the head's 3x3 convs (hybrid: no common factor > 1, and
            each at most the receptive field before it, so the head leaves no gaps).
        groups: groups of every hidden 3x3 conv after the stem; > 1 adds a 1x1 conv after
            each to mix the groups (``groups == width``: depthwise separable).
        grad_mu_m, grad_sigma_m: gradient-encoding normalisation (metres).
        grad_clip_m: > 0 limits every neighbour difference to +-grad_clip_m before it is
            normalised (0: no limit, the paper's encoding). Nothing of the robot is higher
            than 0.68 m, so a one-cell jump taller than that meets the same body. Driven
            probes (``benchmarks/sim_limits.py --jumps``): from 0.8 to 1.0, 1.5 and 2.0 m,
            3-7 of 153 labels still change per height, as many as from 0.6 to 0.8 m, with
            nothing more of the robot touching the wall: integration noise. Unclipped, a
            1 m wall is an input 16 sigma out that the student meets in few crops, and it
            loses 1 m high raised paths that the teacher gets right (README, "Raised
            paths").
        mask_input: read NaN heights as unknown: the encoding zeroes every difference that
            touches an unknown cell and adds the known mask as a 9th channel
            (:class:`~mtrmap.models.encoding.MaskedGradientEncoding`), so the student maps
            robot-made maps with gaps. False: the paper's input (NaN-free heights only).
        symmetric: tie the weights of every layer so that the 8 outputs commute exactly with
            the square's 8 symmetries (quarter turns k -> k + 2, mirrors k -> -k;
            :mod:`~mtrmap.models.symmetry`); the width must be a multiple of 8 (hidden
            channels are width / 8 fields of the group) and ``groups`` 1. Same cost per cell.

    The receptive field is 3 + 2 * (sum of the dilations of all 3x3 convs): 45 for the
    shipped student; a larger robot's student needs more (:func:`covering`).
    """

    width: int = 16
    residual_blocks: int = 2
    hdc_dilations: tuple[int, ...] = (1, 2, 5, 1, 2, 5)
    groups: int = 1
    grad_mu_m: float = 0.0
    grad_sigma_m: float = DEFAULT_SIGMA_M
    grad_clip_m: float = 0.0
    mask_input: bool = False
    symmetric: bool = False

    def __post_init__(self):
        if self.width < 1 or self.residual_blocks < 0 or min(self.hdc_dilations, default=1) < 1:
            raise MtrmapError(
                f"MultiTCNN needs width >= 1, residual_blocks >= 0 and dilations >= 1, got {self}"
            )
        if self.groups < 1 or self.width % self.groups:
            raise MtrmapError(
                f"MultiTCNN groups must divide width ({self.width}), got {self.groups}"
            )
        if self.grad_clip_m < 0:
            raise MtrmapError(f"MultiTCNN grad_clip_m must be >= 0 (0 = no limit), got {self}")
        if self.symmetric and (self.width % 8 or self.groups != 1):
            raise MtrmapError(
                f"a symmetric MultiTCNN needs a width that is a multiple of 8 and groups 1, "
                f"got width {self.width}, groups {self.groups}"
            )

    @property
    def dilations(self) -> tuple[int, ...]:
        """Dilation of every 3x3 conv in order: stem, residual blocks, HDC head."""
        return (1,) + (1,) * (2 * self.residual_blocks) + tuple(self.hdc_dilations)

    @property
    def receptive_field(self) -> int:
        return 3 + 2 * sum(self.dilations)  # the encoding's 3 x 3 difference adds 2


def _crop(x: torch.Tensor, cells: int) -> torch.Tensor:
    """Remove ``cells`` from every side (the skip of an unpadded residual block)."""
    return x[..., cells:-cells, cells:-cells] if cells else x


def conv3x3(width: int, dilation: int, groups: int, symmetric: bool = False) -> nn.Module:
    """An unpadded width -> width 3x3 conv: dense, grouped followed by a 1x1 mix, or dense
    with weights tied by the square's symmetries (``symmetric``: width / 8 regular fields)."""
    if symmetric:
        fields = ("regular",) * (width // 8)
        return SymmetricConv2d(fields, fields, 3, dilation=dilation)
    if groups == 1:
        return nn.Conv2d(width, width, 3, dilation=dilation)
    return nn.Sequential(
        nn.Conv2d(width, width, 3, dilation=dilation, groups=groups), nn.Conv2d(width, width, 1)
    )


class ResidualBlock(nn.Module):
    """Two unpadded 3x3 convs with a centre-cropped identity skip."""

    def __init__(self, width: int, groups: int = 1, symmetric: bool = False):
        super().__init__()
        self.conv1 = conv3x3(width, 1, groups, symmetric)
        self.conv2 = conv3x3(width, 1, groups, symmetric)
        self.act = nn.ReLU(inplace=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.conv2(self.act(self.conv1(x)))
        return self.act(y + _crop(x, 2))


def input_channels(cfg: MultiTCNNConfig) -> int:
    """Channels of the encoding the stem reads: 8 differences, plus the known mask."""
    return 8 + int(cfg.mask_input)


class MultiTCNN(nn.Module):
    """(B, H, W) heights (m) -> (B, 16, H - F + 1, W - F + 1) logits, H, W >= F, the receptive
    field (45 for the shipped student; NaN = unknown with ``mask_input``; otherwise the heights
    must be NaN-free)."""

    def __init__(self, cfg: MultiTCNNConfig = MultiTCNNConfig()):
        super().__init__()
        self.cfg = cfg
        w, g, sym = cfg.width, cfg.groups, cfg.symmetric
        encoding = MaskedGradientEncoding if cfg.mask_input else GradientEncoding
        self.encode = encoding(cfg.grad_mu_m, cfg.grad_sigma_m, cfg.grad_clip_m)
        # with ``symmetric`` the encoding's 8 differences follow the directions, the known mask
        # stays, hidden channels are width / 8 regular fields and the logits follow k
        fields = ("regular",) * (w // 8)
        if sym:
            stem = SymmetricConv2d(("directional",) + ("trivial",) * cfg.mask_input, fields, 3)
        else:
            stem = nn.Conv2d(input_channels(cfg), w, 3)
        self.stem = nn.Sequential(stem, nn.ReLU(inplace=True))
        self.blocks = nn.Sequential(*[ResidualBlock(w, g, sym) for _ in range(cfg.residual_blocks)])
        head = []
        for d in cfg.hdc_dilations:
            head += [conv3x3(w, d, g, sym), nn.ReLU(inplace=True)]
        self.hdc = nn.Sequential(*head)
        if sym:
            self.out = SymmetricConv2d(fields, ("directional_pairs",), 1)
        else:
            self.out = nn.Conv2d(w, 2 * NUM_DIRECTIONS, 1)

    def forward(self, heights: torch.Tensor) -> torch.Tensor:
        g = self.encode(heights)
        if not torch.onnx.is_in_onnx_export():
            g = g.contiguous(memory_format=torch.channels_last)  # oneDNN's fast layout on CPU
        return self.out(self.hdc(self.blocks(self.stem(g))))


def covering(cfg: MultiTCNNConfig, receptive_field: int) -> MultiTCNNConfig:
    """``cfg``, or ``cfg`` with its last head dilation grown so that its receptive field is at
    least ``receptive_field`` cells (a larger robot's, :func:`mtrmap.robot.receptive_field_for`).
    Only the last layer changes: the rest of the head keeps its gap-free pattern, and the last
    dilation may be at most the receptive field before it (no gaps) and must leave the
    dilations without a common factor (hybrid dilated convolution).

    Raises:
        MtrmapError: no last dilation gives it; give ``hdc_dilations`` by hand.
    """
    if cfg.receptive_field >= receptive_field:
        return cfg
    if not cfg.hdc_dilations:
        raise MtrmapError("a MultiTCNN without a dilated head cannot grow its receptive field")
    need = -(-(receptive_field - cfg.receptive_field) // 2)  # the last dilation grows by this
    head = list(cfg.hdc_dilations)
    before = 3 + 2 * (sum(cfg.dilations) - head[-1])
    for last in range(head[-1] + need, before + 1):
        if math.gcd(*head[:-1], last) == 1:
            return dataclasses.replace(cfg, hdc_dilations=(*head[:-1], last))
    raise MtrmapError(
        f"no last dilation of {tuple(head)} reaches a {receptive_field}-cell receptive field "
        f"without gaps; set student.model.hdc_dilations to a longer head"
    )


def macs_per_cell(cfg: MultiTCNNConfig) -> int:
    """Multiply-adds per output cell, counting every layer at one cell (an (H, W) map costs
    a little more per output cell, :func:`macs_per_map`, because early layers are larger)."""
    return sum(macs for macs, _ in _layer_costs(cfg))


def macs_per_map(cfg: MultiTCNNConfig, height: int, width: int) -> int:
    """Multiply-adds of one (height, width) map, every layer at its own (unpadded) size."""
    total, lost = 0, cfg.receptive_field - 1  # the output is this many cells smaller
    for macs, shrink in _layer_costs(cfg):  # shrink: cells the layer's input is larger by
        total += macs * max(height - lost + shrink, 0) * max(width - lost + shrink, 0)
    return total


def _layer_costs(cfg: MultiTCNNConfig) -> list[tuple[int, int]]:
    """(MACs per output position, extra cells of that layer's output over the final output)
    for every layer from the encoding to the 1x1 output."""
    w, g = cfg.width, cfg.groups
    hidden = 9 * w * w // g + (w * w if g > 1 else 0)
    extra = cfg.receptive_field - 1 - 2  # the encoding's output: this much larger than the final
    c = input_channels(cfg)
    encoding = 8 * 9 * (2 if cfg.mask_input else 1)  # differences (and which pairs are known)
    costs = [(encoding, extra)]  # the encoding: fixed 3x3 convs
    for i, d in enumerate(cfg.dilations):
        extra -= 2 * d
        costs.append((c * 9 * w if i == 0 else hidden, extra))
    costs.append((w * 2 * NUM_DIRECTIONS, 0))
    return costs


def traversable_probability(logits: torch.Tensor) -> torch.Tensor:
    """(B, 16, h, w) logits -> (B, 8, h, w) P(traversable) per direction (pairwise softmax)."""
    b, _, h, w = logits.shape
    pairs = logits.reshape(b, NUM_DIRECTIONS, 2, h, w)
    # softmax over a pair = sigmoid of the difference: the same numbers, and ~10x faster
    # than a softmax over a strided axis of size 2 on a whole map's output
    return torch.sigmoid(pairs[:, :, 0] - pairs[:, :, 1])


def direction_log_probs(logits: torch.Tensor) -> torch.Tensor:
    """(B, 16, h, w) -> (B, 8, 2, h, w) log-probabilities, for the KL loss."""
    b, _, h, w = logits.shape
    return torch.log_softmax(logits.reshape(b, NUM_DIRECTIONS, 2, h, w), dim=2)
