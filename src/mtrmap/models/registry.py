"""Building a model from a checkpoint's recorded config (no classes chosen by free strings)."""

from __future__ import annotations

from pathlib import Path

import torch

from mtrmap.config import from_dict
from mtrmap.errors import MtrmapError
from mtrmap.models.checkpoint import load_weights, read_meta
from mtrmap.models.multitcnn import MultiTCNN, MultiTCNNConfig
from mtrmap.models.unitrat import UniTraT, UniTraTConfig


def build_model(kind: str, model_cfg: dict) -> torch.nn.Module:
    if kind == "teacher":
        return UniTraT(from_dict(UniTraTConfig, model_cfg, where="teacher model"))
    if kind == "student":
        return MultiTCNN(from_dict(MultiTCNNConfig, model_cfg, where="student model"))
    raise MtrmapError(f"unknown checkpoint kind {kind!r} (expected teacher or student)")


def load_model(path: str | Path, device: str = "cpu") -> torch.nn.Module:
    """The model stored in checkpoint folder ``path``, in eval mode on ``device``."""
    path = Path(path)
    if not path.exists():
        raise MtrmapError(f"checkpoint {path} does not exist")
    meta = read_meta(path)
    model = build_model(meta.get("kind", "?"), meta.get("model", {}))
    load_weights(path, model)
    return model.to(device).eval()
