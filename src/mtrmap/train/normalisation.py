"""The gradient encoding's normalisation (mu, sigma), estimated from a dataset's training patches.

Run once per dataset (``mtrmap encoding-stats``); the result goes into a model config's
``grad_mu_m`` / ``grad_sigma_m``.
"""

from __future__ import annotations

import numpy as np

from mtrmap.data.dataset import Dataset
from mtrmap.data.patches import split_patches
from mtrmap.models.encoding import neighbour_differences
from mtrmap.models.unitrat import UniTraTConfig


def estimate_normalisation(
    ds: Dataset, limit: int = 20000, size: int = UniTraTConfig.patch_cells
) -> tuple[float, float]:
    """(mu, sigma) in metres of the neighbour differences over a dataset's training patches
    (``size`` x ``size`` uni-directional patches, at most ``limit`` of them)."""
    patches, _, _ = split_patches(ds, "train", size, ds.robot(), limit=limit)
    g = neighbour_differences(patches).numpy()
    g = g[np.isfinite(g)]
    return float(g.mean()), float(g.std())
