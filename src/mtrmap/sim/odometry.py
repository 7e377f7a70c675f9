"""The pose a robot estimates: wheel odometry and a gyro, integrated in the plant.

A robot does not know its pose; it integrates its wheels and its IMU, and the estimate drifts.
:class:`Odometry` does what a robot's odometry node does, from what its sensors would read in
the MuJoCo plant (:class:`mtrmap.sim.drive.Vehicle`), every control step:

- **speed**: the driven wheels' mean angular velocity times the wheel radius, times
  ``1 + scale_error`` (a wheel radius that is not quite the real one); the robot's centre,
  ``lever_m`` ahead of the driven wheels (an Ackermann robot's rear axle), also moves
  sideways at the yaw rate times that lever. Wheel slip is the
  simulation's own: a wheel that spins on a slope or on loose ground moves the estimate and
  not the robot, so the drift grows where the terrain is hard;
- **heading**: the gyro's yaw rate (the base's angular velocity turned into the map frame),
  plus ``gyro_bias_deg_s`` and white noise of ``gyro_noise_deg_s`` per sample;
- **attitude**: roll and pitch as the IMU measures them against gravity (the true ones, which
  an IMU gets without drift), so that the speed moves the estimate along the ground's slope
  (z included).

With ``fix_every_s`` a localisation (GNSS, a map match) corrects the estimate now and then:
it is set to the true pose plus Gaussian noise of ``fix_std_m`` (and a tenth of a radian per
metre of it in yaw), a jump, as a robot's localisation jumps.

Frames: the estimate lives in the map frame, where it starts at the true pose. Units: metres,
radians, seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mtrmap.config import require
from mtrmap.errors import MtrmapError

# The gyro bias per unit of drift (rad/s): over a 10 m straight drive at 0.5 m/s, a bias b
# strays the robot sideways by about b L^2 / (2 v), which is d L for b = 2 d v / L.
GYRO_BIAS_PER_DRIFT = 2 * 0.5 / 10.0
POSE_SOURCES = ("odometry", "true")


@dataclass(frozen=True)
class OdometryConfig:
    """How wrong a robot's odometry is (module docstring).

    Attributes:
        scale_error: the wheels' distance is off by this fraction (0.01: 1 % long).
        gyro_bias_deg_s, gyro_noise_deg_s: the gyro's constant bias and the standard
            deviation of its noise per sample, degrees per second.
        fix_every_s: a localisation fix this often (None: never).
        fix_std_m: a fix's position noise (its yaw noise is a tenth of a radian per metre).
        seed: the gyro noise's and the fixes' random numbers.
    """

    scale_error: float = 0.0
    gyro_bias_deg_s: float = 0.0
    gyro_noise_deg_s: float = 0.0
    fix_every_s: float | None = None
    fix_std_m: float = 0.05
    seed: int = 0

    def __post_init__(self) -> None:
        require(
            self,
            scale_error="[-0.5, 0.5]",
            gyro_bias_deg_s="[-10, 10]",
            gyro_noise_deg_s="[0, 10]",
            fix_std_m="[0, 10]",
        )
        if self.fix_every_s is not None:
            require(self, fix_every_s="(0, inf)")

    @classmethod
    def for_drift(cls, drift: float, **kw) -> OdometryConfig:
        """Odometry whose wheels and gyro each add about ``drift`` of the distance driven:
        the wheels' scale off by ``drift`` and a gyro bias of :data:`GYRO_BIAS_PER_DRIFT`
        times it (the bias a 10 m straight drive at 0.5 m/s strays ``drift`` x 10 m with)."""
        if not 0 <= drift <= 0.5:
            raise MtrmapError(
                f"the odometry's drift must be a fraction of the distance in [0, 0.5] (0.01 is "
                f"1 %), got {drift:g}"
            )
        bias = math.degrees(GYRO_BIAS_PER_DRIFT * drift)
        return cls(scale_error=drift, gyro_bias_deg_s=bias, **kw)


class Odometry:
    """The estimated pose of one robot, stepped by its plant (module docstring)."""

    def __init__(self, cfg: OdometryConfig, wheel_radius_m: float, lever_m: float = 0.0):
        self.cfg, self.radius, self.lever = cfg, wheel_radius_m, lever_m
        self.rng = np.random.default_rng(cfg.seed)
        self.position = np.zeros(3)
        self.yaw = 0.0
        self.since_fix = 0.0
        self.fixes = 0

    def reset(self, position: np.ndarray, yaw: float) -> None:
        """Start the estimate at the true pose (the map frame's origin is where it starts)."""
        self.position, self.yaw, self.since_fix = np.array(position, float), float(yaw), 0.0

    def step(
        self,
        dt_s: float,
        wheel_rad_s: np.ndarray,
        body_rotation: np.ndarray,
        body_rate: np.ndarray,
        truth,
    ) -> None:
        """Integrate one control step of ``dt_s``: the driven wheels' angular velocities
        (rad/s), the base's (3, 3) body-to-map rotation (for the IMU's roll and pitch) and its
        (3,) angular velocity in the body frame (the gyro); ``truth()`` gives (position, yaw),
        called only by a localisation fix."""
        cfg = self.cfg
        speed = float(np.mean(wheel_rad_s)) * self.radius * (1 + cfg.scale_error)
        yaw_rate = float((body_rotation @ body_rate)[2])
        noise = self.rng.normal(0.0, cfg.gyro_noise_deg_s) if cfg.gyro_noise_deg_s else 0.0
        self.yaw += (yaw_rate + math.radians(cfg.gyro_bias_deg_s + noise)) * dt_s
        # along the ground's slope: the body's forward axis, its heading the estimated one
        forward = body_rotation[:, 0]
        horizontal = math.hypot(forward[0], forward[1])
        along, across = speed * dt_s, yaw_rate * self.lever * dt_s
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        self.position += np.array(
            [along * horizontal * c - across * s, along * horizontal * s + across * c,
             along * forward[2]]
        )  # fmt: skip
        self.since_fix += dt_s
        if cfg.fix_every_s is not None and self.since_fix >= cfg.fix_every_s:
            self._fix(*truth())

    def _fix(self, position: np.ndarray, yaw: float) -> None:
        std = self.cfg.fix_std_m
        self.position = np.array(position, float) + self.rng.normal(0.0, std, 3) * [1, 1, 0.5]
        self.yaw = float(yaw) + self.rng.normal(0.0, 0.1 * std)
        self.since_fix, self.fixes = 0.0, self.fixes + 1

    def pose(self) -> tuple[float, float, float]:
        """(x, y, yaw) estimated, map frame."""
        x, y = float(self.position[0]), float(self.position[1])
        return x, y, math.remainder(self.yaw, 2 * math.pi)
