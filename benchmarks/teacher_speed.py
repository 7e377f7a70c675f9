"""UniTraT cost on this machine: training and inference throughput per tokenisation/precision.

    python benchmarks/teacher_speed.py [--batch 64] [--steps 10]

Times forward+backward+Adam steps (training) and batched forward passes (inference) on random
patches, for per-position tokens (paper: 27-cell patches, 626 tokens), 3 x 3 token patches
(29-cell patches: a 27-cell encoding in 81 tokens) and 5 x 5 token patches (27 cells, 26
tokens), in fp32 and bf16.
"""

from __future__ import annotations

import argparse
import time

import torch

from mtrmap.hardware import machine_summary
from mtrmap.models.unitrat import UniTraT, UniTraTConfig


def throughput(model, batch: int, steps: int, train: bool, bf16: bool) -> float:
    side = model.cfg.patch_cells
    x = torch.randn(batch, side, side) * 0.05
    y = torch.randint(0, 2, (batch,))
    opt = torch.optim.Adam(model.parameters(), 1e-4)
    model.train(train)

    def step():
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            out = model(x)
        if train:
            loss = torch.nn.functional.cross_entropy(out.float(), y)
            opt.zero_grad()
            loss.backward()
            opt.step()

    with torch.set_grad_enabled(train):
        step()  # warm-up
        start = time.perf_counter()
        for _ in range(steps):
            step()
    return batch * steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--steps", type=int, default=10)
    args = parser.parse_args()
    print(
        f"UniTraT (3 layers, 128-d, 4 heads, MLP 256), batch {args.batch}, "
        f"{torch.get_num_threads()} threads, {machine_summary()}"
    )
    print(f"{'tokens':>8} {'precision':>9} {'train samples/s':>16} {'infer patches/s':>16}")
    for k, cells in ((1, 27), (3, 29), (5, 27)):
        model = UniTraT(UniTraTConfig(token_patch=k, patch_cells=cells))
        for bf16 in (False, True):
            steps = max(2, args.steps // (4 if k == 1 else 1))
            tr = throughput(model, args.batch, steps, True, bf16)
            inf = throughput(model, args.batch * 4, steps, False, bf16)
            print(
                f"{model.cfg.tokens + 1:>8} {'bf16' if bf16 else 'fp32':>9} "
                f"{tr:>16.0f} {inf:>16.0f}"
            )


if __name__ == "__main__":
    main()
