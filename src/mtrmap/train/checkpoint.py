"""Writing self-describing checkpoints, and the training state for exact resume.

Reading them (metadata, weights) lives in :mod:`mtrmap.models.checkpoint`, below models and mapping.

CKPT/
  checkpoint.json     kind, model config, train config, epoch, step, metrics,
                      dataset manifest checksum, mtrmap version
  model.safetensors   weights (no pickle)
  state.pt            optimiser / scheduler / RNG state for exact resume
                      (tensors and plain containers, loaded with weights_only=True)

``checkpoint.json`` records the SHA-256 of both files (``files_sha256``); loading checks it.
"""

from __future__ import annotations

import io
import json
import pickle
import shutil
import tempfile
from pathlib import Path

import torch
from safetensors.torch import save as safetensors_bytes

from mtrmap import __version__
from mtrmap.errors import MtrmapError
from mtrmap.models.checkpoint import FILES_SHA256, META, STATE, WEIGHTS, read_checked, sha256_hex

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
    """Write a checkpoint folder atomically (built beside it, then renamed into place), with
    the SHA-256 of every file it writes recorded in its ``checkpoint.json``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    try:
        files = {WEIGHTS: weights_bytes(model)}
        if state is not None:
            files[STATE] = state_bytes(state)
        for name, data in files.items():
            (tmp / name).write_bytes(data)
        sums = {name: sha256_hex(data) for name, data in files.items()}
        text = json.dumps({**meta, FILES_SHA256: sums, "mtrmap_version": __version__}, indent=2)
        (tmp / META).write_text(text + "\n")
        _replace(tmp, path)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)


def weights_bytes(model: torch.nn.Module) -> bytes:
    """The safetensors file of ``model``'s weights (CPU, contiguous)."""
    weights = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    return safetensors_bytes(weights)


def state_bytes(state: dict) -> bytes:
    """``state`` as ``torch.save`` writes it."""
    buffer = io.BytesIO()
    torch.save(state, buffer)
    return buffer.getvalue()


def _replace(tmp: Path, path: Path) -> None:
    """Move the finished folder ``tmp`` onto ``path``, the old one out of the way first."""
    old = path.with_name(f".{path.name}.old")
    if path.exists():
        path.rename(old)
    tmp.rename(path)
    if old.exists():
        shutil.rmtree(old)


def load_state(path: Path) -> dict | None:
    """The resume state (``state.pt``) of checkpoint ``path``, checked against its recorded
    SHA-256; None when it has none."""
    state_path = Path(path) / STATE
    if not state_path.is_file():
        return None
    data, _ = read_checked(path, STATE)
    try:
        return torch.load(io.BytesIO(data), weights_only=True)
    except DAMAGED_STATE_ERRORS as err:
        raise MtrmapError(
            f"{state_path} is corrupt ({type(err).__name__}: {err}); resume from another "
            "checkpoint or start the run in a new --out"
        ) from err
