"""UMTraDistill: teacher soft labels -> MultiTCNN student (DESIGN §7, steps 2-3).

1. Soft labels: for every distillation cell (the training split's simulated cells, plus
   optional unlabelled extra cells per tile), the teacher classifies the 8 uni-directional
   patches at headings k * 45 deg, giving P(traversable) per direction. They are computed once,
   in chunks, and cached beside the run with the teacher's and dataset's checksums, so an
   interrupted run resumes and a different teacher is never mixed in.
2. The student is trained on the 45 x 45 crop around each cell against those 8 probabilities
   with a KL-divergence loss summed over directions. Augmentation: quarter turns of the crop
   (direction k -> k + 2q) and mirroring (k -> -k), exact symmetries for a left-right symmetric
   robot (DESIGN §2).

The distillation runner is the training loop plus one invariant: a trained teacher must exist.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from mtrmap.config import to_dict
from mtrmap.data.dataset import Dataset
from mtrmap.data.patches import multi_patches, uni_patches
from mtrmap.errors import MtrmapError
from mtrmap.fsutil import atomic_path, atomic_write_bytes
from mtrmap.grid import HEADINGS_RAD, NUM_DIRECTIONS
from mtrmap.models.multitcnn import (
    RECEPTIVE_FIELD,
    MultiTCNN,
    MultiTCNNConfig,
    direction_log_probs,
    traversable_probability,
)
from mtrmap.models.registry import load_model
from mtrmap.robot import RobotSpec
from mtrmap.train.checkpoint import WEIGHTS, read_meta
from mtrmap.train.loop import TrainConfig, Trainer
from mtrmap.train.metrics import binary_metrics
from mtrmap.train.teacher import manifest_sha256, predict_traversable


@dataclass(frozen=True)
class StudentConfig:
    """A distillation run: student network, recipe, and the distillation cells.

    Attributes:
        extra_cells_per_tile: unlabelled random cells per training tile added to the
            simulated ones (soft labels exist for any cell of any terrain).
        soft_label_chunk: cells per cached soft-label chunk.
    """

    model: MultiTCNNConfig = field(default_factory=MultiTCNNConfig)
    train: TrainConfig = field(
        default_factory=lambda: TrainConfig(epochs=96, batch_size=120, lr=1e-3, lr_min=1e-5)
    )
    extra_cells_per_tile: int = 0
    soft_label_chunk: int = 4096
    max_val_samples: int = 20_000


def teacher_sha256(teacher: Path) -> str:
    return hashlib.sha256((Path(teacher) / WEIGHTS).read_bytes()).hexdigest()


def require_teacher(teacher: Path) -> dict:
    """The distillation invariant: a trained teacher checkpoint must exist."""
    teacher = Path(teacher)
    if not (teacher / "checkpoint.json").is_file() or not (teacher / WEIGHTS).is_file():
        raise MtrmapError(
            f"no trained teacher at {teacher}: train one first (mtrmap train-teacher) and pass "
            "its best/ checkpoint with --teacher"
        )
    meta = read_meta(teacher)
    if meta.get("kind") != "teacher":
        raise MtrmapError(f"{teacher} is a {meta.get('kind')!r} checkpoint, not a teacher")
    return meta


# --- distillation cells and soft labels -------------------------------------------------------


def distillation_cells(ds: Dataset, cfg: StudentConfig, seed: int) -> dict[str, np.ndarray]:
    """Unique (tile_index, row, col) of the training split's cells plus extra random cells."""
    s = ds.samples("train")
    keep = s["label"] >= 0
    cells = np.stack([s["tile_index"][keep], s["row"][keep], s["col"][keep]], axis=1)
    if cfg.extra_cells_per_tile:
        margin = int(
            np.ceil(ds.manifest["config"]["plan"]["edge_margin_m"] / ds.tile(0)[0].resolution)
        )
        rng = np.random.default_rng(seed)
        for tile in np.unique(cells[:, 0]):
            rows, cols = ds.tile(int(tile))[0].shape
            n = cfg.extra_cells_per_tile
            extra = np.stack(
                [
                    np.full(n, tile),
                    rng.integers(margin, rows - margin, n),
                    rng.integers(margin, cols - margin, n),
                ],
                axis=1,
            )
            cells = np.concatenate([cells, extra])
    cells = np.unique(cells, axis=0)
    return {"tile_index": cells[:, 0], "row": cells[:, 1], "col": cells[:, 2]}


def soft_labels(
    ds: Dataset,
    cells: dict,
    teacher: nn.Module,
    cache: Path,
    key: dict,
    robot: RobotSpec,
    chunk: int,
    device,
) -> np.ndarray:
    """(N, 8) teacher P(traversable) per cell and direction, cached in chunks under ``cache``."""
    cache.mkdir(parents=True, exist_ok=True)
    key_path = cache / "key.json"
    key_text = json.dumps(key, sort_keys=True)
    if key_path.is_file() and key_path.read_text() != key_text:
        raise MtrmapError(
            f"{cache} holds soft labels of another teacher or dataset; use another --out"
        )
    atomic_write_bytes(key_path, key_text.encode())
    n = len(cells["row"])
    out = np.empty((n, NUM_DIRECTIONS), np.float32)
    starts = range(0, n, chunk)
    for start in tqdm(starts, desc="soft labels", unit="chunk"):
        path = cache / f"chunk_{start // chunk:05d}.npy"
        if path.is_file():
            out[start : start + chunk] = np.load(path)
            continue
        block = _teacher_block(
            ds, {k: v[start : start + chunk] for k, v in cells.items()}, teacher, robot, device
        )
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as f:
                np.save(f, block)
        out[start : start + chunk] = block
    return out


def _teacher_block(ds, cells, teacher, robot, device) -> np.ndarray:
    n = len(cells["row"])
    out = np.empty((n, NUM_DIRECTIONS), np.float32)
    for tile in np.unique(cells["tile_index"]):
        sel = np.nonzero(cells["tile_index"] == tile)[0]
        emap = ds.tile(int(tile))[0]
        x, y = emap.cell_to_world(cells["row"][sel], cells["col"][sel])
        for k in range(NUM_DIRECTIONS):
            patches = uni_patches(
                emap, x, y, np.full(len(sel), HEADINGS_RAD[k]), 27, -robot.length_m / 2
            )
            out[sel, k] = predict_traversable(teacher, patches, device)
    return out


# --- student training -------------------------------------------------------------------------


def crops_for(ds: Dataset, cells: dict, size: int = RECEPTIVE_FIELD) -> np.ndarray:
    """(N, size, size) multi-directional crops around cells."""
    out = np.empty((len(cells["row"]), size, size), np.float32)
    for tile in np.unique(cells["tile_index"]):
        sel = cells["tile_index"] == tile
        out[sel] = multi_patches(ds.tile(int(tile))[0], cells["row"][sel], cells["col"][sel], size)
    return out


def augment(x: torch.Tensor, soft: torch.Tensor, gen: torch.Generator):
    """Random quarter turns (CCW in the map frame) and mirrors of crops and their soft labels.

    x: (B, S, S) crops (row = +y); soft: (B, 8) P(traversable) per direction.
    """
    turns = int(torch.randint(0, 4, (1,), generator=gen))
    mirror = bool(torch.randint(0, 2, (1,), generator=gen))
    k = torch.arange(NUM_DIRECTIONS)
    if turns:
        x = torch.rot90(x, -turns, dims=(1, 2))  # rows grow north: -q is counter-clockwise
        soft = soft[:, (k - 2 * turns) % NUM_DIRECTIONS]
    if mirror:
        x = x.flip(1)
        soft = soft[:, (-k) % NUM_DIRECTIONS]
    return x, soft


class DistillTask:
    """45 x 45 crops with 8 soft labels each; KL divergence summed over directions."""

    def __init__(self, crops: np.ndarray, soft: np.ndarray, val: tuple | None):
        self.x, self.soft = torch.from_numpy(crops), torch.from_numpy(soft)
        self.n_train = len(self.soft)
        self.val = val

    def batch(self, indices, step_seed, device):
        x, soft = augment(
            self.x[indices], self.soft[indices], torch.Generator().manual_seed(step_seed)
        )
        return x.to(device), soft.to(device)

    def loss(self, outputs, targets):
        log_q = direction_log_probs(outputs)[..., 0, 0]  # (B, 8, 2)
        p = torch.stack([targets, 1 - targets], dim=2).clamp(1e-6, 1 - 1e-6)
        kl = (p * (p.log() - log_q)).sum(dim=2).sum(dim=1).mean()
        agree = ((log_q[..., 0].exp() >= 0.5) == (targets >= 0.5)).float().mean()
        return kl, float(agree)

    def validate(self, model, device) -> dict:
        if self.val is None:
            return {}
        crops, directions, trav = self.val
        p = student_probabilities(model, crops, device)[np.arange(len(directions)), directions]
        m = binary_metrics(trav, p >= 0.5)
        return {"accuracy": m["accuracy"], "balanced_accuracy": m["balanced_accuracy"]}


def student_probabilities(
    model: nn.Module, crops: np.ndarray, device, batch: int = 2048
) -> np.ndarray:
    """(N, 8) P(traversable) of (N, 45, 45) crops."""
    model.eval()
    out = []
    with torch.no_grad():
        for s in range(0, len(crops), batch):
            logits = model(torch.as_tensor(crops[s : s + batch], device=device))
            out.append(traversable_probability(logits.float())[:, :, 0, 0].cpu().numpy())
    return np.concatenate(out) if out else np.zeros((0, NUM_DIRECTIONS), np.float32)


def student_predictions(model: nn.Module, ds: Dataset, cols: dict, device) -> np.ndarray:
    """P(traversable) of each sample (its cell's crop, its heading bin)."""
    crops = crops_for(ds, cols)
    return student_probabilities(model, crops, device)[
        np.arange(len(crops)), cols["direction"].astype(int)
    ]


def _val_set(ds: Dataset, limit: int):
    s = ds.samples("val")
    keep = np.nonzero(s["label"] >= 0)[0]
    if keep.size == 0:
        return None
    if keep.size > limit:
        keep = np.sort(np.random.default_rng(0).choice(keep, limit, replace=False))
    cols = {k: v[keep] for k, v in s.items()}
    return crops_for(ds, cols), cols["direction"].astype(int), cols["label"] == 1


def distill(
    data: Path, teacher_path: Path, out: Path, cfg: StudentConfig, device: str = "cpu"
) -> dict:
    """Compute (or reuse) soft labels and train (or resume) the student in ``out``."""
    teacher_meta = require_teacher(teacher_path)
    ds = Dataset(data)
    from mtrmap.config import from_dict

    robot = from_dict(RobotSpec, teacher_meta["robot"], where="teacher robot")
    teacher = load_model(teacher_path, device)
    cells = distillation_cells(ds, cfg, cfg.train.seed)
    key = {
        "teacher_sha256": teacher_sha256(teacher_path),
        "dataset_sha256": manifest_sha256(data),
        "extra_cells_per_tile": cfg.extra_cells_per_tile,
        "chunk": cfg.soft_label_chunk,
    }
    soft = soft_labels(
        ds, cells, teacher, Path(out) / "soft_labels", key, robot, cfg.soft_label_chunk, device
    )
    task = DistillTask(crops_for(ds, cells), soft, _val_set(ds, cfg.max_val_samples))
    torch.manual_seed(cfg.train.seed)
    model = MultiTCNN(cfg.model)
    meta = {
        "kind": "student",
        "model": to_dict(cfg.model),
        "dataset": str(data),
        "dataset_sha256": key["dataset_sha256"],
        "teacher_sha256": key["teacher_sha256"],
        "robot": to_dict(robot),
        "resolution": teacher_meta["resolution"],
    }
    return Trainer(model, task, cfg.train, out, meta, device).fit()
