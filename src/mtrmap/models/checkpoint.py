"""Reading self-describing checkpoints: a folder with metadata and weights (safetensors).

CKPT/
  checkpoint.json     kind, model config, train config, epoch, step, metrics,
                      dataset manifest checksum, mtrmap version, and ``files_sha256``:
                      {file name: SHA-256 hex} of the files below, as saved
  model.safetensors   weights (no pickle)
  state.pt            optimiser / scheduler / RNG state for exact resume (training only)

Inference (models, mapping, workflows) reads checkpoints through this module; writing them and
the resume state belong to :mod:`mtrmap.train.checkpoint`. Weights are read once, checked
against the SHA-256 their ``checkpoint.json`` recorded, and parsed from those same bytes, so a
flipped bit is an error instead of a silently wrong map. A checkpoint saved before the field
existed is loaded unchecked; the shipped ones carry it.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mtrmap.errors import MtrmapError, missing_extra

if TYPE_CHECKING:  # the runtime install reads checkpoint.json and checksums without torch
    import torch

META, WEIGHTS, STATE = "checkpoint.json", "model.safetensors", "state.pt"
FILES_SHA256 = "files_sha256"  # checkpoint.json key: {file name: SHA-256 hex}
_SHIPPED = Path(__file__).resolve().parents[1] / "pretrained"


def sha256_hex(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def read_meta(path: Path) -> dict[str, Any]:
    """The ``checkpoint.json`` of checkpoint folder ``path``."""
    path = Path(path)
    meta_path = path / META
    if not meta_path.is_file():
        raise MtrmapError(f"{path} is not an mtrmap checkpoint (no {META})")
    try:
        meta = json.loads(meta_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise MtrmapError(f"{meta_path} is corrupt ({err})") from err
    if not isinstance(meta, dict):
        raise MtrmapError(f"{meta_path} is corrupt (a JSON object was expected)")
    return meta


def write_meta(path: Path, meta: dict[str, Any]) -> None:
    """Replace the ``checkpoint.json`` of checkpoint folder ``path`` atomically (a new entry
    such as the calibration or the baseline; the weights are untouched)."""
    from mtrmap.fsutil import atomic_write_bytes

    atomic_write_bytes(Path(path) / META, (json.dumps(meta, indent=2) + "\n").encode())


def recorded_sha256(meta: dict, name: str, where: Path) -> str | None:
    """The SHA-256 ``meta`` recorded for file ``name`` of checkpoint ``where``; None when it
    recorded none (a checkpoint saved before checksums were kept)."""
    table = meta.get(FILES_SHA256, {})
    if not isinstance(table, dict) or not isinstance(table.get(name, ""), str):
        raise MtrmapError(
            f"{where / META} is corrupt: {FILES_SHA256} must map file names to SHA-256 hex"
        )
    return table.get(name)


def read_checked(path: Path, name: str, meta: dict | None = None) -> tuple[bytes, str]:
    """(bytes, SHA-256 hex) of file ``name`` of checkpoint ``path``, read once and checked
    against the checksum its ``checkpoint.json`` (or ``meta``) recorded."""
    path = Path(path)
    file = path / name
    try:
        data = file.read_bytes()
    except OSError as err:
        raise MtrmapError(f"{file} is missing or unreadable ({err})") from err
    got = sha256_hex(data)
    expected = recorded_sha256(read_meta(path) if meta is None else meta, name, path)
    if expected is not None and got != expected:
        raise MtrmapError(
            f"{file} is corrupt: its SHA-256 is {got[:16]}..., but {META} recorded "
            f"{expected[:16]}... when it was saved; {restore_advice(path)}"
        )
    return data, got


def restore_advice(path: Path) -> str:
    """What to do about a corrupt file of checkpoint ``path``."""
    if Path(path).resolve().is_relative_to(_SHIPPED):
        return (
            "the installed package is damaged: reinstall it (pip install --force-reinstall mtrmap)"
        )
    return (
        "restore it from a copy or download it again, retrain it, or use another checkpoint "
        "(a training run keeps RUN/best and RUN/last)"
    )


def weights_sha256(path: Path) -> str:
    """SHA-256 hex of checkpoint ``path``'s weights, checked against the recorded one: what
    caches of things made from the weights (ONNX exports, backend choices) are keyed by."""
    return read_checked(path, WEIGHTS)[1]


def load_state_dict(path: Path) -> dict[str, torch.Tensor]:
    """The checked weights of checkpoint ``path`` as {name: tensor} (CPU)."""
    return parse_weights(read_checked(path, WEIGHTS)[0], path)


def parse_weights(data: bytes, path: Path) -> dict[str, torch.Tensor]:
    """The tensors of safetensors bytes ``data`` read from checkpoint ``path``."""
    try:
        from safetensors import SafetensorError
        from safetensors.torch import load as load_safetensors
    except ImportError as err:
        raise missing_extra("torch", "train") from err
    try:
        return load_safetensors(data)
    except SafetensorError as err:
        raise MtrmapError(
            f"{Path(path) / WEIGHTS} is corrupt: not a readable safetensors file ({err}); "
            f"{restore_advice(path)}"
        ) from err


def load_weights(path: Path, model: torch.nn.Module) -> None:
    """Load the checked safetensors weights into ``model``; a mismatch is a clear error."""
    weights = load_state_dict(path)
    try:
        model.load_state_dict(weights, strict=True)
    except RuntimeError as err:
        raise MtrmapError(f"{path} holds weights for another model configuration: {err}") from err
