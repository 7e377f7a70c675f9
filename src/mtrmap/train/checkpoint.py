"""Writing self-describing checkpoints, and the training state for exact resume.

Reading them (metadata, weights) lives in :mod:`mtrmap.checkpoint`, below models and mapping.

CKPT/
  checkpoint.json     kind, model config, train config, epoch, step, metrics,
                      dataset manifest checksum, mtrmap version
  model.safetensors   weights (no pickle)
  state.pt            optimiser / scheduler / RNG state for exact resume
                      (tensors and plain containers, loaded with weights_only=True)
"""

from __future__ import annotations

import json
import pickle
import shutil
import tempfile
from pathlib import Path

import torch
from safetensors.torch import save_file

from mtrmap import __version__
from mtrmap.checkpoint import META, STATE, WEIGHTS
from mtrmap.errors import MtrmapError

# What torch.load(weights_only=True) raises for a damaged or foreign state.pt: RuntimeError (the
# zip reader: truncated, not a zip), EOFError (empty), pickle.UnpicklingError (garbage, or
# objects the safe unpickler refuses), KeyError / UnicodeDecodeError (garbage read as a legacy
# pickle), OSError (unreadable). Anything else is a bug and keeps its traceback.
DAMAGED_STATE_ERRORS = (
    RuntimeError,
    EOFError,
    pickle.UnpicklingError,
    KeyError,
    UnicodeDecodeError,
    OSError,
)


def save_checkpoint(
    path: Path, model: torch.nn.Module, meta: dict, state: dict | None = None
) -> None:
    """Write a checkpoint folder atomically (built beside it, then renamed into place)."""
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


def load_state(path: Path) -> dict | None:
    """The resume state (``state.pt``) of checkpoint ``path``; None when it has none."""
    state_path = Path(path) / STATE
    if not state_path.is_file():
        return None
    try:
        return torch.load(state_path, weights_only=True)
    except DAMAGED_STATE_ERRORS as err:
        raise MtrmapError(
            f"{state_path} is corrupt ({type(err).__name__}: {err}); resume from another "
            "checkpoint or start the run in a new --out"
        ) from err
