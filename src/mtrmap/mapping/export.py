"""ONNX export of the student with dynamic height and width, and an ONNX Runtime session.

ONNX Runtime is an optional extra (``pip install 'mtrmap[onnx]'``). The exported file sits in
the checkpoint folder as ``student.onnx`` and is checked against PyTorch on export.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from mtrmap.errors import missing_extra
from mtrmap.fsutil import atomic_path

ONNX_NAME = "student.onnx"


def export_onnx(
    checkpoint: Path, path: Path | None = None, check_shape=(120, 150)
) -> tuple[Path, float]:
    """Export the student at ``checkpoint`` to ONNX; returns (path, max |onnx - torch| logit)."""
    from mtrmap.models.registry import load_model

    try:
        import onnx  # noqa: F401
    except ImportError as err:
        raise missing_extra("onnx", "onnx") from err
    model = load_model(checkpoint, "cpu")
    path = Path(path or Path(checkpoint) / ONNX_NAME)
    export_model(model, path)
    x = (np.random.default_rng(0).normal(size=(1, *check_shape)) * 0.1).astype(np.float32)
    diff = max_difference(model, path, x)
    return path, diff


def export_model(model: torch.nn.Module, path: Path) -> None:
    """Write ``model`` (a MultiTCNN) to ``path`` as ONNX, dynamic height and width, atomically."""
    dummy = torch.zeros(1, 64, 64)
    with atomic_path(Path(path)) as tmp:
        torch.onnx.export(
            model,
            (dummy,),
            str(tmp),
            input_names=["heights"],
            output_names=["logits"],
            dynamic_axes={"heights": {1: "height", 2: "width"}, "logits": {2: "out_h", 3: "out_w"}},
            opset_version=17,
            dynamo=False,
        )


def max_difference(model: torch.nn.Module, onnx_path: Path, heights: np.ndarray) -> float:
    """Largest absolute logit difference between PyTorch and ONNX Runtime on ``heights``."""
    session = session_from_file(onnx_path, threads=0)
    with torch.no_grad():
        ref = model(torch.from_numpy(heights)).numpy()
    got = session.run(None, {"heights": heights})[0]
    return float(np.abs(ref - got).max())


def session_from_file(onnx_path: Path, threads: int = 0):
    """An ONNX Runtime CPU session of an exported student (``threads`` 0: its default)."""
    try:
        import onnxruntime as ort
    except ImportError as err:
        raise missing_extra("onnxruntime", "onnx") from err
    opts = ort.SessionOptions()
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    if threads:
        opts.intra_op_num_threads = threads
    return ort.InferenceSession(str(onnx_path), opts, providers=["CPUExecutionProvider"])


def onnx_session(checkpoint: Path, threads: int = 0):
    """An ONNX Runtime session of the checkpoint's student, exporting it first if needed."""
    path = Path(checkpoint) / ONNX_NAME
    if not path.is_file():
        try:
            path, _ = export_onnx(checkpoint)
        except OSError:  # a read-only checkpoint (the shipped one): export to a temp folder
            import tempfile

            path, _ = export_onnx(checkpoint, Path(tempfile.mkdtemp()) / ONNX_NAME)
    return session_from_file(path, threads)
