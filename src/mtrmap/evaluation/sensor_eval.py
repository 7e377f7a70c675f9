"""Scoring on the maps a robot's lidar makes: ``mtrmap evaluate --sensor``.

Each test tile is scanned from ``trajectories`` random trajectories (:mod:`mtrmap.sensing`,
the sensor of the command line); every scan is a lidar map with rings, shadows, noise and
drift. The labels stay the physics labels of the clean tile. A sample (cell, heading) counts
as *observed* in a scan when at least ``observed_threshold`` of the robot's footprint there got
a return (:mod:`mtrmap.data.observed`, the policy the mask student maps with). On the
observed samples of every scan:

- coverage: the share that gets a value from the model;
- accuracy, balanced accuracy and the false-traversable rate (predicted traversable where the
  simulation says not, over the non-traversable samples) of the samples it covers.

Models: students, each with its own hole filling (``fill_holes``; a mask-input student needs
none), mapped exactly as ``mtrmap map`` maps; the geometric baseline through the uni patch of
the same lidar map after the same hole filling as the first clean-map student (a patch with an
unknown cell gives no value). Each student is also scored on the clean tiles for comparison.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from mtrmap.data.dataset import Dataset
from mtrmap.data.observed import DEFAULT_OBSERVED_THRESHOLD, observed_fraction
from mtrmap.data.patches import sample_uni_patches
from mtrmap.errors import MtrmapError
from mtrmap.evaluation.baseline import checkpoint_baseline, thresholds_of
from mtrmap.evaluation.evaluate import load_split, mapped_outputs
from mtrmap.fsutil import atomic_write_bytes
from mtrmap.mapping.geometric import features
from mtrmap.mapping.mtrmapper import MTrMapper, fill_small_holes
from mtrmap.models.checkpoint import read_meta
from mtrmap.train.metrics import balanced_threshold, scores_at

_SCAN_STREAM = 0x5CA7


@dataclass(frozen=True)
class SensorEvalConfig:
    """How the test tiles are scanned: ``trajectories`` per tile of ``poses`` poses,
    ``step_m`` apart; the unknown policy's ``observed_threshold``."""

    trajectories: int = 3
    poses: int = 20
    step_m: float = 1.0
    observed_threshold: float = DEFAULT_OBSERVED_THRESHOLD
    seed: int = 0


def scan_tiles(samples, lidar, cfg: SensorEvalConfig, robot):
    """Yield (tile, trajectory, lidar heights (H, W)) for every test tile and trajectory."""
    from mtrmap.sensing.scan import scan_terrain
    from mtrmap.sensing.trajectory import random_trajectory

    for t, terrain in samples.tiles.items():
        for j in range(cfg.trajectories):
            rng = np.random.default_rng(
                np.random.SeedSequence(cfg.seed, spawn_key=(_SCAN_STREAM, t, j))
            )
            poses = random_trajectory(terrain, cfg.poses, rng, step_m=cfg.step_m)
            yield t, j, scan_terrain(terrain, poses, lidar, rng=rng, robot=robot).elevation


@dataclass(frozen=True)
class LidarScan:
    """One scan of a tile and the split's samples on it.

    tile: tile index; sel: (n,) indices of the tile's samples in the split; heights: the lidar
    map (ElevationMap, NaN unseen); where: (d, r, c) (n,) heading bin, row, col of each sample;
    observed / observed_ahead: (n,) observed share of the footprint at the sample's heading
    and at the opposite heading (the terrain ahead).
    """

    tile: int
    sel: np.ndarray
    heights: object
    where: tuple[np.ndarray, np.ndarray, np.ndarray]
    observed: np.ndarray
    observed_ahead: np.ndarray


def lidar_samples(samples, lidar, cfg: SensorEvalConfig, robot, progress: str = "scans"):
    """Yield a :class:`LidarScan` for every tile and trajectory of :func:`scan_tiles`."""
    cols = samples.cols
    scans = len(samples.tiles) * cfg.trajectories
    for t, _, smap in tqdm(scan_tiles(samples, lidar, cfg, robot), total=scans, desc=progress):
        sel = np.nonzero(cols["tile_index"] == t)[0]
        d, r, c = cols["direction"][sel].astype(int), cols["row"][sel], cols["col"][sel]
        obs = observed_fraction(
            np.isfinite(smap.heights), smap.resolution, robot.length_m, robot.width_m
        )
        yield LidarScan(t, sel, smap, (d, r, c), obs[d, r, c], obs[(d + 4) % 8, r, c])


def evaluate_sensor(
    students: dict[str, tuple[Path, int]],
    data: str | Path,
    lidar,
    cfg: SensorEvalConfig = SensorEvalConfig(),
    split: str = "test",
    json_out: str | Path | None = None,
    thresholds: dict[str, float] | None = None,
) -> dict:
    """Coverage and scores of each student (name -> (checkpoint, fill_holes cells)) and of the
    geometric baseline on lidar maps of ``split``'s tiles; see the module docstring.

    ``thresholds`` (name -> tau, e.g. from :func:`operating_points`): also score those
    students at "P >= tau is traversable", on the lidar maps and on the clean tiles
    (``operating_point`` of their entry). The baseline's thresholds are already fitted for
    balanced accuracy, so it is at its operating point in both."""
    ds = Dataset(data)
    samples = load_split(ds, split)
    robot = ds.robot()
    cols, truth = samples.cols, samples.traversable
    mappers = {
        name: (MTrMapper.from_checkpoint(path, observed_threshold=cfg.observed_threshold), fill)
        for name, (path, fill) in students.items()
    }
    baseline_fill, baseline = _baseline(students, mappers)
    scans = len(samples.tiles) * cfg.trajectories
    preds = {name: [] for name in [*mappers, "geometric"]}
    clean = {name: mapped_outputs(mapper, samples) for name, (mapper, _) in mappers.items()}
    clean_at = {name: [] for name in mappers}  # the clean tiles at each scan's samples
    observed_all, border_all, truth_all = [], [], []
    for scan in lidar_samples(samples, lidar, cfg, robot):
        t, sel, smap, (d, r, c) = scan.tile, scan.sel, scan.heights, scan.where
        observed_all.append(scan.observed >= cfg.observed_threshold)
        # the border of the unknown: the footprint behind the cell was seen, the terrain
        # ahead of it (the footprint of the opposite heading) was not, e.g. behind a drop
        border_all.append(scan.observed_ahead < cfg.observed_threshold)
        truth_all.append(truth[sel])
        for name, (mapper, fill) in mappers.items():
            preds[name].append(mapper.map(smap, fill_holes_cells=fill).mtrmap.trav[d, r, c])
            clean_at[name].append(clean[name][sel])
        if baseline is not None:
            filled = smap.replace(heights=fill_small_holes(smap.heights, baseline_fill)[0])
            part = {k: v[sel] for k, v in cols.items()}
            patches = sample_uni_patches(
                part, {t: filled}.__getitem__, baseline["patch_cells"], robot
            )
            known = ~np.isnan(patches).any(axis=(1, 2))
            p = np.full(len(sel), np.nan, np.float32)
            p[known] = thresholds_of(baseline).predict(
                features(patches[known], smap.resolution, robot.width_m)
            )
            preds["geometric"].append(p)
    observed, truth_obs = np.concatenate(observed_all), np.concatenate(truth_all)
    border = observed & np.concatenate(border_all)
    if not observed.any():
        raise MtrmapError("no sample was observed in any scan: use more --poses or trajectories")
    results = {
        "split": split,
        "dataset": str(data),
        "lidar": lidar.name,
        "config": cfg.__dict__,
        "scans": scans,
        "samples_per_scan_total": int(len(truth)),
        "observed_samples": int(observed.sum()),
        "observed_share": float(observed.mean()),
        "border_samples": int(border.sum()),
        "models": {},
    }
    for name, parts in preds.items():
        if not parts:
            continue
        p = np.concatenate(parts)
        entry = scores_at(truth_obs[observed], p[observed])
        entry["border"] = scores_at(truth_obs[border], p[border])
        entry["border"]["confident_false_traversable_rate"] = _confident_false(
            truth_obs[border], p[border]
        )
        if name in students:
            path, fill = students[name]
            entry.update(checkpoint=str(path), fill_holes_cells=fill)
            entry["clean"] = scores_at(truth, clean[name])
            # the same model on the clean tiles, at the samples each scan observed
            entry["clean_observed"] = scores_at(
                truth_obs[observed], np.concatenate(clean_at[name])[observed]
            )
            entry["unseen_penalty"] = mappers[name][0].unseen_penalty
            if thresholds and name in thresholds:
                tau = thresholds[name]
                entry["operating_point"] = {
                    "threshold": tau,
                    **scores_at(truth_obs[observed], p[observed], tau),
                    "clean": scores_at(truth, clean[name], tau),
                }
        else:
            entry["fill_holes_cells"] = baseline_fill
        results["models"][name] = entry
    if json_out:
        atomic_write_bytes(Path(json_out), (json.dumps(results, indent=2) + "\n").encode())
    return results


def _baseline(students, mappers):
    """(fill, entry) of the geometric baseline: the thresholds the first student carries
    (refitted thresholds come from the run's training data), with the hole filling of the
    first clean-map student (else none)."""
    entry = None
    for path, _ in students.values():
        if (entry := checkpoint_baseline(path)) is not None:
            break
    fills = [fill for mapper, fill in mappers.values() if not mapper.mask_input]
    return (fills[0] if fills else 0), entry


def operating_points(students: dict[str, tuple[Path, int]], data, split: str = "val") -> dict:
    """{name: tau}: each student's balanced operating point (:func:`balanced_threshold`),
    fitted on its MTrMap of ``split``'s clean tiles (the validation split: never the one
    it is then scored on)."""
    samples = load_split(Dataset(data), split)
    out = {}
    for name, (path, _) in students.items():
        p = mapped_outputs(MTrMapper.from_checkpoint(path), samples)
        out[name] = balanced_threshold(samples.traversable, p)
    return out


def _confident_false(truth: np.ndarray, p: np.ndarray, confident: float = 0.8) -> float:
    """Share of the non-traversable samples given P >= ``confident`` (NaN: none to count)."""
    non = ~truth & np.isfinite(p)
    return float((p[non] >= confident).mean()) if non.any() else float("nan")


def format_sensor_table(results: dict) -> str:
    lines = [
        f"lidar maps ({results['lidar']}) of {results['scans']} scans of the "
        f"{results['split']} tiles; {results['observed_samples']} observed samples "
        f"({results['observed_share']:.1%} of all)",
        f"{'model':<22} {'fill':>5} {'coverage':>9} {'accuracy':>9} {'balanced':>9} "
        f"{'false trav':>10} | clean: {'accuracy':>9} {'balanced':>9} {'false trav':>10} "
        f"| clean, same samples: {'balanced':>9} {'false trav':>10}",
    ]
    for name, m in results["models"].items():
        clean, same = m.get("clean", {}), m.get("clean_observed", {})
        lines.append(
            f"{name:<22} {m['fill_holes_cells']:>5} {m['coverage']:>9.1%} "
            f"{_pct(m, 'accuracy')} {_pct(m, 'balanced_accuracy')} "
            f"{_pct(m, 'false_traversable_rate', 10)} | clean: {_pct(clean, 'accuracy')} "
            f"{_pct(clean, 'balanced_accuracy')} {_pct(clean, 'false_traversable_rate', 10)} "
            f"| clean, same samples: {_pct(same, 'balanced_accuracy')} "
            f"{_pct(same, 'false_traversable_rate', 10)}"
        )
    for name, m in results["models"].items():
        if op := m.get("operating_point"):
            clean = op["clean"]
            lines.append(
                f"{name + ' at P >= ' + format(op['threshold'], '.2f'):<22} {'':>5} "
                f"{op['coverage']:>9.1%} {_pct(op, 'accuracy')} {_pct(op, 'balanced_accuracy')} "
                f"{_pct(op, 'false_traversable_rate', 10)} | clean: {_pct(clean, 'accuracy')} "
                f"{_pct(clean, 'balanced_accuracy')} {_pct(clean, 'false_traversable_rate', 10)}"
            )
    penalties = [
        f"{name} {m['unseen_penalty']:.2f}"
        for name, m in results["models"].items()
        if m.get("unseen_penalty")
    ]
    if penalties:
        lines.append(
            f"unseen penalty (logits per unseen share of the footprint): {', '.join(penalties)}"
        )
    lines.append(
        f"border of the unknown (footprint seen, terrain ahead not): "
        f"{results['border_samples']} samples"
    )
    for name, m in results["models"].items():
        b = m["border"]
        lines.append(
            f"  {name:<20} coverage {b['coverage']:.1%}, balanced "
            f"{_pct(b, 'balanced_accuracy', 0)}, false trav {_pct(b, 'false_traversable_rate', 0)}"
            f", P >= 0.8 where not traversable {b['confident_false_traversable_rate']:.1%}"
        )
    return "\n".join(lines)


def _pct(m: dict, key: str, width: int = 9) -> str:
    return f"{m[key]:>{width}.2%}" if key in m else f"{'-':>{width}}"


def student_kind(path: Path) -> str:
    """'mask' for a student that reads the unknown mask, else 'clean'."""
    return "mask" if read_meta(path).get("model", {}).get("mask_input") else "clean"
