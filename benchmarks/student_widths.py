"""Student speed per width: MultiTCNN maps per second at 10 m and 20 m (250², 500² cells).

    python benchmarks/student_widths.py [--widths 8 12 16 24]

Random weights (speed does not depend on them): PyTorch fp32, PyTorch bf16 (fp32 encoding,
bf16 convolutions) and ONNX Runtime fp32. Pair with accuracy from training runs to choose a
width.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from machine import machine_summary

from mtrmap.models.multitcnn import MultiTCNN, MultiTCNNConfig


def fps(fn, repeats: int = 5) -> float:
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1 / float(np.median(times))


def onnx_runner(model: torch.nn.Module, folder: Path):
    import onnxruntime as ort

    path = folder / "m.onnx"
    torch.onnx.export(
        model,
        (torch.zeros(1, 64, 64),),
        str(path),
        input_names=["h"],
        output_names=["y"],
        dynamic_axes={"h": {1: "H", 2: "W"}},
        opset_version=17,
        dynamo=False,
    )
    opts = ort.SessionOptions()
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    return lambda x: session.run(None, {"h": x})


def rates(model: torch.nn.Module, onnx, n: int) -> list[float]:
    x = (np.random.default_rng(0).normal(size=(1, n, n)) * 0.1).astype(np.float32)
    xt = torch.from_numpy(x)
    with torch.no_grad():
        fp32 = fps(lambda: model(xt))
        with torch.autocast("cpu", dtype=torch.bfloat16):
            bf16 = fps(lambda: model(xt))
    return [fp32, bf16, fps(lambda: onnx(x))]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--widths", type=int, nargs="+", default=[8, 12, 16, 24])
    args = parser.parse_args()
    print(f"{machine_summary()}, torch threads {torch.get_num_threads()}")
    print("width  params | 250²: torch  bf16  onnx | 500²: torch  bf16  onnx  (maps/s)")
    for width in args.widths:
        model = MultiTCNN(MultiTCNNConfig(width=width)).eval()
        with tempfile.TemporaryDirectory() as tmp:
            onnx = onnx_runner(model, Path(tmp))
            row = rates(model, onnx, 250) + rates(model, onnx, 500)
        params = sum(p.numel() for p in model.parameters())
        print(
            f"{width:>5} {params:>7} |       "
            + "  ".join(f"{v:5.1f}" for v in row[:3])
            + " |       "
            + "  ".join(f"{v:5.1f}" for v in row[3:])
        )


if __name__ == "__main__":
    main()
