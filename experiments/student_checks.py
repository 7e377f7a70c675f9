"""Students side by side on what the release recipe selects them by and what they must get right:
validation scores, the narrow raised paths, and how far they are from exact symmetry.

    python experiments/student_checks.py --data runs/v03/data CKPT [CKPT ...]

For each student checkpoint:

- validation (the 20,000 samples the distillation validates on): log-likelihood of the physics
  labels (logged beside ``best/``'s selection score), accuracy and balanced accuracy at P = 0.5;
- the raised 0.3 m paths 0.68-1.0 m wide along x and along the diagonal
  (``mtrmap.terrain.probes.narrow_path``; the simulation says traversable lengthwise only):
  P at the centre cell for the two lengthwise headings, and whether all 8 are on the right side
  of 0.5;
- symmetry: the largest |P| difference between the map of a turned or mirrored showcase scene
  and the turned or mirrored map (PyTorch fp32; 0 up to rounding for a symmetric student).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from mtrmap.data.dataset import Dataset  # noqa: E402
from mtrmap.grid import ElevationMap  # noqa: E402
from mtrmap.hardware import machine_summary  # noqa: E402
from mtrmap.mapping.mtrmapper import MTrMapper  # noqa: E402
from mtrmap.models.registry import load_model  # noqa: E402
from mtrmap.terrain import probes as probe_terrains  # noqa: E402
from mtrmap.terrain.showcase import showcase_scene  # noqa: E402
from mtrmap.train.distill import _val_set, validation_scores  # noqa: E402
from mtrmap.train.patch_predict import student_probabilities  # noqa: E402

PATHS = [(axis, along, w) for axis, along in ((0.0, 0), (math.pi / 4, 1)) for w in (17, 19, 21, 25)]


def validation(path: Path, val) -> dict:
    crops, directions, truth = val
    p = student_probabilities(load_model(path), crops, "cpu")[
        np.arange(len(directions)), directions
    ]
    return validation_scores(truth, p)


def paths(mapper: MTrMapper) -> list[str]:
    out = []
    for axis, along, width in PATHS:
        emap = probe_terrains.narrow_path(width, height_m=0.3, axis_rad=axis)
        row, col = probe_terrains.centre_cell(emap)
        p = mapper(emap).trav[:, row, col]
        ends = [along, along + 4]
        ok = (p[ends] > 0.5).all() and (np.delete(p, ends) < 0.5).all()
        name = f"{'diagonal' if along else 'along x'} {width * 0.04:.2f} m"
        out.append(f"{name}: {p[along]:.2f} / {p[along + 4]:.2f} {'ok' if ok else 'WRONG'}")
    return out


def symmetry_error(mapper: MTrMapper) -> float:
    scene, _ = showcase_scene()
    heights = scene.heights[:201, :201]
    k = np.arange(8)
    base = mapper(ElevationMap.from_array(heights, scene.resolution)).trav
    worst = 0.0
    for turns, mirror in [(t, m) for t in range(4) for m in (False, True)][1:]:
        h = np.rot90(heights, -turns)
        want = np.rot90(base[(k - 2 * turns) % 8], -turns, axes=(1, 2))
        if mirror:
            h, want = h[::-1], want[(-k) % 8][:, ::-1]
        got = mapper(ElevationMap.from_array(np.ascontiguousarray(h), scene.resolution)).trav
        worst = max(worst, float(np.nanmax(np.abs(got - want))))
    return worst


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoints", type=Path, nargs="+")
    parser.add_argument("--data", type=Path, required=True, help="the dataset they were trained on")
    args = parser.parse_args()
    print(machine_summary())
    val = _val_set(Dataset(args.data), 20_000)
    for path in args.checkpoints:
        mapper = MTrMapper.from_checkpoint(path, backend="torch", precision="fp32")
        v = validation(path, val)
        print(
            f"{path}: validation log-likelihood {v['log_likelihood']:.4f}, accuracy "
            f"{v['accuracy']:.2%}, balanced {v['balanced_accuracy']:.2%}; symmetry error "
            f"{symmetry_error(mapper):.1e}"
        )
        for line in paths(mapper):
            print(f"  {line}")


if __name__ == "__main__":
    main()
