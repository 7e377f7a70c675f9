"""Privileged distillation on simulated lidar maps (UMTraDistill extended; README, "Maps as
robots see them").

The teacher keeps seeing the clean terrain and its soft labels come from it; the student sees
what a robot's lidar would have made of the same crop. For every training tile,
``views_per_tile`` lidar maps are simulated (:func:`mtrmap.sensing.scan.scan_terrain`), each
from its own random trajectory with a randomised sensor (preset, mount height, range noise,
dropout, pose drift, fusion). They are cached beside the run, one ``.npz`` per view, written
atomically and keyed by the config and dataset, so an interrupted run resumes and a changed
config never mixes in.

A share ``fraction`` of the training crops then takes its input from one of these maps,
centred where the robot saw enough to be asked (some heading's footprint at least
``min_observed`` observed); a supervised cell and heading whose footprint is less observed than
that carries no loss, since the unknown policy would never show its output.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from mtrmap.config import require, to_dict
from mtrmap.data.observed import observed_fraction
from mtrmap.errors import MtrmapError
from mtrmap.fsutil import keyed_cache, save_npz
from mtrmap.grid import ElevationMap
from mtrmap.robot import RobotSpec
from mtrmap.workers import interruptible_map, resolve_workers, worker_pool

_VIEW_STREAM = 0x5E45


@dataclass(frozen=True)
class SensorTrainingConfig:
    """Which lidar maps the student trains on (all ranges [min, max], drawn uniformly per view).

    Attributes:
        fraction: share of the training crops whose input is a lidar map (0: the paper's
            clean maps only).
        views_per_tile: lidar maps per training tile, each its own trajectory and sensor.
        poses: poses per trajectory (one lidar turn each).
        step_m: distance between poses (m).
        lidars: presets drawn from (:data:`mtrmap.sensing.lidar.LIDAR_PRESETS`).
        mount_z_m: optical centre above the ground (m); the robot's is 0.645.
        noise_scale: factor on the preset's range noise.
        dropout: probability that a return is lost.
        drift_xy_std_m: pose-estimate random walk per pose (m).
        mean_fusion_prob: probability that a view fuses with the mean (else max).
        min_observed: crops are centred, and cells supervised per heading, only where the
            footprint is at least this observed.
    """

    fraction: float = 0.0
    views_per_tile: int = 3
    poses: tuple[int, int] = (6, 16)
    step_m: tuple[float, float] = (0.6, 1.5)
    lidars: tuple[str, ...] = ("vlp16", "os1-32")
    mount_z_m: tuple[float, float] = (0.45, 0.9)
    noise_scale: tuple[float, float] = (0.5, 2.0)
    dropout: tuple[float, float] = (0.0, 0.1)
    drift_xy_std_m: tuple[float, float] = (0.0, 0.01)
    mean_fusion_prob: float = 0.7
    min_observed: float = 0.25

    def __post_init__(self) -> None:
        require(
            self,
            fraction="[0, 1]",
            views_per_tile="[1, 1000]",
            mean_fusion_prob="[0, 1]",
            min_observed="[0, 1]",
        )
        from mtrmap.sensing.lidar import LIDAR_PRESETS

        for name in self.lidars:
            if name not in LIDAR_PRESETS:
                raise MtrmapError(
                    f"SensorTrainingConfig.lidars: no preset {name!r} (presets: "
                    f"{', '.join(LIDAR_PRESETS)})"
                )
        if not self.lidars:
            raise MtrmapError("SensorTrainingConfig.lidars needs at least one preset")
        for name in ("poses", "step_m", "mount_z_m", "noise_scale", "dropout", "drift_xy_std_m"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo <= hi):
                raise MtrmapError(
                    f"SensorTrainingConfig.{name} must be a range [min, max] with "
                    f"0 <= min <= max, got {[lo, hi]}"
                )
        if self.poses[0] < 1 or self.step_m[1] <= 0 or self.mount_z_m[0] <= 0:
            raise MtrmapError(
                "SensorTrainingConfig needs at least 1 pose, a positive step_m and a mount "
                "above the ground"
            )
        if self.dropout[1] >= 1:
            raise MtrmapError("SensorTrainingConfig.dropout must stay below 1")

    @property
    def enabled(self) -> bool:
        return self.fraction > 0


def draw_view(cfg: SensorTrainingConfig, rng: np.random.Generator, mount=None):
    """(lidar, scan config, pose count, step) of one randomised view. ``mount`` (the robot
    file's :class:`~mtrmap.robots.SensorSpec`; None: the Hunter SE's, 0.645 m up at the
    centre) places the lidar: ``cfg.mount_z_m`` is a range about the Hunter SE's height,
    scaled by the robot's own, and the offset and tilt are the robot's."""
    from mtrmap.sensing.lidar import ROBOT_LIDAR_HEIGHT_M, lidar_preset
    from mtrmap.sensing.scan import ScanConfig

    base = lidar_preset(str(rng.choice(cfg.lidars)))
    scale = 1.0 if mount is None else mount.z_m / ROBOT_LIDAR_HEIGHT_M
    if mount is not None:
        base = replace(base, mount_x_m=mount.x_m, mount_y_m=mount.y_m,
                       mount_roll_deg=mount.roll_deg, mount_pitch_deg=mount.pitch_deg)  # fmt: skip
    lidar = replace(
        base,
        mount_z_m=float(rng.uniform(*cfg.mount_z_m)) * scale,
        range_noise_std_m=base.range_noise_std_m * float(rng.uniform(*cfg.noise_scale)),
        dropout_prob=float(rng.uniform(*cfg.dropout)),
    )
    scan = ScanConfig(
        fusion="mean" if rng.random() < cfg.mean_fusion_prob else "max",
        drift_xy_std_m=float(rng.uniform(*cfg.drift_xy_std_m)),
    )
    poses = int(rng.integers(cfg.poses[0], cfg.poses[1] + 1))
    return lidar, scan, poses, float(rng.uniform(*cfg.step_m))


def view_heights(
    terrain: ElevationMap,
    cfg: SensorTrainingConfig,
    seed: int,
    tile: int,
    view: int,
    robot,
    mount=None,
) -> tuple[np.ndarray, dict]:
    """(H, W) float32 heights of one lidar view of ``terrain`` (NaN = no return) and what was
    drawn for it; a pure function of (seed, tile, view, the robot's lidar ``mount``)."""
    from mtrmap.sensing.scan import scan_terrain
    from mtrmap.sensing.trajectory import random_trajectory

    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(_VIEW_STREAM, tile, view)))
    lidar, scan, count, step = draw_view(cfg, rng, mount)
    poses = random_trajectory(terrain, count, rng, step_m=step)
    smap = scan_terrain(terrain, poses, lidar, scan, rng, robot)
    drawn = {"lidar": lidar.name, "mount_z_m": lidar.mount_z_m, "poses": count, "step_m": step}
    drawn.update(fusion=scan.fusion, known=smap.known_fraction)
    return smap.elevation.heights, drawn


def _write_view(job) -> Path:
    """Simulate one view and write it atomically (a worker's job). ``opener(root)`` reads the
    tiles: a :class:`~mtrmap.data.Dataset`, or the unlabelled tiles of a student's run."""
    opener, root, cfg, seed, tile, view, robot, mount, path = job
    heights, drawn = view_heights(opener(root).tile(tile)[0], cfg, seed, tile, view, robot, mount)
    save_npz(path, {"heights": heights, "drawn": np.array(json.dumps(drawn))})
    return path


class SensorViews:
    """The cached lidar views of a dataset's training tiles, or of a student's unlabelled tiles
    (see the module docstring)."""

    def __init__(self, folder: Path, cfg: SensorTrainingConfig, key: dict, mount=None):
        """``mount``: the robot's lidar (:class:`~mtrmap.robots.SensorSpec`; None or the
        Hunter SE's keep the key of views made before robot files had sensors)."""
        from mtrmap.robots import SensorSpec

        self.cfg = cfg
        self.mount = None if mount is None or mount == SensorSpec() else mount
        key = {**key, "sensor": to_dict(cfg)}
        if self.mount is not None:
            key["mount"] = to_dict(self.mount)
        self.folder = keyed_cache(folder, key, "lidar views of another config or dataset")

    def path(self, tile: int, view: int) -> Path:
        return self.folder / f"tile_{tile:05d}_view_{view:02d}.npz"

    def build(self, ds, tiles, seed: int, robot: RobotSpec, workers: int = 0) -> None:
        """Simulate every missing view over ``workers`` processes (0 = every core; progress
        bar); finished ones are kept, so an interrupted build resumes."""
        todo = [
            (type(ds), Path(ds.root), self.cfg, seed, t, v, robot, self.mount, self.path(t, v))
            for t in tiles
            for v in range(self.cfg.views_per_tile)
            if self._read(self.path(t, v)) is None
        ]
        workers = min(resolve_workers(workers), len(todo))
        with tqdm(total=len(todo), desc="lidar views", unit="view") as bar:
            if workers <= 1:
                for job in todo:
                    _write_view(job)
                    bar.update()
                return
            with worker_pool(workers) as pool:
                for _ in interruptible_map(pool, _write_view, todo):
                    bar.update()

    def _read(self, path: Path) -> np.ndarray | None:
        """A view's heights, or None when missing or damaged (a cache: it is made again)."""
        if not path.is_file():
            return None
        try:
            with np.load(path, allow_pickle=False) as data:
                return data["heights"].astype(np.float32)
        except (OSError, ValueError, KeyError, EOFError) as err:
            tqdm.write(f"{path} is damaged ({err}); simulating it again")
            return None

    def heights(self, tile: int, view: int) -> np.ndarray:
        heights = self._read(self.path(tile, view))
        if heights is None:
            raise MtrmapError(f"lidar view {self.path(tile, view)} is missing; rerun to make it")
        return heights

    def observed(self, tile: int, view: int, resolution: float, robot: RobotSpec) -> np.ndarray:
        """(8, H, W) footprint observed fraction of a view (8.8 MB for a 21 m tile, so it is
        computed when asked, not kept)."""
        known = np.isfinite(self.heights(tile, view))
        return observed_fraction(known, resolution, robot.length_m, robot.width_m)
