"""What a release-student training run costs on this machine, in fp32 and in bf16.

    python benchmarks/student_train_speed.py [--steps 7] [--json OUT.json]

Times the release preset's distillation step on random crops the shape the distillation
feeds it: a batch of (crop_cells x crop_cells) elevation crops with every third row unknown
(the mask input is on), the KL loss against random soft labels at the supervised cells,
backward and Adam. Median over ``--steps`` steps after one warm-up, 2 threads. The epoch and
run times scale the step by the preset's steps (its crops per tile on each training tile of
its terrain and plan: 44 of 64), without validation or soft labels. bf16 is autocast, as
``precision: bf16`` trains; where the CPU has no AMX or AVX-512 BF16 it is emulated.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import torch

from mtrmap.hardware import machine, machine_summary, native_bf16
from mtrmap.models.multitcnn import MultiTCNN
from mtrmap.sim.sampling import assign_splits
from mtrmap.train.distill import kl_loss, supervised_positions
from mtrmap.workflows.pipeline import pipeline_config


def step_seconds(model, cfg, steps: int, bf16: bool) -> float:
    """Median seconds of one optimiser step (forward, KL loss, backward, Adam)."""
    batch, side, out = cfg.train.batch_size, cfg.crop_cells, cfg.crop_outputs
    gen = torch.Generator().manual_seed(0)
    x = torch.randn(batch, side, side, generator=gen) * 0.1
    x[:, ::3] = float("nan")
    soft = torch.full((batch, 8, out, out), float("nan"))
    keep = torch.as_tensor(supervised_positions(cfg))
    rows, cols = torch.meshgrid(keep, keep, indexing="ij")
    soft[:, :, rows, cols] = torch.rand(batch, 8, len(keep), len(keep), generator=gen)
    opt = torch.optim.Adam(model.parameters(), cfg.train.lr)
    model.train()
    times = []
    for _ in range(steps + 1):
        start = time.perf_counter()
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            logits = model(x)
        loss, _ = kl_loss(logits.float(), soft)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        times.append(time.perf_counter() - start)
    times = sorted(times[1:])  # the first step is the warm-up
    return times[len(times) // 2]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=7, help="timed steps per precision")
    parser.add_argument("--json", help="also write the results here")
    args = parser.parse_args()
    torch.set_num_threads(2)
    release = pipeline_config("release")
    cfg = release.student
    splits = assign_splits(release.terrain.count, release.simulate.plan, release.seed)
    steps_per_epoch = math.ceil(cfg.crops_per_tile * splits.count("train") / cfg.train.batch_size)
    print(f"# python benchmarks/student_train_speed.py --steps {args.steps}")
    print(machine_summary(), f"native bf16: {native_bf16()}, torch {torch.__version__}")
    print(
        f"release student, batch {cfg.train.batch_size} crops of {cfg.crop_cells} x "
        f"{cfg.crop_cells} cells, {steps_per_epoch} steps per epoch, {cfg.train.epochs} epochs"
    )
    results = {
        "machine": machine(),
        "torch": torch.__version__,
        "steps_per_epoch": steps_per_epoch,
        "precisions": {},
    }
    for precision in ("fp32", "bf16"):
        torch.manual_seed(0)
        s = step_seconds(MultiTCNN(cfg.model), cfg, args.steps, precision == "bf16")
        run_h = s * steps_per_epoch * cfg.train.epochs / 3600
        results["precisions"][precision] = {"step_s": s, "run_h": run_h}
        print(
            f"{precision}: {s:.3f} s per step, {s * steps_per_epoch / 60:.1f} min per epoch, "
            f"{run_h:.2f} h for the run"
        )
    if args.json:
        with open(args.json, "w") as f:
            f.write(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
