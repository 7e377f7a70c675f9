"""Training UniTraT on the uni-directional dataset (docs/design.md §7, step 1).

Patches are cut once from the tiles in memory (``patch_cells`` x ``patch_cells`` of the
model config, 27 by default, rotated to each sample's heading).
Augmentation: mirroring across the heading axis (patch rows flipped, v -> -v), which keeps the
label for a left-right symmetric robot (docs/design.md §2). Rotating terrain and heading together
leaves a uni-directional patch unchanged, so rotations add nothing here; continuous training
headings already cover every orientation.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn

from mtrmap.config import require, to_dict
from mtrmap.data.dataset import Dataset
from mtrmap.data.patches import split_patches
from mtrmap.errors import MtrmapError
from mtrmap.models.unitrat import (
    TRAVERSABLE_CLASS,
    UniTraT,
    UniTraTConfig,
    predict_traversable,
)
from mtrmap.robot import RobotSpec, check_patch_sizes
from mtrmap.robots import dataset_robot, robot_record
from mtrmap.terrain import check_kind_names
from mtrmap.train.loop import TrainConfig, Trainer
from mtrmap.train.metrics import binary_metrics


@dataclass(frozen=True)
class TeacherConfig:
    """A teacher run: the network, the recipe, and which samples to use."""

    model: UniTraTConfig = field(default_factory=UniTraTConfig)
    train: TrainConfig = field(
        default_factory=lambda: TrainConfig(epochs=80, batch_size=540, lr=5e-4, lr_min=5e-6)
    )
    max_train_samples: int = 0  # 0 = all
    max_val_samples: int = 20_000
    # leave-kind-out: train and validate without the samples whose patch reaches these terrain
    # kinds (experiments/leave_kind_out.py); empty = every kind
    exclude_kinds: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        require(self, max_train_samples="[0, inf)", max_val_samples="[0, inf)")
        check_kind_names(self.exclude_kinds, "teacher.exclude_kinds")


def manifest_sha256(root: Path) -> str:
    return hashlib.sha256((Path(root) / "manifest.json").read_bytes()).hexdigest()


class TeacherTask:
    """Patches and labels in memory; mirror augmentation; cross-entropy."""

    def __init__(self, ds: Dataset, cfg: TeacherConfig, robot: RobotSpec):
        size = cfg.model.patch_cells
        res = ds.tile(0)[0].resolution
        check_patch_sizes(robot, res, uni=size)  # the student checks its own field
        exclude = cfg.exclude_kinds
        patches, trav, _ = split_patches(ds, "train", size, robot, cfg.max_train_samples, exclude)
        if len(trav) == 0:
            without = f" without {', '.join(exclude)}" if exclude else ""
            raise MtrmapError(f"{ds.root} has no valid training samples{without}")
        self.x = torch.from_numpy(patches)
        self.y = torch.from_numpy(np.where(trav, TRAVERSABLE_CLASS, 1 - TRAVERSABLE_CLASS)).long()
        self.n_train = len(self.y)
        self.val_x, self.val_trav, _ = split_patches(
            ds, "val", size, robot, cfg.max_val_samples, exclude
        )

    def batch(self, indices, step_seed, device):
        x = self.x[indices]
        flip = torch.rand(len(indices), generator=torch.Generator().manual_seed(step_seed)) < 0.5
        x = torch.where(flip[:, None, None], x.flip(1), x)
        return x.to(device), self.y[indices].to(device)

    def loss(self, outputs, targets):
        loss = nn.functional.cross_entropy(outputs, targets)
        accuracy = float((outputs.argmax(1) == targets).float().mean())
        return loss, accuracy

    def validate(self, model, device) -> dict:
        if len(self.val_trav) == 0:
            return {}
        p = predict_traversable(model, self.val_x, device)
        m = binary_metrics(self.val_trav, p >= 0.5)
        return {"accuracy": m["accuracy"], "balanced_accuracy": m["balanced_accuracy"]}


def train_teacher(
    data: Path, out: Path, cfg: TeacherConfig, device: str = "cpu", robot: RobotSpec | None = None
) -> dict:
    """Train (or resume) a teacher run in ``out``; returns the best validation metrics."""
    ds = Dataset(data)
    robot = robot or ds.robot()
    torch.manual_seed(cfg.train.seed)
    model = UniTraT(cfg.model)
    meta = {
        "kind": "teacher",
        "model": to_dict(cfg.model),
        "dataset": str(data),
        "dataset_sha256": manifest_sha256(data),
        "robot": to_dict(robot),
        "robot_file": robot_record(dataset_robot(ds.root, ds.robot())),
        "resolution": ds.tile(0)[0].resolution,
    }
    task = TeacherTask(ds, cfg, robot)
    return Trainer(model, task, cfg.train, out, meta, device).fit()
