"""One sample: place, settle, drive, measure (docs/design.md §5).

A :class:`RawOutcome` keeps every measurement the label rules use, so labels can be re-derived
under other thresholds without re-simulating (:mod:`mtrmap.labels`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from mtrmap.grid import ElevationMap
from mtrmap.sim.config import SimConfig
from mtrmap.sim.mujoco_scene import TerrainScene, import_mujoco
from mtrmap.sim.placement import Placement, footprint_has_unknown, place


@dataclass(frozen=True)
class RawOutcome:
    """What one rollout measured (SI units, radians).

    Attributes:
        settle_time_s: how long the zero-command hold lasted.
        settle_displacement_m: base displacement during the hold (3-D).
        settle_roll_rad, settle_pitch_rad: |roll|, |pitch| at the end of the hold.
        settle_speed_mps: base speed at the end of the hold (> 0: still sliding).
        max_roll_rad, max_pitch_rad: largest |roll|, |pitch| while driving (until the far end
            is passed or the drive ends).
        max_lateral_m: largest distance of the front-end centre from the line through the
            cell centre along the heading, over the same window.
        progress_m: front-end centre progress along the heading from the near end, at the end.
        pass_time_s: time from the drive command until the front centre passed the far end
            (NaN if it did not within the simulated drive).
        drive_time_s: how long the drive was simulated.
        invalid: physics failed or the pose cannot be simulated; ``reason`` says why.
    """

    settle_time_s: float = math.nan
    settle_displacement_m: float = math.nan
    settle_roll_rad: float = math.nan
    settle_pitch_rad: float = math.nan
    settle_speed_mps: float = math.nan
    max_roll_rad: float = math.nan
    max_pitch_rad: float = math.nan
    max_lateral_m: float = math.nan
    progress_m: float = math.nan
    pass_time_s: float = math.nan
    drive_time_s: float = math.nan
    invalid: bool = False
    reason: str = ""

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


OUTCOME_FIELDS = tuple(f.name for f in dataclasses.fields(RawOutcome))


def tilt(xmat: np.ndarray) -> tuple[float, float]:
    """(|roll|, |pitch|) in radians from a body's row-major 3x3 rotation matrix."""
    pitch = math.asin(max(-1.0, min(1.0, xmat[6])))  # z component of the body x axis
    roll = math.atan2(xmat[7], xmat[8])
    return abs(roll), abs(pitch)


def front_progress(front_xyz: np.ndarray, placement: Placement) -> tuple[float, float]:
    """(progress from the near end along the heading, signed offset to its left) of the
    front-end centre, metres, map frame."""
    d = placement.direction
    rel = front_xyz[:2] - placement.centre
    progress = float(np.dot(front_xyz[:2] - placement.near_end, d))
    return progress, float(d[0] * rel[1] - d[1] * rel[0])


class Rollout:
    """Runs samples on one terrain. Build once per terrain, call :meth:`run` per sample."""

    def __init__(self, elevation: ElevationMap, cfg: SimConfig):
        self.cfg = cfg
        self.raw_elevation = elevation
        self.scene = TerrainScene(elevation, cfg.robot, cfg.physics)
        self.mujoco = import_mujoco()
        dt = cfg.physics.timestep_s
        self.steps_per_record = max(1, int(round(1.0 / (cfg.protocol.record_hz * dt))))
        self.record_dt = self.steps_per_record * dt

    def place(self, x: float, y: float, heading_rad: float) -> Placement:
        return place(
            self.raw_elevation,
            self.scene.chassis_map,
            self.cfg.robot,
            (x, y),
            heading_rad,
            self.cfg.protocol.drop_gap_m,
        )

    def run(
        self, x: float, y: float, heading_rad: float, trajectory: list | None = None
    ) -> RawOutcome:
        """Simulate one sample; append (t, x, y, z, roll, pitch, progress, lateral) rows to
        ``trajectory`` if given (t < 0 while settling)."""
        placement = self.place(x, y, heading_rad)
        if placement.reason:
            return RawOutcome(invalid=True, reason=placement.reason)
        if footprint_has_unknown(self.raw_elevation, placement, self.cfg.robot):
            return RawOutcome(invalid=True, reason="unknown terrain (NaN) under the robot")
        m, d = self.scene.model, self.scene.data
        self.mujoco.mj_resetData(m, d)
        d.qpos[:7] = placement.qpos
        self.mujoco.mj_forward(m, d)
        settle = self._settle(placement, trajectory)
        if settle is None:
            return RawOutcome(invalid=True, reason="physics diverged while settling")
        drive = self._drive(placement, trajectory)
        if drive is None:
            return RawOutcome(invalid=True, reason="physics diverged while driving")
        return RawOutcome(**settle, **drive)

    def _ok(self) -> bool:
        d = self.scene.data
        bad = int(self.mujoco.mjtWarning.mjWARN_BADQACC)
        return bool(np.isfinite(d.qpos).all()) and d.warning[bad].number == 0

    def _settle(self, placement: Placement, trajectory) -> dict | None:
        m, d, proto = self.scene.model, self.scene.data, self.cfg.protocol
        body = self.scene.base_body
        start = d.xpos[body].copy()
        d.ctrl[:] = 0.0
        t, speed = 0.0, 0.0
        while t < proto.settle_time_s - 1e-9:
            self.mujoco.mj_step(m, d, nstep=self.steps_per_record)
            t += self.record_dt
            if not self._ok():
                return None
            if trajectory is not None:
                trajectory.append(self._pose_row(t - proto.settle_time_s, placement))
            speed = float(np.linalg.norm(d.qvel[:3]))
            if t >= proto.settle_min_s and speed < proto.rest_speed_mps:
                break
        roll, pitch = tilt(d.xmat[body])
        return {
            "settle_time_s": t,
            "settle_displacement_m": float(np.linalg.norm(d.xpos[body] - start)),
            "settle_roll_rad": roll,
            "settle_pitch_rad": pitch,
            "settle_speed_mps": speed,
        }

    def _drive(self, placement: Placement, trajectory) -> dict | None:
        m, d, proto = self.scene.model, self.scene.data, self.cfg.protocol
        body, site = self.scene.base_body, self.scene.front_site
        d.ctrl[:] = proto.speed_mps / self.cfg.robot.wheel_radius_m
        abort = math.radians(proto.abort_tilt_deg)
        max_roll = max_pitch = max_lat = 0.0
        t, pass_time, progress = 0.0, math.nan, 0.0
        span = float(np.dot(placement.far_end - placement.near_end, placement.direction))
        while t < proto.drive_time_s - 1e-9:
            self.mujoco.mj_step(m, d, nstep=self.steps_per_record)
            t += self.record_dt
            if not self._ok():
                return None
            progress, lateral = front_progress(d.site_xpos[site], placement)
            lateral = abs(lateral)
            roll, pitch = tilt(d.xmat[body])
            max_roll, max_pitch, max_lat = (
                max(max_roll, roll),
                max(max_pitch, pitch),
                max(max_lat, lateral),
            )
            if trajectory is not None:
                trajectory.append(self._pose_row(t, placement))
            if progress >= span:
                pass_time = t
                break
            if max(roll, pitch) > abort:
                break
        return {
            "max_roll_rad": max_roll,
            "max_pitch_rad": max_pitch,
            "max_lateral_m": max_lat,
            "progress_m": progress,
            "pass_time_s": pass_time,
            "drive_time_s": t,
        }

    def _pose_row(self, t: float, placement: Placement) -> tuple:
        d = self.scene.data
        body, site = self.scene.base_body, self.scene.front_site
        progress, lateral = front_progress(d.site_xpos[site], placement)
        roll, pitch = tilt(d.xmat[body])
        x, y, z = d.xpos[body]
        return (t, float(x), float(y), float(z), roll, pitch, progress, lateral)
