"""The model shipped inside the package (see ``pretrained/MODEL_CARD.md``)."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from mtrmap.errors import MtrmapError


def _folder(name: str) -> Path:
    return Path(str(resources.files("mtrmap").joinpath("pretrained", name)))


def pretrained_student() -> Path:
    """Checkpoint folder of the shipped student."""
    path = _folder("student")
    if not (path / "checkpoint.json").is_file():
        raise MtrmapError(
            "this installation has no shipped model (mtrmap/pretrained/student); pass --model "
            "CKPT, or train one with: mtrmap pipeline --preset release --out runs/release"
        )
    return path


def pretrained_teacher() -> Path:
    path = _folder("teacher")
    if not (path / "checkpoint.json").is_file():
        raise MtrmapError("this installation has no shipped teacher (mtrmap/pretrained/teacher)")
    return path
