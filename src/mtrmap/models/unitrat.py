"""UniTraT, the transformer teacher (docs/design.md §6).

heights (B, P, P), P = patch_cells (27)
  -> gradient encoding (B, 8, P - 2, P - 2) [+ relative height (B, 1, P - 2, P - 2)]
  -> tokens: one per position (625, paper) or per k x k token patch ((25/k)^2)
  -> linear projection to D (128) + learnable positional embedding
  -> [traversability token] + tokens -> 3 pre-norm transformer encoder layers
  -> MLP head on the traversability token -> logits (B, 2): (traversable, non-traversable)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from mtrmap.errors import MtrmapError
from mtrmap.models.encoding import DEFAULT_SIGMA_M, GradientEncoding

TRAVERSABLE_CLASS = 0  # logits are (traversable, non-traversable)


@dataclass(frozen=True)
class UniTraTConfig:
    """UniTraT hyper-parameters.

    Attributes:
        patch_cells: side of the uni-directional input patch (cells).
        embed_dim, depth, heads, mlp_dim: transformer width, layers, attention heads, MLP width.
        token_patch: 1 = one token per position (paper); k > 1 = non-overlapping k x k token
            patches of the 25 x 25 encoding, a cheaper tokenisation for CPU training.
        dropout: dropout in the encoder layers.
        grad_mu_m, grad_sigma_m: gradient-encoding normalisation (metres).
        height_channel: also give every position its height relative to the patch's mean
            (clipped to +-``height_clip_m`` metres, then divided by ``height_scale_m``). The
            gradients hold the same information, but a k x k token sees only its own rise; how
            high one wheel stands above another 0.5 m away must otherwise be summed across
            tokens.
        height_scale_m, height_clip_m: normalisation and clip of that channel (metres).
    """

    patch_cells: int = 27
    embed_dim: int = 128
    depth: int = 3
    heads: int = 4
    mlp_dim: int = 256
    token_patch: int = 1
    dropout: float = 0.0
    grad_mu_m: float = 0.0
    grad_sigma_m: float = DEFAULT_SIGMA_M
    height_channel: bool = False
    height_scale_m: float = 0.25
    height_clip_m: float = 1.0

    def __post_init__(self) -> None:
        if (self.patch_cells - 2) % self.token_patch:
            raise MtrmapError(
                f"token_patch {self.token_patch} must divide the "
                f"{self.patch_cells - 2}-cell encoding"
            )
        if self.embed_dim % self.heads:
            raise MtrmapError("embed_dim must be a multiple of heads")
        if self.height_scale_m <= 0 or self.height_clip_m <= 0:
            raise MtrmapError(
                f"height_scale_m ({self.height_scale_m}) and height_clip_m "
                f"({self.height_clip_m}) must be > 0"
            )

    @property
    def channels(self) -> int:
        """Input features per position: 8 differences, and the relative height if asked."""
        return 9 if self.height_channel else 8

    @property
    def tokens(self) -> int:
        return ((self.patch_cells - 2) // self.token_patch) ** 2


class UniTraT(nn.Module):
    """Uni-directional traversability transformer: (B, P, P) heights -> (B, 2) logits, P the
    config's ``patch_cells``."""

    def __init__(self, cfg: UniTraTConfig = UniTraTConfig()):
        super().__init__()
        self.cfg = cfg
        k = cfg.token_patch
        self.encode = GradientEncoding(cfg.grad_mu_m, cfg.grad_sigma_m)
        self.project = nn.Linear(cfg.channels * k * k, cfg.embed_dim)
        self.trav_token = nn.Parameter(torch.zeros(1, 1, cfg.embed_dim))
        self.position = nn.Parameter(torch.zeros(1, cfg.tokens + 1, cfg.embed_dim))
        layer = nn.TransformerEncoderLayer(
            cfg.embed_dim,
            cfg.heads,
            cfg.mlp_dim,
            cfg.dropout,
            activation="gelu",
            batch_first=True,
            norm_first=True,
        )
        self.encoder = nn.TransformerEncoder(layer, cfg.depth, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(cfg.embed_dim)
        self.head = nn.Sequential(
            nn.Linear(cfg.embed_dim, cfg.embed_dim), nn.GELU(), nn.Linear(cfg.embed_dim, 2)
        )
        nn.init.trunc_normal_(self.position, std=0.02)
        nn.init.trunc_normal_(self.trav_token, std=0.02)

    def tokens(self, heights: torch.Tensor) -> torch.Tensor:
        """(B, P, P) -> (B, T, C k^2) token features, C = ``cfg.channels``."""
        g = self.encode(heights)  # (B, 8, P - 2, P - 2)
        if self.cfg.height_channel:
            g = torch.cat([g, self.relative_height(heights)], dim=1)
        k = self.cfg.token_patch
        if k == 1:
            return g.flatten(2).transpose(1, 2)
        patches = nn.functional.unfold(g, kernel_size=k, stride=k)  # (B, C k^2, T)
        return patches.transpose(1, 2)

    def relative_height(self, heights: torch.Tensor) -> torch.Tensor:
        """(B, P, P) metres -> (B, 1, P - 2, P - 2): the inner cells' height above the inner
        mean, scaled and clipped (fp32; invariant to the absolute height like the gradients)."""
        with torch.autocast(heights.device.type, enabled=False):
            inner = heights.float()[:, None, 1:-1, 1:-1]
            rel = inner - inner.mean(dim=(2, 3), keepdim=True)
            clip = self.cfg.height_clip_m
            return rel.clamp(-clip, clip) / self.cfg.height_scale_m

    def forward(self, heights: torch.Tensor) -> torch.Tensor:
        x = self.project(self.tokens(heights))
        x = torch.cat([self.trav_token.expand(x.shape[0], -1, -1), x], dim=1) + self.position
        x = self.encoder(x)
        return self.head(self.norm(x[:, 0]))


def predict_traversable(
    model: nn.Module, patches: np.ndarray, device, batch: int = 1024
) -> np.ndarray:
    """(N,) P(traversable) of a UniTraT for (N, P, P) uni-directional patches, batched, no
    grad."""
    model.eval()
    out = []
    with torch.no_grad():
        for s in range(0, len(patches), batch):
            x = torch.as_tensor(patches[s : s + batch], device=device)
            out.append(torch.softmax(model(x).float(), dim=1)[:, TRAVERSABLE_CLASS].cpu().numpy())
    return np.concatenate(out) if out else np.zeros(0, np.float32)
