"""Exact symmetry of the square (the dihedral group D4) for convolutions, by weight tying.

The physics of a left-right symmetric robot on a grid is unchanged by the square's 8
symmetries: a quarter turn of the terrain moves direction k to k + 2, a mirror across the rows
moves k to -k (docs/design.md §2). A student whose every layer commutes with these symmetries gives
exactly the same 8 maps for a turned or mirrored terrain, turned and mirrored; no amount of
augmentation guarantees that.

Construction (plain PyTorch, exports to ONNX as ordinary convolutions): each symmetry is an
integer 2 x 2 matrix ``A`` acting on (row, col) offsets, and every channel of a layer belongs to
a permutation representation of the group:

- ``directional``: 8 channels indexed by a direction k; ``A`` sends k to the direction of
  ``A @ step_k`` (the gradient encoding's differences, the output logits);
- ``trivial``: a channel that does not move (the known mask);
- ``regular``: 8 channels indexed by the group elements; ``A`` sends ``g`` to ``A @ g``
  (the hidden fields: a hidden width of ``w`` holds ``w / 8`` such fields).

A kernel ``W[o, i, s]`` (s: kernel offset) commutes with the group when
``W[pi_out(A) o, pi_in(A) i, sigma(A) s] = W[o, i, s]`` for every ``A``. The layer keeps a free
weight ``psi`` and convolves with its projection onto those kernels, the group average
``W = mean_A psi[pi_out(A) o, pi_in(A) i, sigma(A) s]`` (bias likewise). The projection is
idempotent, so a stored projected weight loads back to itself, and a conv with the same width
costs exactly what the free one costs: the price is fewer free parameters (1/8 for regular
fields), not time.
"""

from __future__ import annotations

from functools import cache

import numpy as np
import torch
from torch import nn

from mtrmap.models.encoding import NEIGHBOUR_STEPS

# The 8 symmetries of the square as (row, col) matrices: quarter turns R^q (R sends step_0 =
# +col to step_2 = +row, i.e. k -> k + 2) and the same followed by the mirror M (row -> -row,
# i.e. k -> -k).
_R = np.array([[0, 1], [-1, 0]])
_M = np.array([[-1, 0], [0, 1]])
GROUP: tuple[np.ndarray, ...] = tuple(
    np.linalg.matrix_power(_R, q) @ (_M if m else np.eye(2, dtype=int))
    for m in (0, 1)
    for q in range(4)
)
ORDER = len(GROUP)  # 8


def _index_of(matrices, a: np.ndarray) -> int:
    return next(i for i, b in enumerate(matrices) if np.array_equal(a, b))


@cache
def direction_permutations() -> np.ndarray:
    """(8, 8) int: row A sends direction k to ``perm[A, k]``."""
    steps = [np.array(s) for s in NEIGHBOUR_STEPS]
    return np.array([[_index_of(steps, a @ s) for s in steps] for a in GROUP])


@cache
def regular_permutations() -> np.ndarray:
    """(8, 8) int: row A sends group element g to ``A @ g``."""
    return np.array([[_index_of(GROUP, a @ g) for g in GROUP] for a in GROUP])


@cache
def kernel_permutations(size: int) -> np.ndarray:
    """(8, size * size) int: row A sends the flat offset s of a size x size kernel to A @ s."""
    r = size // 2
    offsets = [np.array((dr, dc)) for dr in range(-r, r + 1) for dc in range(-r, r + 1)]
    return np.array([[_index_of(offsets, a @ o) for o in offsets] for a in GROUP])


def channel_permutations(kinds: tuple[str, ...]) -> np.ndarray:
    """(8, C) int for a layer whose channels are blocks of the given kinds, in order:
    ``"directional"`` (8), ``"regular"`` (8), ``"trivial"`` (1) or ``"directional_pairs"`` (16:
    channel 2k + c follows direction k)."""
    blocks, start = [], 0
    for kind in kinds:
        if kind == "trivial":
            p = np.zeros((ORDER, 1), dtype=int)
        elif kind == "directional":
            p = direction_permutations()
        elif kind == "regular":
            p = regular_permutations()
        elif kind == "directional_pairs":  # channel 2k + c, c = 0, 1 (the output logits)
            d = direction_permutations()
            p = np.stack([2 * d, 2 * d + 1], axis=2).reshape(ORDER, 2 * d.shape[1])
        else:
            raise ValueError(f"unknown channel kind {kind!r}")
        blocks.append(p + start)
        start += p.shape[1]
    return np.concatenate(blocks, axis=1)


def symmetric_weight(psi: torch.Tensor, perm_out, perm_in, perm_kernel) -> torch.Tensor:
    """Group average of a (O, I, k, k) kernel: the nearest kernel that commutes with D4."""
    o, i, kh, kw = psi.shape
    flat = psi.reshape(o, i, kh * kw)
    total = torch.zeros_like(flat)
    for a in range(ORDER):
        total = total + flat[perm_out[a]][:, perm_in[a]][:, :, perm_kernel[a]]
    return (total / ORDER).reshape(o, i, kh, kw)


class SymmetricConv2d(nn.Conv2d):
    """An unpadded conv whose kernel commutes with the square's 8 symmetries.

    ``in_kinds`` / ``out_kinds`` name the channel blocks (:func:`channel_permutations`). The
    stored ``weight`` / ``bias`` are free; the forward pass uses their projection. In
    inference (no autograd) the projection is computed once per weight version.
    """

    def __init__(
        self,
        in_kinds: tuple[str, ...],
        out_kinds: tuple[str, ...],
        kernel_size: int,
        dilation: int = 1,
    ):
        p_in, p_out = channel_permutations(in_kinds), channel_permutations(out_kinds)
        super().__init__(p_in.shape[1], p_out.shape[1], kernel_size, dilation=dilation)
        self.register_buffer("perm_in", torch.as_tensor(p_in), persistent=False)
        self.register_buffer("perm_out", torch.as_tensor(p_out), persistent=False)
        kernel = torch.as_tensor(kernel_permutations(kernel_size))
        self.register_buffer("perm_kernel", kernel, persistent=False)
        self._cached: tuple | None = None
        # every kernel entry is tied to 8 others (at least one side is regular), and their
        # average has 1/8 of the variance: scale the free init so the projected kernel keeps
        # PyTorch's (Kaiming-uniform) scale, and start inside the tied subspace
        with torch.no_grad():
            self.weight.mul_(ORDER**0.5)
        self.project_()

    def projected(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(weight, bias) as the forward pass uses them. In eval mode without autograd the
        projection is kept until the weights change (a new version or storage) or the module
        goes back to training; in training it is computed every call, so no optimiser, fused
        or not, can leave it stale."""
        cacheable = not self.training and not torch.is_grad_enabled()
        key = (self.weight._version, self.bias._version, self.weight.data_ptr())
        if cacheable and self._cached is not None and self._cached[0] == key:
            return self._cached[1]
        w = symmetric_weight(self.weight, self.perm_out, self.perm_in, self.perm_kernel)
        b = sum(self.bias[self.perm_out[a]] for a in range(ORDER)) / ORDER
        self._cached = (key, (w, b)) if cacheable else None
        return w, b

    def train(self, mode: bool = True):
        self._cached = None
        return super().train(mode)

    def _load_from_state_dict(self, *args, **kwargs):
        self._cached = None
        super()._load_from_state_dict(*args, **kwargs)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        w, b = self.projected()
        return nn.functional.conv2d(x, w, b, dilation=self.dilation)

    def project_(self) -> None:
        """Replace the free weight by its projection (idempotent; the output is unchanged)."""
        with torch.no_grad():
            w, b = self.projected()
            self.weight.copy_(w)
            self.bias.copy_(b)
