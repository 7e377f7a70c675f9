"""The paper's slow reference: an MTrMap from the teacher, cell by cell and heading by heading.

For every cell and each of the 8 headings, the uni-directional patch is cut (rotated,
bilinear) and classified by UniTraT, batched as far as memory allows. It exists so that the
student's speed-up is a measured ratio, and as a check of the student against its teacher.
"""

from __future__ import annotations

import numpy as np
import torch

from mtrmap.data.patches import uni_patches
from mtrmap.grid import HEADINGS_RAD, NUM_DIRECTIONS, ElevationMap, MTrMap
from mtrmap.models.unitrat import predict_traversable


def sliding_window_teacher(
    teacher: torch.nn.Module,
    emap: ElevationMap,
    robot_length_m: float,
    device="cpu",
    batch: int = 4096,
    margin: int = 22,
) -> MTrMap:
    """(8, H, W) teacher P(traversable) for every cell at least ``margin`` cells from the edge."""
    rows, cols = emap.shape
    rr, cc = np.mgrid[margin : rows - margin, margin : cols - margin]
    x, y = emap.cell_to_world(rr.ravel(), cc.ravel())
    trav = np.full((NUM_DIRECTIONS, rows, cols), np.nan, np.float32)
    for k in range(NUM_DIRECTIONS):
        probs = []
        for s in range(0, x.size, batch):
            patches = uni_patches(
                emap,
                x[s : s + batch],
                y[s : s + batch],
                np.full(min(batch, x.size - s), HEADINGS_RAD[k]),
                27,
                -robot_length_m / 2,
            )
            p = predict_traversable(teacher, patches, device, batch)
            p[np.isnan(patches).any(axis=(1, 2))] = np.nan
            probs.append(p)
        trav[k, margin : rows - margin, margin : cols - margin] = np.concatenate(probs).reshape(
            rr.shape
        )
    return MTrMap(resolution=emap.resolution, origin=emap.origin, trav=trav, model_id="teacher")
