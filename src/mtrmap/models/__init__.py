"""Networks and their stored form: the gradient encoding both networks share, the UniTraT
teacher, the MultiTCNN student, the student's output contract (:mod:`.outputs`) and reading
checkpoints (:mod:`.checkpoint`).

The networks need PyTorch (the ``train`` extra); ``outputs`` and ``checkpoint`` do not, so the
runtime install (ONNX Runtime) imports them. The networks are therefore loaded on first use.
"""

from importlib import import_module

_LAZY = {
    "GradientEncoding": "mtrmap.models.encoding",
    "UniTraT": "mtrmap.models.unitrat",
    "UniTraTConfig": "mtrmap.models.unitrat",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'mtrmap.models' has no attribute {name!r}")
