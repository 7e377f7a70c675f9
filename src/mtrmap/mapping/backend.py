"""The fastest backend that is correct on the running machine (``backend="auto"``).

Candidates on a CPU: PyTorch fp32; PyTorch bf16 convolutions, only where the CPU computes
bf16 natively (AMX / AVX-512 BF16: emulated bf16 is slower than fp32); ONNX Runtime fp32, if
installed. Each is first checked against PyTorch fp32 on a fixed terrain (ONNX: P within
1e-3 everywhere; bf16: within 0.1 everywhere and the same class on 99 % of cell-headings),
then the correct ones are timed on a 10 m map (median of 3 after a warm-up) and the fastest
wins. The choice is cached per machine, library versions, thread count and model weights
(``mtrmap.fsutil.user_cache_dir()``), so only the first start pays the ~2 s it takes.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
import torch
from scipy.ndimage import gaussian_filter

from mtrmap import __version__
from mtrmap.fsutil import atomic_write_bytes, user_cache_dir
from mtrmap.hardware import machine, median_seconds, onnxruntime_version
from mtrmap.models.checkpoint import weights_sha256

ONNX_MAX_DP = 1e-3
BF16_MAX_DP = 0.1
BF16_MIN_AGREE = 0.99


class Mapper(Protocol):
    def probabilities(self, heights: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class BackendChoice:
    """A backend, its precision, and what the choice rested on (fps of every candidate on a
    250 x 250 map; candidates that failed the check are listed with why)."""

    backend: str
    precision: str
    fps: dict
    rejected: dict


def choose_backend(
    path: Path, device: str, threads: int, candidates: Callable[[], dict[str, Mapper]]
) -> BackendChoice:
    """The fastest correct (backend, precision) for the student checkpoint at ``path``.

    ``candidates()`` builds {"torch-fp32": mapper, ...} (called only when the choice is not
    cached); each mapper's ``probabilities((H, W) heights) -> (8, H-44, W-44)`` is checked
    against "torch-fp32" and timed."""
    if torch.device(device).type != "cpu":
        bf16 = torch.device(device).type == "cuda" and torch.cuda.is_bf16_supported()
        return BackendChoice("torch", "bf16" if bf16 else "fp32", {}, {})
    cache = user_cache_dir() / "backend" / f"{_key(path, threads)}.json"
    if cache.is_file():
        try:
            return BackendChoice(**json.loads(cache.read_text()))
        except (json.JSONDecodeError, TypeError):
            pass  # an unreadable cache entry is measured again and rewritten
    choice = _measure(candidates())
    try:
        atomic_write_bytes(cache, (json.dumps(asdict(choice), indent=2) + "\n").encode())
    except OSError:
        pass  # a read-only home: measure again next time
    return choice


def _key(path: Path, threads: int) -> str:
    """Hash of everything the choice depends on: machine, versions, threads, weights."""
    parts = {
        "mtrmap": __version__,  # the candidates and the checks' bounds live in the code
        "machine": machine(),
        "torch": torch.__version__,
        "onnxruntime": onnxruntime_version(),
        "threads": threads or torch.get_num_threads(),
        "weights": weights_sha256(path),  # checked: corrupt weights are refused here already
    }
    return hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()[:20]


def _check_map(side: int) -> np.ndarray:
    """A fixed smooth terrain with steps: what the check and the timing run on."""
    rng = np.random.default_rng(0)
    h = gaussian_filter(rng.normal(size=(side, side)), 6) * 3.0
    h += 0.15 * (np.arange(side)[None, :] > side // 2)  # a 15 cm step
    return h.astype(np.float32)


def _measure(mappers: dict[str, Mapper]) -> BackendChoice:
    check = _check_map(160)
    ref = mappers["torch-fp32"].probabilities(check)
    fps, rejected = {}, {}
    timing = _check_map(250)
    for name, m in mappers.items():
        p = m.probabilities(check)
        dp = float(np.abs(p - ref).max())
        agree = float(((p >= 0.5) == (ref >= 0.5)).mean())
        ok = (
            dp <= ONNX_MAX_DP
            if name.startswith("onnx")
            else (dp <= BF16_MAX_DP and agree >= BF16_MIN_AGREE)
        )
        if name != "torch-fp32" and not ok:
            rejected[name] = f"max |dP| {dp:.3g}, same class on {agree:.2%}"
            continue
        fps[name] = 1.0 / median_seconds(lambda m=m: m.probabilities(timing), 3)
    best = max(fps, key=fps.get)
    backend, precision = best.split("-")
    return BackendChoice(backend, precision, fps, rejected)
