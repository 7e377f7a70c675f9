"""The student's output contract, shared by the network (PyTorch) and the runtime (numpy and
ONNX Runtime only): its receptive field and how its 16 output channels become 8 probabilities.

Channel 2k is the logit of "traversable" at heading k * 45 deg and channel 2k + 1 that of "not";
P(traversable) is their pairwise softmax, sigmoid(l[2k] - l[2k+1]).
"""

from __future__ import annotations

import numpy as np

RECEPTIVE_FIELD = 45  # cells: the student's output at a cell sees this square of input around it


def traversable_probability(
    logits: np.ndarray, temperature: float = 1.0, shift: np.ndarray | None = None
) -> np.ndarray:
    """(16, h, w) logits (any strides: the torch backend passes its channels-last output as
    is) -> (8, h, w) C-contiguous float32 P(traversable) (numpy; see the module docstring),
    sigmoid((l[2k] - l[2k+1]) / temperature - shift), ``shift`` (8, h, w) logits or None. At
    temperature 1 and no shift the same numbers as
    :func:`mtrmap.models.multitcnn.traversable_probability` to ~1e-7."""
    d = np.empty((logits.shape[0] // 2, *logits.shape[1:]), np.float32)
    # one strided read of the logits: cheaper than making them channel-major first
    np.subtract(logits[0::2], logits[1::2], out=d, dtype=np.float32)
    if temperature != 1.0:  # the calibration the checkpoint carries (evaluation/calibrate.py)
        d /= np.float32(temperature)
    if shift is not None:  # the unseen penalty (mapping/mtrmapper.py)
        d -= shift
    # sigmoid(d) = 1 / (1 + exp(-d)), in place: small P keep their relative precision (a
    # planner may take -log P); exp(-d) overflows to inf only where P < 1e-38, which gives 0
    with np.errstate(over="ignore"):
        np.negative(d, out=d)
        np.exp(d, out=d)
        d += np.float32(1)
        np.reciprocal(d, out=d)
    return d
