"""Reading self-describing checkpoints: a folder with metadata and weights (safetensors).

CKPT/
  checkpoint.json     kind, model config, train config, epoch, step, metrics,
                      dataset manifest checksum, mtrmap version
  model.safetensors   weights (no pickle)
  state.pt            optimiser / scheduler / RNG state for exact resume (training only)

Inference (models, mapping, workflows) reads checkpoints through this module; writing them and
the resume state belong to :mod:`mtrmap.train.checkpoint`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file

from mtrmap.errors import MtrmapError

META, WEIGHTS, STATE = "checkpoint.json", "model.safetensors", "state.pt"


def read_meta(path: Path) -> dict[str, Any]:
    """The ``checkpoint.json`` of checkpoint folder ``path``."""
    path = Path(path)
    meta_path = path / META
    if not meta_path.is_file():
        raise MtrmapError(f"{path} is not an mtrmap checkpoint (no {META})")
    try:
        return json.loads(meta_path.read_text())
    except json.JSONDecodeError as err:
        raise MtrmapError(f"{meta_path} is corrupt ({err})") from err


def load_weights(path: Path, model: torch.nn.Module) -> None:
    """Load safetensors weights into ``model``; a mismatch is a clear error."""
    try:
        weights = load_file(Path(path) / WEIGHTS)
    except (SafetensorError, OSError) as err:
        raise MtrmapError(f"{path}/{WEIGHTS} is missing or corrupt ({err})") from err
    try:
        model.load_state_dict(weights, strict=True)
    except RuntimeError as err:
        raise MtrmapError(f"{path} holds weights for another model configuration: {err}") from err
