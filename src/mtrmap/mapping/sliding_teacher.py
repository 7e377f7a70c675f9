"""The paper's slow reference: an MTrMap from the teacher, cell by cell and heading by heading.

For every cell and each of the 8 headings, the uni-directional patch is cut (rotated,
bilinear) and classified by UniTraT, batched as far as memory allows. It exists so that the
student's speed-up is a measured ratio, and as a check of the student against its teacher.
"""

from __future__ import annotations

import numpy as np

from mtrmap.data.patches import uni_patches
from mtrmap.grid import HEADINGS_RAD, NUM_DIRECTIONS, ElevationMap, MTrMap
from mtrmap.models.unitrat import UniTraT, predict_traversable
from mtrmap.robot import RobotSpec


def sliding_window_teacher(
    teacher: UniTraT,
    emap: ElevationMap,
    robot: RobotSpec,
    device="cpu",
    batch: int = 4096,
    margin: int = 22,
) -> MTrMap:
    """(8, H, W) teacher P(traversable) for every cell at least ``margin`` cells from the edge,
    from the teacher's ``patch_cells`` patches centred at the robot's
    :attr:`~mtrmap.robot.RobotSpec.uni_patch_centre_u_m`."""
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
                teacher.cfg.patch_cells,
                robot.uni_patch_centre_u_m,
            )
            p = predict_traversable(teacher, patches, device, batch)
            p[np.isnan(patches).any(axis=(1, 2))] = np.nan
            probs.append(p)
        trav[k, margin : rows - margin, margin : cols - margin] = np.concatenate(probs).reshape(
            rr.shape
        )
    return MTrMap(resolution=emap.resolution, origin=emap.origin, trav=trav, model_id="teacher")
