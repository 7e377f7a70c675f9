"""ONNX export of the student with dynamic height and width (needs PyTorch and ``onnx``:
``pip install 'mtrmap[train]'``); sessions of an export are :mod:`mtrmap.mapping.onnx_runtime`.

An export is written only
if ONNX Runtime's logits match PyTorch's to within :data:`MAX_LOGIT_DIFFERENCE` on a random
map. It carries the SHA-256 of the weights it was exported from (metadata :data:`WEIGHTS_KEY`),
and :func:`onnx_session` uses one only while the checkpoint's weights still have that hash.

Where exports live: ``mtrmap export`` writes where it is told (default ``CKPT/student.onnx``
for a run's checkpoint); the exports :func:`onnx_session` makes on its own go to the user
cache folder (``~/.cache/mtrmap/onnx``), never into a checkpoint, so mapping with the shipped
model never writes into the installed package.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from mtrmap.errors import MtrmapError, missing_extra
from mtrmap.fsutil import atomic_path
from mtrmap.mapping.onnx_runtime import (  # sessions need no torch; re-exported for callers
    ONNX_NAME,
    WEIGHTS_KEY,
    cached_export_path,
    cached_session,
    onnx_session,
    session_from_file,
)
from mtrmap.models.checkpoint import weights_sha256
from mtrmap.models.registry import load_model

__all__ = [
    "MAX_LOGIT_DIFFERENCE",
    "ONNX_NAME",
    "WEIGHTS_KEY",
    "cached_export_path",
    "cached_session",
    "export_model",
    "export_onnx",
    "onnx_session",
    "session_from_file",
]

MAX_LOGIT_DIFFERENCE = 1e-4  # largest |ONNX Runtime - PyTorch fp32| logit an export may have


def export_onnx(
    checkpoint: Path,
    path: Path | None = None,
    check_shape=(120, 150),
    max_logit_difference: float = MAX_LOGIT_DIFFERENCE,
) -> tuple[Path, float]:
    """Export the student at ``checkpoint`` to ONNX; returns (path, max |onnx - torch| logit).

    Raises:
        MtrmapError: when onnx / onnxruntime are missing, or when the exported model's logits
            differ from PyTorch's by more than ``max_logit_difference`` on a random
            ``check_shape`` map (then no file is written).
    """
    try:
        import onnx  # noqa: F401
    except ImportError as err:
        raise missing_extra("onnx", "train") from err
    model = load_model(checkpoint, "cpu")
    path = Path(path or Path(checkpoint) / ONNX_NAME)
    rng = np.random.default_rng(0)
    x = (rng.normal(size=(1, *check_shape)) * 0.1).astype(np.float32)
    if model.cfg.mask_input:  # check the unknown-cell path too
        x[rng.random(x.shape) < 0.2] = np.nan
    with atomic_path(path) as tmp:
        write_onnx(model, tmp)
        stamp_weights(tmp, weights_sha256(checkpoint))
        diff = max_difference(model, tmp, x)
        if not diff <= max_logit_difference:  # NaN fails too
            raise MtrmapError(
                f"the ONNX export of {checkpoint} differs from PyTorch by {diff:.2e} in a logit "
                f"(bound {max_logit_difference:.0e}), so it was not written: a bug of the "
                "exporter or of this ONNX Runtime version; map with --backend torch meanwhile"
            )
    return path, diff


def export_model(model: torch.nn.Module, path: Path) -> None:
    """Write ``model`` (a MultiTCNN) to ``path`` as ONNX, dynamic height and width, atomically
    (unchecked: :func:`export_onnx` checks an export against PyTorch)."""
    with atomic_path(Path(path)) as tmp:
        write_onnx(model, tmp)


def write_onnx(model: torch.nn.Module, path: Path) -> None:
    """``torch.onnx.export`` of a student with dynamic height and width (opset 17)."""
    dummy = torch.zeros(1, 64, 64)
    torch.onnx.export(
        model,
        (dummy,),
        str(path),
        input_names=["heights"],
        output_names=["logits"],
        dynamic_axes={"heights": {1: "height", 2: "width"}, "logits": {2: "out_h", 3: "out_w"}},
        opset_version=17,
        dynamo=False,
    )


def stamp_weights(path: Path, sha256: str) -> None:
    """Record in the ONNX file at ``path`` the SHA-256 of the weights it was exported from."""
    import onnx

    proto = onnx.load(str(path))
    entry = proto.metadata_props.add()
    entry.key, entry.value = WEIGHTS_KEY, sha256
    onnx.save(proto, str(path))


def max_difference(model: torch.nn.Module, onnx_path: Path, heights: np.ndarray) -> float:
    """Largest absolute logit difference between PyTorch and ONNX Runtime on ``heights``."""
    session = session_from_file(onnx_path, threads=0)
    with torch.no_grad():
        ref = model(torch.from_numpy(heights)).numpy()
    got = session.run(None, {"heights": heights})[0]
    return float(np.abs(ref - got).max())
