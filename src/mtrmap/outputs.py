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
    """(16, h, w) logits -> (8, h, w) float32 P(traversable) (numpy; see the module docstring),
    sigmoid((l[2k] - l[2k+1]) / temperature - shift), ``shift`` (8, h, w) logits or None. At
    temperature 1 and no shift the same numbers as
    :func:`mtrmap.models.multitcnn.traversable_probability` to ~1e-7."""
    d = np.subtract(logits[0::2], logits[1::2], dtype=np.float32)
    if temperature != 1.0:  # the calibration the checkpoint carries (workflows/calibrate.py)
        d /= np.float32(temperature)
    if shift is not None:  # the unseen penalty (mapping/mtrmapper.py)
        d -= shift
    # sigmoid(d) = exp(min(d, 0)) / (1 + exp(-|d|)): neither exp overflows, small P keep their
    # relative precision (a planner may take -log P), and no masked selection (numpy's masked
    # ops cost several times a full pass)
    num = np.minimum(d, np.float32(0))
    np.exp(num, out=num)
    np.abs(d, out=d)
    np.negative(d, out=d)
    np.exp(d, out=d)
    d += np.float32(1)
    num /= d
    return num
