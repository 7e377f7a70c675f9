"""A generic training loop: Adam + cosine schedule, progress, CSV logs, exact resume, DDP.

The loop does not know which model it trains: a :class:`Task` supplies batches, the loss and
validation metrics. Resume is exact: the batch order of epoch e is a permutation seeded by
(seed, e) and the augmentation of step s is seeded by (seed, s), so a run killed after any
checkpoint and restarted reproduces the uninterrupted run's weights.

Multi-GPU / multi-node: run the same command under ``torchrun``; each rank takes its share of
every global batch and DistributedDataParallel averages the gradients. Only rank 0 writes.
"""

from __future__ import annotations

import csv
import math
import os
import time
import warnings
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Protocol

import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn
from tqdm import tqdm

from mtrmap.config import from_dict, require, to_dict
from mtrmap.errors import MtrmapError
from mtrmap.hardware import native_bf16
from mtrmap.models.checkpoint import load_weights, read_meta
from mtrmap.train.checkpoint import load_state, save_checkpoint

PRECISIONS = ("fp32", "bf16", "auto")


def device_bf16(device: torch.device) -> bool:
    """Whether ``device`` computes bf16 natively (else autocast emulates it, slower than fp32)."""
    if device.type == "cuda":
        with torch.cuda.device(device):
            return torch.cuda.is_bf16_supported(including_emulation=False)
    return device.type == "cpu" and native_bf16()


def autocast_bf16(precision: str, device: torch.device) -> bool:
    """Whether training at ``precision`` on ``device`` runs under bf16 autocast; warns when
    bf16 is asked for where it is emulated."""
    if precision == "auto":
        return device_bf16(device)
    if precision == "bf16" and not device_bf16(device):
        hardware = "AMX or AVX-512 BF16" if device.type == "cpu" else "bf16 tensor cores"
        warnings.warn(
            f"precision bf16 on a {device.type} without native bf16 (no {hardware}): it is "
            "emulated and several times slower than fp32 (benchmarks/student_train_speed.py); "
            "use precision auto or fp32",
            stacklevel=2,
        )
    return precision == "bf16"


def same_recipe(recorded: dict | None, cfg: TrainConfig) -> bool:
    """Whether a run's recorded ``train`` dict is ``cfg``'s recipe. Fields it predates take
    their defaults; ``threads`` is how it ran, not what, and so is the precision when either
    side says ``auto`` (which resolves per machine)."""
    if recorded is None:
        return False
    ran = from_dict(TrainConfig, recorded, where="recorded train config")
    ignore = {"threads": 0}
    if "auto" in (ran.precision, cfg.precision):
        ignore["precision"] = "auto"
    return replace(ran, **ignore) == replace(cfg, **ignore)


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation recipe (paper teacher: batch 540, 80 epochs, cosine 5e-4 -> 5e-6, Adam 0.9).

    Attributes:
        precision: "fp32", "bf16" (autocast) or "auto": bf16 where the device computes it
            natively (a CPU with AMX or AVX-512 BF16, a GPU with bf16 support), fp32 elsewhere.
            Emulated bf16 is no recipe worth keeping: on a 2-core AVX2 CPU a release-student
            step is several times slower in bf16 than in fp32
            (benchmarks/student_train_speed.py); asking for bf16 there warns.
        checkpoint_every_steps: also checkpoint inside an epoch (for long epochs).
        threads: torch CPU threads (0 = leave torch's default).
        ema_decay: keep an exponential moving average of the weights, updated after every
            optimiser step with this decay (torch.optim.swa_utils; 0 = off). When on, the
            average is what is validated, selected for ``best/`` and written to ``ema/`` each
            epoch; ``last/`` keeps the raw weights (and the average) to resume from, and
            metrics.csv logs the raw weights' scores beside it as ``raw_*``.
    """

    epochs: int = 10
    batch_size: int = 256
    lr: float = 5e-4
    lr_min: float = 5e-6
    beta1: float = 0.9
    beta2: float = 0.999
    weight_decay: float = 0.0
    seed: int = 0
    precision: str = "fp32"
    checkpoint_every_steps: int = 1000
    threads: int = 0
    ema_decay: float = 0.0

    def __post_init__(self) -> None:
        if self.precision not in PRECISIONS:
            raise MtrmapError(
                f"precision must be one of {', '.join(PRECISIONS)}, got {self.precision!r}"
            )
        require(
            self,
            epochs="[1, inf)",
            batch_size="[1, inf)",
            lr="(0, inf)",
            lr_min="[0, inf)",
            beta1="[0, 1)",
            beta2="[0, 1)",
            weight_decay="[0, inf)",
            seed="[0, inf)",
            checkpoint_every_steps="[1, inf)",
            threads="[0, inf)",
            ema_decay="[0, 1)",
        )
        if self.lr_min > self.lr:
            raise MtrmapError(f"lr_min ({self.lr_min}) must not exceed lr ({self.lr})")


class Task(Protocol):
    """What the loop needs from a training problem."""

    n_train: int

    def batch(self, indices: torch.Tensor, step_seed: int, device: torch.device): ...

    def loss(self, outputs: torch.Tensor, targets: torch.Tensor) -> tuple[torch.Tensor, float]: ...

    def validate(self, model: torch.nn.Module, device: torch.device) -> dict[str, float]: ...


def cosine_schedule(opt: torch.optim.Optimizer, cfg: TrainConfig, total_steps: int):
    """Cosine decay from ``cfg.lr`` to ``cfg.lr_min`` over ``total_steps`` optimiser steps
    (torch's CosineAnnealingLR; the loop never steps past ``total_steps``)."""
    return torch.optim.lr_scheduler.CosineAnnealingLR(
        opt, T_max=max(total_steps, 1), eta_min=cfg.lr_min
    )


def distributed() -> tuple[int, int]:
    """(rank, world size), initialising torch.distributed when launched by torchrun."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world == 1:
        return 0, 1
    if not dist.is_initialized():
        dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
    return dist.get_rank(), world


class Trainer:
    """Trains ``model`` on ``task`` into the run folder ``out`` (``last/`` and ``best/``)."""

    def __init__(
        self,
        model,
        task: Task,
        cfg: TrainConfig,
        out: Path,
        meta: dict,
        device: str = "cpu",
        select_metric: str = "balanced_accuracy",
    ):
        self.cfg, self.task, self.out, self.meta = cfg, task, Path(out), meta
        self.device = torch.device(device)
        if cfg.threads:
            torch.set_num_threads(cfg.threads)
        self.rank, self.world = distributed()
        self.model = model.to(self.device)
        self.net = self.model
        if self.world > 1:
            self.net = DistributedDataParallel(self.model)
        self.opt = torch.optim.Adam(
            self.model.parameters(),
            lr=cfg.lr,
            betas=(cfg.beta1, cfg.beta2),
            weight_decay=cfg.weight_decay,
        )
        self.steps_per_epoch = math.ceil(task.n_train / cfg.batch_size)
        self.sched = cosine_schedule(self.opt, cfg, cfg.epochs * self.steps_per_epoch)
        self.step, self.best = 0, -math.inf
        self.select_metric = select_metric
        self.bf16 = autocast_bf16(cfg.precision, self.device)
        self.ema = None
        if cfg.ema_decay:
            # parameters only: the models' buffers are constants (no running statistics), and
            # the symmetric layers' integer permutations cannot be averaged
            self.ema = AveragedModel(
                self.model, multi_avg_fn=get_ema_multi_avg_fn(cfg.ema_decay), use_buffers=False
            )
        self._resume()

    @property
    def precision_used(self) -> str:
        return "bf16" if self.bf16 else "fp32"

    @property
    def validated(self) -> torch.nn.Module:
        """The weights that are validated, selected and shipped: the average when EMA is on."""
        return self.model if self.ema is None else self.ema.module

    # --- checkpoints ----------------------------------------------------------------------

    def _meta(self, metrics: dict) -> dict:
        return {
            **self.meta,
            "train": to_dict(self.cfg),
            "precision_used": self.precision_used,
            "step": self.step,
            "epoch": self.step / self.steps_per_epoch,
            "metrics": metrics,
            "best": self.best,
        }

    def _save(self, name: str, metrics: dict) -> None:
        """``last/``: the raw weights and everything to resume; with EMA on, any other name
        (``best/``, ``ema/``) holds the average alone."""
        if self.rank != 0:
            return
        if name != "last" and self.ema is not None:
            save_checkpoint(self.out / name, self.validated, self._meta(metrics))
            return
        state = {
            "optimizer": self.opt.state_dict(),
            "scheduler": self.sched.state_dict(),
            "step": self.step,
            "best": self.best,
            "select_metric": self.select_metric,
        }
        if self.ema is not None:
            state["ema"] = self.ema.state_dict()
        save_checkpoint(self.out / name, self.model, self._meta(metrics), state)

    def _resume(self) -> None:
        last = self.out / "last"
        if not last.exists():
            return
        meta = read_meta(last)
        for key in ("kind", "model", "dataset_sha256"):
            if meta.get(key) != self.meta.get(key):
                raise MtrmapError(f"{last} was trained with another {key}; use another --out")
        if from_dict(TrainConfig, meta.get("train") or {}, where=str(last)) != self.cfg:
            raise MtrmapError(f"{last} was trained with another training config; use another --out")
        load_weights(last, self.model)
        state = load_state(last)
        if state is None:
            raise MtrmapError(f"{last} has no training state to resume from")
        self.opt.load_state_dict(state["optimizer"])
        self.sched.load_state_dict(state["scheduler"])
        self.step, self.best = int(state["step"]), float(state["best"])
        if self.ema is not None:  # the config check above guarantees the state has it
            self.ema.load_state_dict(state["ema"])
        ran = meta.get("precision_used")
        if ran and ran != self.precision_used:
            warnings.warn(
                f"{last} trained in {ran} so far and this device continues in "
                f"{self.precision_used} (precision {self.cfg.precision}); the "
                "checkpoints record the precision of the last part only",
                stacklevel=2,
            )
        if state.get("select_metric", "balanced_accuracy") != self.select_metric:
            # a run begun under another selection rule: its best is no score of this metric,
            # so the next validation sets best/ afresh
            self.best = -math.inf
        _truncate_log(self.out / "log.csv", self.step)  # drop rows the killed run wrote later

    # --- the loop -------------------------------------------------------------------------

    def _epoch_order(self, epoch: int) -> torch.Tensor:
        gen = torch.Generator().manual_seed(self.cfg.seed * 100_003 + epoch)
        return torch.randperm(self.task.n_train, generator=gen)

    def _train_step(self, indices: torch.Tensor) -> tuple[float, float]:
        inputs, targets = self.task.batch(
            indices, self.cfg.seed * 1_000_003 + self.step, self.device
        )
        self.net.train()
        with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.bf16):
            outputs = self.net(inputs)
        loss, accuracy = self.task.loss(outputs.float(), targets)
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self._refuse_non_finite(loss)
        self.opt.step()
        self.sched.step()
        if self.ema is not None:
            self.ema.update_parameters(self.model)
        self.step += 1
        return float(loss.detach()), accuracy

    def _refuse_non_finite(self, loss: torch.Tensor) -> None:
        """Stop, before the step that would spoil the weights, on a non-finite loss or
        gradient: every later step would train on NaN. The checkpoints already written stay
        as they were."""
        bad = [n for n, p in self.net.named_parameters()
               if p.grad is not None and not bool(torch.isfinite(p.grad).all())]  # fmt: skip
        if not bad and bool(torch.isfinite(loss)):
            return
        finite = bool(torch.isfinite(loss))
        what = "the loss" if not finite else f"the gradient of {', '.join(bad[:3])}"
        hint = (
            " under bf16: some CPUs' bf16 kernels give non-finite gradients for some layer "
            "widths (seen for MultiTCNN widths other than 16 on an AVX-512 BF16 CPU without "
            "AMX); train at fp32 (--precision fp32, or train.precision: fp32)"
            if self.bf16
            else ": lower the learning rate (--lr) or check the data for non-finite values"
        )
        raise MtrmapError(
            f"{self.meta.get('kind', 'training')} step {self.step + 1}: {what} is not finite"
            f"{hint}. The checkpoints in {self.out} are kept; the run resumes from last/"
        )

    def fit(self) -> dict:
        """Train to the configured number of epochs; returns the best validation metrics."""
        total = self.cfg.epochs * self.steps_per_epoch
        bar = tqdm(
            total=total,
            initial=self.step,
            desc=self.meta.get("kind", "train"),
            unit="step",
            disable=self.rank != 0,
        )
        metrics: dict = {}
        log = _CsvLog(self.out / "log.csv", enabled=self.rank == 0)
        window = time.perf_counter()
        with bar:
            while self.step < total:
                epoch, offset = divmod(self.step, self.steps_per_epoch)
                order = self._epoch_order(epoch)
                start = offset * self.cfg.batch_size
                batch = order[start : start + self.cfg.batch_size][self.rank :: self.world]
                loss, accuracy = self._train_step(batch)
                elapsed, window = time.perf_counter() - window, time.perf_counter()
                rate = len(batch) * self.world / max(elapsed, 1e-9)
                bar.update()
                bar.set_postfix(loss=f"{loss:.3f}", acc=f"{accuracy:.3f}", samples_s=f"{rate:.0f}")
                log.write(
                    step=self.step,
                    epoch=epoch,
                    loss=loss,
                    accuracy=accuracy,
                    lr=self.sched.get_last_lr()[0],
                    samples_per_s=rate,
                )
                end_of_epoch = self.step % self.steps_per_epoch == 0
                if end_of_epoch:
                    metrics = self._end_epoch(epoch)
                elif self.step % self.cfg.checkpoint_every_steps == 0:
                    self._save("last", metrics)
        return read_meta(self.out / "best")["metrics"] if (self.out / "best").exists() else metrics

    def _end_epoch(self, epoch: int) -> dict:
        if self.rank != 0:
            return {}
        metrics = self.task.validate(self.validated, self.device)
        # the raw weights' scores: the same as the validated ones unless EMA is on
        raw = metrics if self.ema is None else self.task.validate(self.model, self.device)
        logged = {} if raw is metrics else {f"raw_{k}": v for k, v in raw.items()}
        _CsvLog(self.out / "metrics.csv").write(
            epoch=epoch + 1, step=self.step, **metrics, **logged
        )
        score = metrics.get(self.select_metric, -math.inf)
        if score > self.best:
            self.best = score
            self._save("best", metrics)
        if self.ema is not None:
            self._save("ema", metrics)
        self._save("last", raw)  # last/ holds the raw weights
        return metrics


class _CsvLog:
    """Append rows to a CSV file, writing the header once."""

    def __init__(self, path: Path, enabled: bool = True):
        self.path, self.enabled = path, enabled

    def write(self, **row) -> None:
        if not self.enabled:
            return
        new = not self.path.exists()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.path, "a", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(row))
            if new:
                writer.writeheader()
            writer.writerow(
                {k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()}
            )


def _truncate_log(path: Path, step: int) -> None:
    """Keep only the log rows up to ``step`` (a killed run may have logged past its checkpoint)."""
    if not path.is_file():
        return
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return
    keep = [r for r in rows if int(r["step"]) <= step]
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(keep)
