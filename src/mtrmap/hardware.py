"""What the running machine can do: CPU model, vector ISA, and its measured fp32 peak.

Every speed figure mtrmap prints carries these facts, because the same network runs several
times faster on a CPU with AMX (native bf16 matrix tiles) than on one with plain AVX-512 or
AVX2. The peak is *measured* (a large fp32 matmul and a dense 3 x 3 convolution of the
student's shape), so a map rate can be given as a fraction of what the machine can do.
"""

from __future__ import annotations

import os
import platform
import time
from functools import cache

import numpy as np

# /proc/cpuinfo flag -> the name we report. Ordered from the oldest ISA to the newest.
ISA_FLAGS = {
    "avx2": "AVX2",
    "fma": "FMA",
    "avx512f": "AVX-512F",
    "avx512bw": "AVX-512BW",
    "avx512_vnni": "AVX-512 VNNI",
    "avx512_bf16": "AVX-512 BF16",
    "amx_bf16": "AMX-BF16",
    "amx_int8": "AMX-INT8",
}


@cache
def _cpuinfo() -> tuple[str, frozenset[str]]:
    """(model name, flags) of the first CPU in /proc/cpuinfo; ('', {}) where it is absent."""
    model, flags = "", frozenset()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, value = line.partition(":")
                if key.strip() == "model name" and not model:
                    model = value.strip()
                elif key.strip() == "flags" and not flags:
                    flags = frozenset(value.split())
    except OSError:
        pass
    return model, flags


def cpu_model() -> str:
    return _cpuinfo()[0] or platform.processor() or platform.machine()


def isa_features() -> dict[str, bool]:
    """{ISA name: present} for the vector ISAs that decide convolution speed."""
    flags = _cpuinfo()[1]
    return {name: flag in flags for flag, name in ISA_FLAGS.items()}


def onednn_isa_cap() -> str:
    """The ``ONEDNN_MAX_CPU_ISA`` cap PyTorch's oneDNN runs under ('' = none: all ISAs)."""
    return os.environ.get("ONEDNN_MAX_CPU_ISA", "")


def native_bf16() -> bool:
    """Whether the CPU computes bf16 natively (AMX or AVX-512 BF16) and oneDNN may use it.

    Without it bf16 is emulated and slower than fp32."""
    isa = isa_features()
    cap = onednn_isa_cap().upper()
    uncapped = cap in ("", "ALL", "DEFAULT")
    if not uncapped and not any(s in cap for s in ("AMX", "BF16", "FP16", "AVX10")):
        return False
    return isa["AMX-BF16"] or isa["AVX-512 BF16"]


def onnxruntime_version() -> str:
    """ONNX Runtime's version, '' where the ``onnx`` extra is not installed."""
    try:
        import onnxruntime
    except ImportError:
        return ""
    return onnxruntime.__version__


def machine() -> dict:
    """Facts printed beside every speed figure."""
    isa = isa_features()
    return {
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "isa": [name for name, present in isa.items() if present],
        "onednn_max_cpu_isa": onednn_isa_cap() or "default (all)",
        "native_bf16": native_bf16(),
        "python": platform.python_version(),
    }


def machine_line(m: dict | None = None) -> str:
    """One line: CPU, cores and the ISA that matters (the best one present)."""
    m = m or machine()
    best = ", ".join(m["isa"][-3:]) or "no AVX2"
    isa_cap = m["onednn_max_cpu_isa"]
    cap = "" if isa_cap.startswith("default") else f", oneDNN capped at {isa_cap}"
    return f"{m['cpu']}, {m['cores']} cores ({best}{cap})"


def median_seconds(fn, repeats: int) -> float:
    """Median wall time of ``repeats`` calls of ``fn`` after one warm-up call (seconds)."""
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def peak_gflops(repeats: int = 7) -> dict[str, float]:
    """Measured fp32 GFLOP/s of this machine with torch's current thread count.

    ``matmul``: a 3072^3 matrix product (2 * 3072^3 FLOPs, ~0.3 s on 2 AVX-512 cores, long
    enough to ride out clock changes), the usual peak estimate; ``conv3x3_w16``: a dense
    16 -> 16 channel 3 x 3 convolution over a 500 x 500 map in channels-last layout, the
    student's own layer shape; ``matmul_bf16``, only where bf16 is native, the same product in
    bf16. Medians of ``repeats`` runs after a warm-up.
    """
    import torch

    n = 3072
    a = torch.randn(n, n)
    b = torch.randn(n, n)
    with torch.no_grad():
        t_mm = median_seconds(lambda: a @ b, repeats)
        conv = torch.nn.Conv2d(16, 16, 3).eval()
        x = torch.randn(1, 16, 500, 500).contiguous(memory_format=torch.channels_last)
        t_conv = median_seconds(lambda: conv(x), repeats)
    conv_flops = 2 * 16 * 16 * 9 * 498 * 498
    peak = {"matmul": 2 * n**3 / t_mm / 1e9, "conv3x3_w16": conv_flops / t_conv / 1e9}
    if native_bf16():  # AMX / AVX-512 BF16: bf16 rates are compared with the bf16 peak
        a16, b16 = a.bfloat16(), b.bfloat16()
        with torch.no_grad():
            peak["matmul_bf16"] = 2 * n**3 / median_seconds(lambda: a16 @ b16, repeats) / 1e9
    return peak


def check_device(name: str) -> str:
    """``name`` if torch can run on it here (cpu, cuda, cuda:N, mps); else an MtrmapError that
    says what is missing, before any work starts."""
    from mtrmap.errors import MtrmapError, missing_extra

    if name == "cpu":
        return name  # every install maps on the CPU; torch is needed only to train or for GPUs
    try:
        import torch
    except ImportError as err:
        raise missing_extra("torch", "train") from err
    try:
        device = torch.device(name)
    except (RuntimeError, TypeError):
        raise MtrmapError(
            f"--device {name!r} is not a device: use cpu, cuda, cuda:N (a GPU) or mps"
        ) from None
    if device.type == "cuda":
        if not torch.cuda.is_available():
            build = "has no CUDA" if torch.version.cuda is None else "sees no GPU"
            raise MtrmapError(
                f"--device {name}: this PyTorch ({torch.__version__}) {build}; use --device "
                "cpu, or install a CUDA build of PyTorch on a machine with an NVIDIA GPU"
            )
        if device.index is not None and device.index >= torch.cuda.device_count():
            raise MtrmapError(
                f"--device {name}: only {torch.cuda.device_count()} GPU(s) are visible "
                f"(cuda:0 .. cuda:{torch.cuda.device_count() - 1})"
            )
    elif device.type == "mps":
        if not torch.backends.mps.is_available():
            raise MtrmapError(f"--device {name}: MPS (Apple GPU) is not available here")
    elif device.type != "cpu":
        raise MtrmapError(f"--device {name}: mtrmap runs on cpu, cuda or mps")
    return name


def machine_summary() -> str:
    """CPU model, core count and ISA, Python and numpy versions, on one line (printed beside
    every benchmark and experiment figure)."""
    return f"{machine_line()}, Python {platform.python_version()}, numpy {np.__version__}"
