"""How well a distilled student fits its teacher on the rarest directional pattern, in its own
training crops: the cells where the teacher says "traversable lengthwise only" (exactly one
opposite pair of headings traversable, the centre band of a path the robot just fits on).

    python experiments/distill_fit.py RUN [--student CHECKPOINT] [--crops 400]

RUN is a pipeline run folder (it reads RUN/pipeline.yaml, RUN/data and the cached soft labels
in RUN/student/soft_labels). Prints how many supervised cells carry the pattern, and on how
many of them (in up to --crops training crops) the student's 8 headings match the teacher's
(P > 0.5), with its mean P(traversable) toward the two lengthwise headings. A student that
underfits this pattern in its own training set cannot be expected to get it right on new maps.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
import yaml

from mtrmap.config import from_dict
from mtrmap.data.dataset import Dataset
from mtrmap.grid import NUM_DIRECTIONS
from mtrmap.hardware import machine_summary
from mtrmap.models.multitcnn import traversable_probability
from mtrmap.models.registry import load_model
from mtrmap.train.distill import (
    StudentConfig,
    distillation_crops,
    supervised_positions,
    training_crops,
)


def lengthwise_only(p: np.ndarray) -> np.ndarray:
    """(N,) bool of (N, 8) P(traversable): exactly one opposite pair of headings above 0.5."""
    t = p > 0.5
    return (t.sum(axis=1) == 2) & ((t[:, :4] & t[:, 4:]).sum(axis=1) == 1)


def cells(grid: np.ndarray) -> np.ndarray:
    """(N, 8, g, g) -> (N * g * g, 8)."""
    return grid.transpose(0, 2, 3, 1).reshape(-1, NUM_DIRECTIONS)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("run", type=Path, help="pipeline run folder")
    parser.add_argument("--student", help="student checkpoint (default: RUN/student/best)")
    parser.add_argument("--crops", type=int, default=400, help="training crops to run")
    args = parser.parse_args()
    student = Path(args.student or args.run / "student" / "best")
    config = yaml.safe_load((args.run / "pipeline.yaml").read_text())["student"]
    cfg = from_dict(StudentConfig, config, where="student config")
    ds = Dataset(args.run / "data")
    crops = distillation_crops(ds, cfg, cfg.train.seed)
    chunks = sorted((args.run / "student" / "soft_labels").glob("chunk_*.npy"))
    grid = np.concatenate([np.load(c) for c in chunks])
    flat = cells(grid)
    known = np.isfinite(flat).all(axis=1)
    pattern = known & lengthwise_only(np.nan_to_num(flat))
    print(f"{known.sum()} supervised cells, {pattern.sum()} with the lengthwise-only pattern")

    pos = supervised_positions(cfg)
    chosen = np.unique(np.nonzero(pattern)[0] // len(pos) ** 2)[: args.crops]
    x = training_crops(ds, {k: v[chosen] for k, v in crops.items()}, cfg)
    with torch.no_grad():
        out = traversable_probability(load_model(student)(torch.from_numpy(x))).numpy()
    s, t = cells(out[:, :, pos[:, None], pos[None, :]]), cells(grid[chosen])
    sel = np.isfinite(t).all(axis=1) & lengthwise_only(np.nan_to_num(t))
    matched = ((s[sel] > 0.5) == (t[sel] > 0.5)).all(axis=1).mean()
    along = s[sel][t[sel] > 0.5].mean()
    print(
        f"student {student}: on {sel.sum()} of them (in {len(chosen)} training crops) the "
        f"8-heading pattern matches on {100 * matched:.0f} %, mean P toward the two lengthwise "
        f"headings {along:.2f}"
    )
    print(f"machine: {machine_summary()}")


if __name__ == "__main__":
    main()
