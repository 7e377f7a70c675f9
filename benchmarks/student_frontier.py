"""Student cost frontier: MultiTCNN variants' multiply-adds, speed and fraction of peak.

    python benchmarks/student_frontier.py [--variants NAME ...] [--json docs/bench/frontier.json]

Random weights (speed does not depend on them), each variant timed on 10 m and 20 m maps
(250², 500² cells at 4 cm) with PyTorch fp32 and ONNX Runtime fp32, medians of ``--repeats``
after a warm-up. Beside each rate: the GFLOP/s it reaches and its fraction of this machine's
measured fp32 matmul peak (mtrmap.hardware.peak_gflops). Accuracy comes from training a
variant (``--config`` of ``mtrmap distill``); README "Student" pairs the two.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np
import torch

from mtrmap.hardware import machine, machine_line, median_seconds, peak_gflops
from mtrmap.mapping.export import export_model, session_from_file
from mtrmap.models.multitcnn import MultiTCNN, MultiTCNNConfig, macs_per_cell, macs_per_map

# Every variant keeps the 45-cell receptive field and 4 cm outputs.
VARIANTS = {
    "w16-b2-hdc6 (v0.1)": MultiTCNNConfig(),
    "w16-d6 (candidate B)": MultiTCNNConfig(residual_blocks=0, hdc_dilations=(2, 3, 4, 5, 6)),
    "w16-b1-h369": MultiTCNNConfig(residual_blocks=1, hdc_dilations=(3, 6, 9)),
    "w16-b1-h3510 (v0.2, shipped)": MultiTCNNConfig(residual_blocks=1, hdc_dilations=(3, 5, 10)),
    "w16-g4 (grouped 3x3 + 1x1)": MultiTCNNConfig(groups=4),
    "w24-sep (depthwise 3x3 + 1x1)": MultiTCNNConfig(width=24, groups=24),
    "w32-sep (depthwise 3x3 + 1x1)": MultiTCNNConfig(width=32, groups=32),
    "w8-b2-hdc6": MultiTCNNConfig(width=8),
    "w16-mask-clip (v0.4)": MultiTCNNConfig(
        residual_blocks=1, hdc_dilations=(3, 5, 10), mask_input=True, grad_clip_m=0.7
    ),
    "w24-mask-clip": MultiTCNNConfig(
        width=24, residual_blocks=1, hdc_dilations=(3, 5, 10), mask_input=True, grad_clip_m=0.7
    ),
}


def variant_rates(cfg: MultiTCNNConfig, sides: tuple[int, ...], repeats: int, peak: float):
    model = MultiTCNN(cfg).eval()
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "m.onnx"
        export_model(model, path)
        session = session_from_file(path, threads=torch.get_num_threads())
        for n in sides:
            x = (np.random.default_rng(0).normal(size=(1, n, n)) * 0.1).astype(np.float32)
            xt = torch.from_numpy(x)
            flops = 2 * macs_per_map(cfg, n, n)
            with torch.no_grad():
                t_torch = median_seconds(lambda xt=xt: model(xt), repeats)
            t_onnx = median_seconds(lambda x=x: session.run(None, {"heights": x}), repeats)
            out[str(n)] = {
                backend: {
                    "fps": 1 / t,
                    "gflops": flops / t / 1e9,
                    "fraction_of_peak": flops / t / 1e9 / peak,
                }
                for backend, t in (("torch-fp32", t_torch), ("onnx-fp32", t_onnx))
            }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), help="names to time")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--json", help="write the results here")
    args = parser.parse_args()
    peak = peak_gflops()
    print(f"{machine_line()}, torch {torch.__version__}, {torch.get_num_threads()} threads")
    print(
        f"measured fp32 peak: matmul {peak['matmul']:.1f} GFLOP/s, "
        f"dense 3x3 conv (w16) {peak['conv3x3_w16']:.1f} GFLOP/s"
    )
    print(
        f"{'variant':<32} {'MACs/cell':>9} {'params':>7} | 20 m fps torch / onnx  "
        "(% of matmul peak) | 10 m fps torch / onnx"
    )
    results = {
        "machine": machine(),
        "torch": torch.__version__,
        "peak_gflops": peak,
        "variants": {},
    }
    for name in args.variants:
        cfg = VARIANTS[name]
        r = variant_rates(cfg, (250, 500), args.repeats, peak["matmul"])
        params = sum(p.numel() for p in MultiTCNN(cfg).parameters())
        results["variants"][name] = {
            "config": cfg.__dict__,
            "macs_per_cell": macs_per_cell(cfg),
            "params": params,
            "maps": r,
        }
        a, b = r["500"]["torch-fp32"], r["500"]["onnx-fp32"]
        c, d = r["250"]["torch-fp32"], r["250"]["onnx-fp32"]
        print(
            f"{name:<32} {macs_per_cell(cfg):>9,} {params:>7,} | {a['fps']:6.1f} / {b['fps']:5.1f}"
            f" ({a['fraction_of_peak']:4.0%} / {b['fraction_of_peak']:4.0%})"
            f"     | {c['fps']:6.1f} / {d['fps']:5.1f}",
            flush=True,
        )
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
