"""UMTraDistill: teacher soft labels -> MultiTCNN student (docs/design.md §7, steps 2-3).

1. Soft labels: the teacher classifies the 8 uni-directional patches (headings k * 45 deg) of
   every distillation cell, giving P(traversable) per direction. Soft labels exist for any
   cell of any terrain, so distillation cells need not be simulated ones. They are computed
   once, in chunks, and cached beside the run with the teacher's and dataset's checksums, so
   an interrupted run resumes and a different teacher is never mixed in.
2. The student is trained with a KL-divergence loss summed over directions. Because it is
   fully convolutional, it trains on crops of (45 + S - 1) cells that give S x S outputs at
   once, supervised on a stride-``supervise_stride`` grid of cells inside each crop (the paper
   trains on single 45 x 45 patches: S = 1). With S = 16 and stride 4, one crop carries 16
   supervised cells for ~1.6x the compute of one patch. Augmentation: quarter turns
   (direction k -> k + 2q) and mirroring (k -> -k), exact symmetries for a left-right symmetric
   robot (docs/design.md §2), applied to crops and label grids together.

The distillation runner is the training loop plus one invariant: a trained teacher must exist.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
from scipy.ndimage import maximum_filter
from torch import nn
from tqdm import tqdm

from mtrmap.config import from_dict, require, to_dict
from mtrmap.data.dataset import Dataset
from mtrmap.data.patches import near_kinds, uni_patch_reach_m, uni_patches
from mtrmap.errors import MtrmapError
from mtrmap.fsutil import atomic_path, keyed_cache
from mtrmap.grid import HEADINGS_RAD, NUM_DIRECTIONS
from mtrmap.models.checkpoint import WEIGHTS, read_meta
from mtrmap.models.multitcnn import (
    RECEPTIVE_FIELD,
    MultiTCNN,
    MultiTCNNConfig,
    direction_log_probs,
)
from mtrmap.models.registry import load_model
from mtrmap.models.unitrat import predict_traversable
from mtrmap.robot import RobotSpec, check_patch_sizes
from mtrmap.robots import dataset_robot, robot_record
from mtrmap.terrain.registry import check_kind_names
from mtrmap.terrain.tile import kind_weight_table
from mtrmap.train.loop import TrainConfig, Trainer
from mtrmap.train.metrics import binary_metrics
from mtrmap.train.patch_predict import crops_for, student_probabilities
from mtrmap.train.sensor_views import SensorTrainingConfig, SensorViews
from mtrmap.train.teacher import manifest_sha256
from mtrmap.train.unlabelled import FOLDER as UNLABELLED
from mtrmap.train.unlabelled import STREAM as UNLABELLED_STREAM
from mtrmap.train.unlabelled import (
    UnlabelledConfig,
    UnlabelledTiles,
    make_unlabelled_tiles,
)
from mtrmap.train.unlabelled import cache_key as unlabelled_key

DATASET_STREAM = 0xD157  # spawn key of the dataset's crops (unlabelled tiles have their own)


@dataclass(frozen=True)
class StudentConfig:
    """A distillation run: student network, recipe, and the distillation cells.

    Attributes:
        crops_per_tile: random training crops per training tile.
        feature_crop_fraction: share of those crops centred with probability proportional to
            the local height variation (edges of steps, paths, slopes), where the directions
            differ most; the rest are uniform. Importance sampling of distillation inputs.
        crop_kind_weights: relative weight of a crop by the terrain type of its centre cell,
            e.g. ``{narrow_path: 4}`` (unlisted types weigh 1; empty = uniform). Importance
            sampling of the rare directional patterns a uniform draw almost never shows.
        pattern_balance: exponent b of pattern-balanced distillation: a supervised cell weighs
            (share of its 8-direction pattern)^-b in the loss, up to ``pattern_weight_max``
            times the mean; the pattern is the teacher's traversable/not per heading, up to
            turns and mirrors. 0 = plain KL (the paper). It lifts rare directional patterns
            (a path the robot fits on lengthwise only) that the mean loss otherwise ignores.
        pattern_weight_max: cap of a cell's weight relative to the mean cell.
        crop_outputs: S, the side of a crop's output (crop side 45 + S - 1; 1 = the paper's
            single patches).
        supervise_stride: supervised output cells are every ``stride``-th cell of the crop.
        soft_label_chunk: crops per cached soft-label chunk.
        sensor: privileged distillation on simulated lidar maps (``sensor.fraction`` of the
            crops; 0 = the paper's clean maps); needs ``model.mask_input``.
        exclude_kinds: leave-kind-out (experiments/leave_kind_out.py): no crop shows a cell of
            these terrain kinds, nor do the teacher patches of its supervised cells
            (:func:`excluded_centres`), and validation leaves out the samples whose receptive
            field reaches them; empty = every kind.
        unlabelled: tiles nobody simulated, labelled by the teacher alone, added to the
            training crops (:mod:`mtrmap.train.unlabelled`; ratio 0 = none).
    """

    model: MultiTCNNConfig = field(default_factory=MultiTCNNConfig)
    train: TrainConfig = field(
        default_factory=lambda: TrainConfig(epochs=96, batch_size=120, lr=1e-3, lr_min=1e-5)
    )
    crops_per_tile: int = 200
    feature_crop_fraction: float = 0.0
    crop_kind_weights: dict = field(default_factory=dict)
    pattern_balance: float = 0.0
    pattern_weight_max: float = 20.0
    crop_outputs: int = 16
    supervise_stride: int = 4
    soft_label_chunk: int = 256
    max_val_samples: int = 20_000
    sensor: SensorTrainingConfig = field(default_factory=SensorTrainingConfig)
    exclude_kinds: tuple[str, ...] = ()
    unlabelled: UnlabelledConfig = field(default_factory=UnlabelledConfig)

    def __post_init__(self) -> None:
        check_kind_names(self.exclude_kinds, "student.exclude_kinds")
        if self.unlabelled.enabled:
            self.unlabelled.kind_names(self.exclude_kinds)  # a held-out kind named: refused
        require(
            self,
            crops_per_tile="[1, inf)",
            feature_crop_fraction="[0, 1]",
            pattern_balance="[0, inf)",
            pattern_weight_max="[1, inf)",
            crop_outputs="[1, inf)",
            supervise_stride="[1, inf)",
            soft_label_chunk="[1, inf)",
            max_val_samples="[0, inf)",
        )
        if self.sensor.enabled and not self.model.mask_input:
            raise MtrmapError(
                "student.sensor.fraction > 0 trains on lidar maps with unknown cells, which "
                "needs a student that reads the unknown mask: set student.model.mask_input: true"
            )

    @property
    def crop_cells(self) -> int:
        return self.model.receptive_field + self.crop_outputs - 1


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


def supervised_positions(cfg: StudentConfig) -> np.ndarray:
    """Output indices (along each axis of a crop's S x S output) that carry soft labels."""
    stride = cfg.supervise_stride
    return np.arange(stride // 2, cfg.crop_outputs, stride)


def training_tiles(ds: Dataset) -> list[int]:
    tiles = sorted({t.index for t in ds.tiles if t.split == "train"})
    if not tiles:
        raise MtrmapError(f"{ds.root} has no training tiles to distil on")
    return tiles


def distillation_crops(
    ds: Dataset,
    cfg: StudentConfig,
    seed: int,
    views: SensorViews | None = None,
    robot: RobotSpec | None = None,
    teacher_patch_cells: int = 27,
    stream: int = DATASET_STREAM,
) -> dict[str, np.ndarray]:
    """``crops_per_tile`` crops in every training tile, by their top-left (row0, col0).

    Clean crops: a share ``feature_crop_fraction`` centred on terrain features, the rest
    uniform (or weighted by the terrain type of their centre cell, ``crop_kind_weights``).
    With ``views`` (privileged distillation), a share ``sensor.fraction`` of each tile's
    crops reads one of its lidar views instead (``view`` >= 0; -1 = clean), centred where
    some heading's footprint is at least ``sensor.min_observed`` observed (and weighted by
    kind). ``supervise`` (N, 8, g, g) is False for the supervised cells and headings of a
    lidar crop whose footprint is less observed than that. ``ds``: a dataset, or a student's
    unlabelled tiles (drawn from their own ``stream``).
    """
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(stream,)))
    tiles = training_tiles(ds)
    rf = cfg.model.receptive_field
    margin = _teacher_margin_cells(ds, teacher_patch_cells, robot, rf) if cfg.exclude_kinds else 0
    out = {"tile_index": [], "row0": [], "col0": [], "view": [], "supervise": []}
    c, g = cfg.crop_cells, len(supervised_positions(cfg))
    n_sensor = int(round(cfg.crops_per_tile * cfg.sensor.fraction)) if views else 0
    for tile in tiles:
        emap, kind_map, kind_names = ds.tile(tile)
        heights = emap.heights
        rows, cols = heights.shape[0] - c + 1, heights.shape[1] - c + 1
        if min(rows, cols) < 1:
            raise MtrmapError(f"tile {tile} is smaller than a {c}-cell crop")
        n_clean = cfg.crops_per_tile - n_sensor
        n_feature = int(round(n_clean * cfg.feature_crop_fraction))
        n_uniform = n_clean - n_feature
        kind_w = (
            _kind_weights(kind_map, kind_names, cfg.crop_kind_weights)
            if cfg.crop_kind_weights
            else None
        )
        allowed = 1.0
        if cfg.exclude_kinds:  # leave-kind-out: only crops that show none of the kinds
            allowed = ~excluded_centres(kind_map, kind_names, cfg.exclude_kinds, c, margin)
            if not allowed.any():
                continue  # the tile is all held-out terrain, or nearly
            kind_w = allowed * (1.0 if kind_w is None else kind_w)
        if kind_w is not None:
            flat = rng.choice(rows * cols, n_uniform, p=_centres(kind_w, c, rows, cols))
            row0, col0 = flat // cols, flat % cols
        else:
            row0, col0 = rng.integers(0, rows, n_uniform), rng.integers(0, cols, n_uniform)
        if n_feature:
            w = _feature_weights(heights) * allowed
            flat = rng.choice(rows * cols, n_feature, p=_centres(w, c, rows, cols))
            row0, col0 = np.concatenate([row0, flat // cols]), np.concatenate([col0, flat % cols])
        parts = [
            (row0, col0, np.full(row0.size, -1), np.ones((row0.size, NUM_DIRECTIONS, g, g), bool))
        ]
        for view, n in enumerate(np.array_split(np.arange(n_sensor), cfg.sensor.views_per_tile)):
            if n.size:
                parts.append(
                    _sensor_crops(views, tile, view, n.size, emap, robot, kind_w, cfg, rng)
                )
        for key, values in zip(
            ("row0", "col0", "view", "supervise"), zip(*parts, strict=True), strict=True
        ):
            out[key].append(np.concatenate(values))
        out["tile_index"].append(np.full(sum(p[0].size for p in parts), tile))
    if not out["row0"]:
        raise MtrmapError(
            f"no training tile of {ds.root} has a crop without {', '.join(cfg.exclude_kinds)}: "
            "leave fewer kinds out or generate larger tiles"
        )
    return {k: np.concatenate(v) for k, v in out.items()}


def excluded_centres(
    kind_map: np.ndarray, names: tuple, kinds: tuple[str, ...], crop: int, margin: int
) -> np.ndarray:
    """(H, W) bool, indexed by crop centre (top-left + crop // 2, as :func:`_centres` reads
    it): the ``crop``-cell crop there, grown by ``margin`` cells on every side, holds a cell
    of one of ``kinds``; True as well where no crop is centred (it would leave the tile)."""
    held = np.isin(kind_map, [i for i, name in enumerate(names) if name in kinds])
    h, w = held.shape
    grown = np.pad(held, margin).astype(np.int64)  # the window grown by margin, in padded rows
    total = np.pad(grown.cumsum(0).cumsum(1), ((1, 0), (1, 0)))  # integral image
    side = crop + 2 * margin
    rows, cols = h - crop + 1, w - crop + 1
    r, q = np.arange(rows)[:, None], np.arange(cols)[None, :]
    count = total[r + side, q + side] - total[r, q + side] - total[r + side, q] + total[r, q]
    out = np.ones_like(held)
    out[crop // 2 : crop // 2 + rows, crop // 2 : crop // 2 + cols] = count > 0
    return out


def _teacher_margin_cells(
    ds: Dataset, patch_cells: int, robot: RobotSpec | None, receptive_field: int = RECEPTIVE_FIELD
) -> int:
    """Cells by which a teacher patch of a supervised cell can reach past its crop: its reach
    less the receptive-field half side that every supervised cell keeps from the crop edge."""
    reach = uni_patch_reach_m(patch_cells, ds, robot or ds.robot())
    return max(0, int(np.ceil(reach / ds.tile(0)[0].resolution)) - receptive_field // 2)


def _sensor_crops(views, tile, view, n, emap, robot, kind_w, cfg, rng):
    """(row0, col0, view, supervise) of ``n`` crops reading lidar view ``view`` of ``tile``."""
    c, pos = cfg.crop_cells, supervised_positions(cfg) + cfg.model.receptive_field // 2
    rows, cols = emap.shape[0] - c + 1, emap.shape[1] - c + 1
    observed = views.observed(tile, view, emap.resolution, robot)  # (8, H, W)
    seen = observed.max(axis=0) >= cfg.sensor.min_observed
    w = seen * (1.0 if kind_w is None else kind_w)
    if not w[c // 2 : c // 2 + rows, c // 2 : c // 2 + cols].any():
        if cfg.exclude_kinds:  # the view saw only held-out terrain: the tile has fewer crops
            none = np.zeros(0, int)
            return none, none, none, np.zeros((0, NUM_DIRECTIONS, pos.size, pos.size), bool)
        raise MtrmapError(
            f"lidar view {view} of tile {tile} observed no footprint to "
            f"{cfg.sensor.min_observed:.0%}: lower student.sensor.min_observed or use more poses"
        )
    flat = rng.choice(rows * cols, n, p=_centres(w, c, rows, cols))
    row0, col0 = flat // cols, flat % cols
    r = row0[:, None, None] + pos[None, :, None]
    q = col0[:, None, None] + pos[None, None, :]
    supervise = observed[:, r, q].transpose(1, 0, 2, 3) >= cfg.sensor.min_observed
    return row0, col0, np.full(n, view), supervise


def _centres(weights: np.ndarray, c: int, rows: int, cols: int) -> np.ndarray:
    """(rows * cols,) probabilities of the crop top-left corners whose centre cell has
    ``weights`` (H, W), normalised."""
    w = weights[c // 2 : c // 2 + rows, c // 2 : c // 2 + cols].ravel().astype(np.float64)
    if not w.sum():
        raise MtrmapError(
            "a training tile has no crop centre of non-zero weight; raise the weights"
        )
    return w / w.sum()


def _kind_weights(kind_map: np.ndarray, kind_names: tuple, weights: dict) -> np.ndarray:
    """(H, W) crop weight of each cell by its terrain type (1 for types not in ``weights``)."""
    known_as = f"terrain types of this dataset ({', '.join(kind_names)})"
    return np.array(kind_weight_table(weights, kind_names, "crop_kind_weights", known_as))[kind_map]


def _feature_weights(heights: np.ndarray) -> np.ndarray:
    """(H, W) sampling weight: the largest neighbour height difference within 0.2 m (5 cells),
    capped at 0.3 m, plus a floor so that no cell is impossible."""
    h = np.nan_to_num(heights.astype(np.float64))
    step = np.zeros_like(h)
    step[:, 1:] = np.abs(np.diff(h, axis=1))
    step[1:, :] = np.maximum(step[1:, :], np.abs(np.diff(h, axis=0)))
    return np.minimum(maximum_filter(step, size=5), 0.3) + 0.01


def soft_labels(
    ds: Dataset,
    crops: dict,
    teacher: nn.Module,
    cache: Path,
    key: dict,
    robot: RobotSpec,
    cfg: StudentConfig,
    device,
) -> np.ndarray:
    """(N, 8, g, g) teacher P(traversable) on each crop's supervised grid (NaN where the
    teacher's patch leaves the tile), cached in chunks under ``cache``."""
    keyed_cache(cache, key, "soft labels of another teacher or dataset")
    g, n, chunk = len(supervised_positions(cfg)), len(crops["row0"]), cfg.soft_label_chunk
    out = np.empty((n, NUM_DIRECTIONS, g, g), np.float32)
    for start in tqdm(range(0, n, chunk), desc="soft labels", unit="chunk"):
        path = cache / f"chunk_{start // chunk:05d}.npy"
        cached = _cached_chunk(path, out[start : start + chunk].shape)
        if cached is not None:
            out[start : start + chunk] = cached
            continue
        part = {k: v[start : start + chunk] for k, v in crops.items()}
        block = _teacher_grid(ds, part, teacher, robot, cfg, device)
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as f:
                np.save(f, block)
        out[start : start + chunk] = block
    return out


def _cached_chunk(path: Path, shape: tuple[int, ...]) -> np.ndarray | None:
    """A cached soft-label chunk, or None when it is missing, or damaged (unreadable, another
    shape, not finite-or-NaN probabilities): a cache, so a damaged chunk is computed again."""
    if not path.is_file():
        return None
    try:
        block = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as err:
        tqdm.write(f"{path} is damaged ({err}); computing it again")
        return None
    finite = block[np.isfinite(block)] if block.dtype == np.float32 else None
    if block.shape != shape or finite is None or (finite < 0).any() or (finite > 1).any():
        tqdm.write(
            f"{path} holds {block.dtype} {block.shape}, not the expected soft labels; "
            "computing it again"
        )
        return None
    return block


def _teacher_grid(ds, crops, teacher, robot, cfg, device) -> np.ndarray:
    pos = supervised_positions(cfg) + cfg.model.receptive_field // 2  # output -> input cell
    g = len(pos)
    out = np.empty((len(crops["row0"]), NUM_DIRECTIONS, g, g), np.float32)
    for tile in np.unique(crops["tile_index"]):
        sel = np.nonzero(crops["tile_index"] == tile)[0]
        emap = ds.tile(int(tile))[0]
        rows = (crops["row0"][sel, None, None] + pos[None, :, None]).repeat(g, axis=2)
        cols = (crops["col0"][sel, None, None] + pos[None, None, :]).repeat(g, axis=1)
        x, y = emap.cell_to_world(rows.ravel(), cols.ravel())
        for k in range(NUM_DIRECTIONS):
            patches = uni_patches(
                emap,
                x,
                y,
                np.full(x.size, HEADINGS_RAD[k]),
                teacher.cfg.patch_cells,
                robot.uni_patch_centre_u_m,
            )
            p = predict_traversable(teacher, patches, device)
            p[np.isnan(patches).any(axis=(1, 2))] = np.nan
            out[sel, k] = p.reshape(len(sel), g, g)
    return out


def dense_labels(grid: np.ndarray, cfg: StudentConfig, fill: float = np.nan) -> np.ndarray:
    """(N, ..., S, S) soft labels (or weights) of a (N, ..., g, g) grid, ``fill`` at
    unsupervised output cells."""
    pos = supervised_positions(cfg)
    dense = np.full((*grid.shape[:-2], cfg.crop_outputs, cfg.crop_outputs), fill, np.float32)
    dense[..., pos[:, None], pos[None, :]] = grid
    return dense


def pattern_codes(grid: np.ndarray) -> np.ndarray:
    """(N, g, g) canonical 8-bit code of each cell's teacher pattern (bit k: P_k > 0.5) under
    the 8 symmetries the augmentation applies (k -> k + 2q, k -> -k); -1 where unsupervised."""
    bits = grid > 0.5  # (N, 8, g, g)
    k = np.arange(NUM_DIRECTIONS)
    codes = []
    for mirror in (1, -1):
        for q in range(4):
            perm = (mirror * k + 2 * q) % NUM_DIRECTIONS
            codes.append(np.tensordot(1 << k, bits[:, perm], axes=(0, 1)))
    code = np.min(codes, axis=0)
    return np.where(np.isfinite(grid).all(axis=1), code, -1)


def pattern_weights(grid: np.ndarray, balance: float, cap: float) -> np.ndarray:
    """(N, g, g) loss weight per supervised cell, (pattern share)^-balance with mean 1 over
    supervised cells and at most ``cap``; 0 where unsupervised."""
    code = pattern_codes(grid)
    known = code >= 0
    share = np.bincount(code[known], minlength=256) / max(int(known.sum()), 1)
    w = np.zeros(code.shape, np.float64)
    w[known] = share[code[known]] ** -balance
    for _ in range(3):  # normalise, cap, renormalise: converges in a few rounds
        w[known] = np.minimum(w[known] / w[known].mean(), cap)
    return w.astype(np.float32)


def training_crops(
    ds: Dataset, crops: dict, cfg: StudentConfig, views: SensorViews | None = None
) -> np.ndarray:
    """(N, C, C) crops given by their top-left corners: of the clean tile, or of its lidar
    view ``crops["view"]`` where that is >= 0 (NaN = unknown)."""
    c = cfg.crop_cells
    out = np.empty((len(crops["row0"]), c, c), np.float32)
    idx = np.arange(c)
    view = crops.get("view", np.full(len(crops["row0"]), -1))
    for tile, v in sorted(set(zip(crops["tile_index"].tolist(), view.tolist(), strict=True))):
        sel = np.nonzero((crops["tile_index"] == tile) & (view == v))[0]
        h = ds.tile(int(tile))[0].heights if v < 0 else views.heights(int(tile), int(v))
        r = crops["row0"][sel, None] + idx
        q = crops["col0"][sel, None] + idx
        out[sel] = h[r[:, :, None], q[:, None, :]]
    return out


def augment(x: torch.Tensor, soft: torch.Tensor, gen: torch.Generator, weight=None):
    """Random quarter turns (CCW in the map frame) and mirrors of crops and their soft labels.

    x: (B, C, C) crops (row = +y); soft: (B, 8) or (B, 8, S, S) P(traversable) per direction;
    weight: optional (B, S, S) per-cell loss weight, turned with the labels.
    Returns (x, soft), or (x, soft, weight) when a weight is given.
    """
    turns = int(torch.randint(0, 4, (1,), generator=gen))
    mirror = bool(torch.randint(0, 2, (1,), generator=gen))
    k = torch.arange(NUM_DIRECTIONS)
    spatial = soft.dim() == 4
    if turns:
        x = torch.rot90(x, -turns, dims=(1, 2))  # rows grow north: -q is counter-clockwise
        soft = soft[:, (k - 2 * turns) % NUM_DIRECTIONS]
        if spatial:
            soft = torch.rot90(soft, -turns, dims=(2, 3))
        if weight is not None:
            weight = torch.rot90(weight, -turns, dims=(1, 2))
    if mirror:
        x = x.flip(1)
        soft = soft[:, (-k) % NUM_DIRECTIONS]
        if spatial:
            soft = soft.flip(2)
        if weight is not None:
            weight = weight.flip(1)
    return (x, soft) if weight is None else (x, soft, weight)


def kl_loss(
    logits: torch.Tensor, soft: torch.Tensor, weight: torch.Tensor | None = None
) -> tuple[torch.Tensor, float]:
    """Sum over directions of KL(teacher || student), averaged over supervised cells.

    logits: (B, 16, S, S); soft: (B, 8, S, S) teacher P(traversable), NaN = unsupervised
    (per cell and direction: a lidar crop supervises only the headings it observed);
    weight: optional (B, S, S) per-cell weight of the average (pattern balancing).
    A cell's directions without a label count as missing, so the loss is the weighted mean
    over supervised (cell, direction) pairs times 8.
    Returns the loss and the share of (cell, direction) pairs where both agree on the class.
    """
    log_q = direction_log_probs(logits)  # (B, 8, 2, S, S)
    mask = torch.isfinite(soft)
    p = torch.nan_to_num(soft, nan=0.5).clamp(1e-6, 1 - 1e-6)
    p2 = torch.stack([p, 1 - p], dim=2)
    kl = (p2 * (p2.log() - log_q)).sum(dim=2)  # (B, 8, S, S)
    pairs = mask.float()
    if weight is not None:
        pairs = pairs * weight[:, None]
    loss = (kl * pairs).sum() / (pairs.sum() / NUM_DIRECTIONS).clamp(min=1e-6)
    agree = ((log_q[:, :, 0].exp() >= 0.5) == (p >= 0.5))[mask].float().mean()
    return loss, float(agree)


class DistillTask:
    """Training crops with soft-label grids; KL divergence summed over directions."""

    def __init__(self, crops: np.ndarray, soft: np.ndarray, val: tuple | None, weight=None):
        """crops (N, C, C); soft (N, 8, S, S); weight: optional (N, S, S) per-cell loss weight
        (None = every cell weighs 1, the plain KL)."""
        if weight is None:
            weight = np.ones((len(soft), *soft.shape[2:]), np.float32)
        self.x, self.soft = torch.from_numpy(crops), torch.from_numpy(soft)
        self.weight = torch.from_numpy(weight)
        self.n_train = len(self.soft)
        self.val = val

    def batch(self, indices, step_seed, device):
        gen = torch.Generator().manual_seed(step_seed)
        x, soft, w = augment(self.x[indices], self.soft[indices], gen, self.weight[indices])
        return x.to(device), (soft.to(device), w.to(device))

    def loss(self, outputs, targets):
        return kl_loss(outputs, *targets)

    def validate(self, model, device) -> dict:
        if self.val is None:
            return {}
        crops, directions, trav = self.val
        p = student_probabilities(model, crops, device)[np.arange(len(directions)), directions]
        return validation_scores(trav, p)


def validation_scores(truth: np.ndarray, p: np.ndarray) -> dict:
    """Accuracy and balanced accuracy at P = 0.5, and the mean log-likelihood of the labels,
    of (N,) P(traversable) ``p`` against (N,) bool ``truth``."""
    m = binary_metrics(truth, p >= 0.5)
    q = np.clip(p.astype(np.float64), 1e-6, 1 - 1e-6)
    return {
        "accuracy": m["accuracy"],
        "balanced_accuracy": m["balanced_accuracy"],
        "log_likelihood": float(np.mean(np.where(truth, np.log(q), np.log1p(-q)))),
    }


def receptive_reach_m(resolution: float, receptive_field: int = RECEPTIVE_FIELD) -> float:
    """Farthest distance (m) from a cell that the student's output there reads: the receptive
    field's half diagonal."""
    return receptive_field // 2 * resolution * float(np.sqrt(2))


def _val_set(
    ds: Dataset, limit: int, exclude_kinds: tuple[str, ...] = (), size: int = RECEPTIVE_FIELD
):
    s = ds.samples("val")
    valid = s["label"] >= 0
    if exclude_kinds:  # a held-out kind within the receptive field
        reach = receptive_reach_m(ds.tile(0)[0].resolution, size)
        valid &= ~near_kinds(ds, s, exclude_kinds, reach)
    keep = np.nonzero(valid)[0]
    if keep.size == 0:
        return None
    if keep.size > limit:
        keep = np.sort(np.random.default_rng(0).choice(keep, limit, replace=False))
    cols = {k: v[keep] for k, v in s.items()}
    return crops_for(ds, cols, size), cols["direction"].astype(int), cols["label"] == 1


def distill(
    data: Path, teacher_path: Path, out: Path, cfg: StudentConfig, device: str = "cpu"
) -> dict:
    """Compute (or reuse) soft labels and train (or resume) the student in ``out``."""
    teacher_meta = require_teacher(teacher_path)
    ds = Dataset(data)
    robot = from_dict(RobotSpec, teacher_meta["robot"], where="teacher robot")
    check_teacher_fits(teacher_meta, robot, ds, teacher_path)
    teacher = load_model(teacher_path, device)
    dataset_sha = manifest_sha256(data)
    # before the lidar views and the soft labels: a dataset without a val split fails now
    check_patch_sizes(robot, ds.tile(0)[0].resolution, multi=cfg.model.receptive_field)
    val = _val_set(ds, cfg.max_val_samples, cfg.exclude_kinds, cfg.model.receptive_field)
    mount = dataset_robot(ds.root, ds.robot()).lidar_mount() if cfg.sensor.enabled else None
    labels = SoftLabeller(teacher, teacher_path, robot, cfg, device)
    views = _views(Path(out) / "lidar_views", {"dataset_sha256": dataset_sha}, mount, cfg,
                   ds, robot)  # fmt: skip
    x, grid, supervise = labels.crops(
        ds, views, Path(out) / "soft_labels", {"dataset_sha256": dataset_sha}
    )
    extra = 0
    if cfg.unlabelled.enabled:  # after the dataset's crops: theirs are those of ratio 0
        tiles, key = _unlabelled_tiles(Path(out) / UNLABELLED, ds, cfg)
        extra = len(tiles.tiles)
        uviews = _views(Path(out) / UNLABELLED / "lidar_views", key, mount, cfg, tiles, robot)
        names = set(tiles.tile(0)[2])  # a crop weight of a kind they never draw is dropped
        weights = {k: w for k, w in cfg.crop_kind_weights.items() if k in names}
        own = replace(cfg, crop_kind_weights=weights)
        cache = Path(out) / UNLABELLED / "soft_labels"
        parts = labels.crops(tiles, uviews, cache, key, own, UNLABELLED_STREAM)
        x, grid, supervise = (
            np.concatenate(pair) for pair in zip((x, grid, supervise), parts, strict=True)
        )
    weight = None
    if cfg.pattern_balance:  # the pattern of the clean terrain, whatever the crop observed
        w = pattern_weights(grid, cfg.pattern_balance, cfg.pattern_weight_max)
        weight = dense_labels(w, cfg, fill=0.0)
    grid = np.where(supervise, grid, np.nan).astype(np.float32)
    task = DistillTask(x, dense_labels(grid, cfg), val, weight)
    torch.manual_seed(cfg.train.seed)
    model = MultiTCNN(cfg.model)
    meta = {
        "kind": "student",
        "model": to_dict(cfg.model),
        "dataset": str(data),
        "dataset_sha256": dataset_sha,
        "teacher_sha256": labels.teacher_sha256,
        "robot": to_dict(robot),
        "receptive_field": cfg.model.receptive_field,
        "robot_file": teacher_meta.get("robot_file")
        or robot_record(dataset_robot(ds.root, ds.robot())),
        "resolution": teacher_meta["resolution"],
    }
    if extra:
        meta["unlabelled_tiles"] = extra
    # best/ is the epoch with the highest validation balanced accuracy; the log-likelihood is
    # logged beside it (README, "Exact symmetry", for what each would select)
    return Trainer(model, task, cfg.train, out, meta, device).fit()


def check_teacher_fits(meta: dict, robot: RobotSpec, ds: Dataset, where: Path) -> None:
    """Refuse a teacher made for another robot or cell size than the dataset's: its soft labels
    would teach the student another robot's terrain, or patches of another scale."""
    res = ds.tile(0)[0].resolution
    if not np.isclose(float(meta["resolution"]), res):
        raise MtrmapError(
            f"teacher {where} reads {meta['resolution']} m cells, the dataset {ds.root} has "
            f"{res} m: distil a teacher trained at the dataset's resolution"
        )
    if to_dict(ds.robot()) != to_dict(robot):
        raise MtrmapError(
            f"teacher {where} was trained for robot {robot.name!r}, the dataset "
            f"{ds.root} was simulated with {ds.robot().name!r} (another body): distil a teacher "
            "of the dataset's robot (mtrmap train-teacher on it)"
        )


def _views(folder: Path, key: dict, mount, cfg: StudentConfig, tiles, robot) -> SensorViews | None:
    """The lidar views of ``tiles``' training tiles (built where missing), or None without
    privileged distillation."""
    if not cfg.sensor.enabled:
        return None
    views = SensorViews(folder, cfg.sensor, key, mount)
    views.build(tiles, training_tiles(tiles), cfg.train.seed, robot)
    return views


def _unlabelled_tiles(root: Path, ds: Dataset, cfg: StudentConfig) -> tuple[UnlabelledTiles, dict]:
    """The run's unlabelled tiles, made where missing (the dataset's tile size and cell), and
    the key their caches share."""
    emap = ds.tile(0)[0]
    size_m = round(emap.shape[0] * emap.resolution, 6)
    n = len(training_tiles(ds))
    tiles = make_unlabelled_tiles(root, cfg.unlabelled, n, size_m, emap.resolution,
                                  cfg.exclude_kinds)  # fmt: skip
    return tiles, unlabelled_key(cfg.unlabelled, n, size_m, emap.resolution)


class SoftLabeller:
    """A teacher's soft labels on the distillation crops of a set of tiles, cached by key."""

    def __init__(
        self, teacher: nn.Module, path: Path, robot: RobotSpec, cfg: StudentConfig, device
    ):
        self.teacher, self.robot, self.cfg, self.device = teacher, robot, cfg, device
        self.teacher_sha256 = teacher_sha256(path)

    def crops(self, tiles, views, cache: Path, key: dict, cfg: StudentConfig | None = None,
              stream: int = DATASET_STREAM):  # fmt: skip
        """(x (N, C, C), grid (N, 8, g, g) teacher P on the clean terrain, supervise (N, 8, g,
        g)) of the crops of ``tiles`` (a dataset, or unlabelled tiles), by ``cfg`` (default:
        the labeller's); ``key`` names the tiles (the cache holds nothing else's)."""
        cfg = cfg or self.cfg
        crops = distillation_crops(tiles, cfg, cfg.train.seed, views, self.robot,
                                   self.teacher.cfg.patch_cells, stream)  # fmt: skip
        key = {
            **key,
            "teacher_sha256": self.teacher_sha256,
            "crops": [
                cfg.crops_per_tile,
                cfg.crop_outputs,
                cfg.supervise_stride,
                cfg.soft_label_chunk,
            ]
            + ([cfg.feature_crop_fraction] if cfg.feature_crop_fraction else [])
            + ([cfg.crop_kind_weights] if cfg.crop_kind_weights else [])
            + ([to_dict(cfg.sensor)] if cfg.sensor.enabled else [])
            + ([sorted(cfg.exclude_kinds)] if cfg.exclude_kinds else []),
            "seed": cfg.train.seed,
        }
        part = {k: crops[k] for k in ("tile_index", "row0", "col0")}
        grid = soft_labels(tiles, part, self.teacher, cache, key, self.robot, cfg, self.device)
        return training_crops(tiles, crops, cfg, views), grid, crops["supervise"]
