"""The engines that run the student: what :class:`~mtrmap.mapping.mtrmapper.MTrMapper` needs
from one, and the two it has (PyTorch, ONNX Runtime).

An engine turns heights into the student's logits; everything around that (the unknown policy,
blocks, calibration, memory checks) is the mapper's and the same for every engine.
"""

from __future__ import annotations

import contextlib
import importlib.util
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from mtrmap.hardware import native_bf16

if TYPE_CHECKING:  # PyTorch is for the torch engine only: the runtime install maps without it
    import torch


class InferenceEngine(Protocol):
    """Runs the student network on one block of heights.

    Attributes:
        name: "torch" or "onnx" (what ``--backend`` calls it).
        precision: "fp32" or "bf16" (the convolutions' arithmetic).
    """

    name: str
    precision: str

    def logits(self, heights: np.ndarray) -> np.ndarray:
        """(16, H - 44, W - 44) float32 logits of (1, H, W) float32 heights, NaN where unknown
        (a mask-input student reads them as such). May be a strided view."""
        ...


@dataclass
class OnnxEngine:
    """ONNX Runtime (fp32), the runtime install's only engine; threads are the session's."""

    session: Any  # onnxruntime.InferenceSession
    name: str = "onnx"
    precision: str = "fp32"

    def logits(self, heights: np.ndarray) -> np.ndarray:
        return self.session.run(None, {"heights": heights})[0][0]


@dataclass
class TorchEngine:
    """PyTorch on ``device``, fp32 or bf16 autocast, with ``threads`` intra-op threads while it
    runs (0 = the process's setting; the process's count is restored afterwards)."""

    model: torch.nn.Module
    device: str = "cpu"
    precision: str = "fp32"
    threads: int = 0
    name: str = "torch"

    def logits(self, heights: np.ndarray) -> np.ndarray:
        import torch

        device = torch.device(self.device)
        bf16 = self.precision == "bf16"
        autocast = torch.autocast(device.type, torch.bfloat16, enabled=bf16)
        with torch_threads(self.threads), torch.no_grad(), autocast:
            out = self.model(torch.from_numpy(heights).to(device)).float().cpu()
            # the network computes channels-last; a channel-major copy (torch's is slow for 16
            # channels: ~10 ms at 20 m) is left to the probabilities' one strided pass
            return out.permute(0, 2, 3, 1).numpy()[0].transpose(2, 0, 1)


def torch_installed() -> bool:
    """Whether PyTorch is importable (the ``train`` extra); the runtime install has only ONNX
    Runtime."""
    return importlib.util.find_spec("torch") is not None


def bf16_is_fast(device: str) -> bool:
    """Whether bf16 convolutions run natively on ``device`` (not emulated, which is slower)."""
    import torch

    device = torch.device(device)
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    return native_bf16()


@contextlib.contextmanager
def torch_threads(threads: int) -> Iterator[None]:
    """Run the block with ``threads`` torch intra-op threads and restore the process's count
    afterwards; 0 leaves torch's setting alone."""
    import torch

    before = torch.get_num_threads()
    if not threads or threads == before:
        yield
        return
    torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)
