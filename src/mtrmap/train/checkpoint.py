"""Self-describing checkpoints: a folder with weights (safetensors), training state, metadata.

CKPT/
  checkpoint.json     kind, model config, train config, epoch, step, metrics,
                      dataset manifest checksum, mtrmap version
  model.safetensors   weights (no pickle)
  state.pt            optimiser / scheduler / RNG state for exact resume
                      (tensors and plain containers, loaded with weights_only=True)
"""

from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path
from typing import Any

import torch

from mtrmap import __version__
from mtrmap.errors import MtrmapError

META, WEIGHTS, STATE = "checkpoint.json", "model.safetensors", "state.pt"


def save_checkpoint(
    path: Path, model: torch.nn.Module, meta: dict, state: dict | None = None
) -> None:
    """Write a checkpoint folder atomically (built beside it, then renamed into place)."""
    from safetensors.torch import save_file

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    try:
        weights = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
        save_file(weights, tmp / WEIGHTS)
        if state is not None:
            torch.save(state, tmp / STATE)
        (tmp / META).write_text(
            json.dumps({**meta, "mtrmap_version": __version__}, indent=2) + "\n"
        )
        old = path.with_name(f".{path.name}.old")
        if path.exists():
            path.rename(old)
        tmp.rename(path)
        if old.exists():
            shutil.rmtree(old)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)


def read_meta(path: Path) -> dict[str, Any]:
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
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    try:
        weights = load_file(Path(path) / WEIGHTS)
    except (SafetensorError, OSError, FileNotFoundError) as err:
        raise MtrmapError(f"{path}/{WEIGHTS} is missing or corrupt ({err})") from err
    try:
        model.load_state_dict(weights, strict=True)
    except RuntimeError as err:
        raise MtrmapError(f"{path} holds weights for another model configuration: {err}") from err


def load_state(path: Path) -> dict | None:
    state_path = Path(path) / STATE
    if not state_path.is_file():
        return None
    try:
        return torch.load(state_path, weights_only=True)
    except Exception as err:  # torch raises several types for a damaged file
        raise MtrmapError(f"{state_path} is corrupt ({err})") from err
