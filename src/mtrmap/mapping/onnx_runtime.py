"""ONNX Runtime sessions of a student checkpoint: the mapping backend of the runtime install
(no PyTorch). Exporting an ONNX file needs PyTorch and lives in :mod:`mtrmap.mapping.export`.

Which file a session comes from, in order:

1. ``CKPT/student.onnx``, the export shipped or written beside the checkpoint, when it was made
   from the checkpoint's current weights (ONNX metadata :data:`WEIGHTS_KEY` holds their
   SHA-256) and, where ``checkpoint.json`` records its own SHA-256, matches it;
2. an export of those weights in the user cache (``~/.cache/mtrmap/onnx``);
3. a new export into that cache, where PyTorch is installed.

Providers: ONNX Runtime's CPU provider by default; ``providers`` (``mtrmap map --providers``)
names others in order of preference, e.g. ``TensorrtExecutionProvider,CUDAExecutionProvider``
on a Jetson with NVIDIA's onnxruntime-gpu build.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from mtrmap.errors import MtrmapError
from mtrmap.fsutil import user_cache_dir
from mtrmap.models.checkpoint import FILES_SHA256, read_checked, read_meta, weights_sha256

ONNX_NAME = "student.onnx"
WEIGHTS_KEY = "mtrmap.weights_sha256"  # ONNX metadata: the weights an export was made from
DEFAULT_PROVIDERS = ("CPUExecutionProvider",)


def session_from_file(
    onnx: Path | bytes, threads: int = 0, providers: tuple[str, ...] | None = None
):
    """An ONNX Runtime session of an exported student (a path, or the file's bytes);
    ``threads`` 0: ONNX Runtime's default."""
    try:
        import onnxruntime as ort
    except ImportError as err:  # part of every install; missing only from a broken one
        raise MtrmapError(
            "ONNX Runtime is not installed, and mtrmap maps with it: pip install onnxruntime"
        ) from err
    providers = tuple(providers or DEFAULT_PROVIDERS)
    missing = [p for p in providers if p not in ort.get_available_providers()]
    if missing:
        raise MtrmapError(
            f"ONNX Runtime {ort.__version__} here has no {', '.join(missing)}; it has "
            f"{', '.join(ort.get_available_providers())} (CUDA and TensorRT come with the "
            "onnxruntime-gpu build, or NVIDIA's build on a Jetson)"
        )
    opts = ort.SessionOptions()
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    if threads:
        opts.intra_op_num_threads = threads
    model = onnx if isinstance(onnx, bytes) else str(onnx)
    return ort.InferenceSession(model, opts, providers=list(providers))


def cached_export_path(sha256: str) -> Path:
    """Where :func:`onnx_session` keeps its export of the weights with hash ``sha256``."""
    return user_cache_dir() / "onnx" / f"student-{sha256[:16]}.onnx"


def onnx_session(checkpoint: Path, threads: int = 0, providers: tuple[str, ...] | None = None):
    """An ONNX Runtime session of the checkpoint's student (see the module docstring).

    Raises:
        MtrmapError: a shipped export that fails its checksum; no usable export and no
            PyTorch to make one (names the extra to install).
    """
    checkpoint = Path(checkpoint)
    sha256 = weights_sha256(checkpoint)
    beside = _checked_beside(checkpoint)
    cached = cached_export_path(sha256)
    for source in (beside, cached):
        session = cached_session(source, sha256, threads, providers)
        if session is not None:
            return session
    try:
        from mtrmap.mapping.export import export_onnx
    except ImportError as err:
        raise MtrmapError(
            f"{checkpoint} has no ONNX export of its weights ({ONNX_NAME}), and making one "
            "needs PyTorch: install it with  pip install 'mtrmap[train]', or run mtrmap "
            "export where PyTorch is installed and copy the file beside the checkpoint"
        ) from err
    try:
        export_onnx(checkpoint, cached)
    except OSError:  # no writable cache (a read-only home): export to a temporary folder
        with tempfile.TemporaryDirectory(prefix="mtrmap-onnx-") as tmp:
            path, _ = export_onnx(checkpoint, Path(tmp) / ONNX_NAME)
            return session_from_file(path, threads, providers)  # holds the model in memory
    return session_from_file(cached, threads, providers)


def _checked_beside(checkpoint: Path) -> Path | bytes:
    """``CKPT/student.onnx``: its bytes, checked, where ``checkpoint.json`` records a SHA-256
    for it (a shipped model); else its path (an export a user wrote there)."""
    path = checkpoint / ONNX_NAME
    if not path.is_file():
        return path
    meta = read_meta(checkpoint)
    if ONNX_NAME in meta.get(FILES_SHA256, {}):
        return read_checked(checkpoint, ONNX_NAME, meta)[0]
    return path


def cached_session(
    onnx: Path | bytes, sha256: str, threads: int = 0, providers: tuple[str, ...] | None = None
):
    """A session of the export ``onnx`` (path or bytes) if it was made from weights with hash
    ``sha256``; None when it is missing, unreadable, or from other (or unrecorded) weights."""
    if isinstance(onnx, Path) and not onnx.is_file():
        return None
    try:
        session = session_from_file(onnx, threads, providers)
    except MtrmapError:
        raise  # a provider this ONNX Runtime lacks: the user's to fix, not a damaged file
    except Exception:  # ONNX Runtime's load errors (InvalidProtobuf, Fail) share no other base
        return None  # a damaged export is made again, like a missing one
    stamp = session.get_modelmeta().custom_metadata_map.get(WEIGHTS_KEY)
    return session if stamp == sha256 else None
