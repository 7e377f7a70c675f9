"""A spinning multi-beam lidar as a typed config, and its presets.

Sources of the preset numbers:

- [vlp16]  Velodyne VLP-16 user manual (63-9243 Rev. D) and datasheet: 16 beams, -15 deg ..
           +15 deg in 2 deg steps, up to 100 m, +-3 cm typical range accuracy; 0.2 deg
           azimuth step at 600 rpm (10 Hz).
- [os1]    Ouster OS1 datasheet and hardware manual: 0.8 m .. 120 m (80 % target),
           range repeatability 1.5 cm (1 sigma, high SNR) to 3 cm (SNR 100); 512 / 1024 /
           2048 columns per turn; the OS1-32 with the 45 deg vertical field (+-22.5 deg).
- [paper]  the MTrMap paper's robot: 0.68 m tall with its sensors (robot.RobotSpec.height_m).
- [est]    an estimate; the reasoning is in the comment.

Frames: the sensor frame is x forward, y left, z up (as the robot's body frame); a beam's
elevation is positive upward, azimuth counter-clockwise from +x.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from mtrmap.config import require
from mtrmap.errors import MtrmapError

# [paper][est] the lidar sits on top of the 0.68 m robot; its optical centre is about half
# the housing height below the top (VLP-16 housing 71.7 mm, optical centre 37.7 mm above
# its base; OS1 similar), so 0.68 - 0.035 = 0.645 m above the ground under the robot.
ROBOT_LIDAR_HEIGHT_M = 0.645


@dataclass(frozen=True)
class SpinningLidar:
    """A spinning multi-beam lidar on the robot.

    Beams: ``beam_elevations_deg`` when given (one entry per beam), else ``beam_count``
    beams evenly spaced from ``beam_min_deg`` to ``beam_max_deg``.

    Attributes:
        azimuth_step_deg: angle between two firings of one beam (deg).
        min_range_m, max_range_m: returns nearer or farther are dropped (m).
        range_noise_std_m: Gaussian range noise, 1 sigma (m).
        dropout_prob: probability that a return is lost (dark or specular surface).
        mixed_pixel_prob: probability that a ray across a depth edge returns a range between
            the foreground and the background (a mixed pixel).
        mixed_pixel_gap_m: how far (m) the neighbouring ray's range must be from the local
            surface of this ray's hit for the pair to straddle a depth edge.
        mount_x_m, mount_y_m: the sensor's offset from the robot centre (body frame, m).
        mount_z_m: optical centre above the ground under the robot centre (m).
        mount_roll_deg, mount_pitch_deg: sensor tilt on the robot (deg).
    """

    name: str = "vlp16"
    beam_count: int = 16
    beam_min_deg: float = -15.0
    beam_max_deg: float = 15.0
    beam_elevations_deg: tuple[float, ...] = ()
    azimuth_step_deg: float = 0.2
    min_range_m: float = 0.5
    max_range_m: float = 100.0
    range_noise_std_m: float = 0.03
    dropout_prob: float = 0.02
    mixed_pixel_prob: float = 0.5
    mixed_pixel_gap_m: float = 0.1
    mount_x_m: float = 0.0
    mount_y_m: float = 0.0
    mount_z_m: float = ROBOT_LIDAR_HEIGHT_M
    mount_roll_deg: float = 0.0
    mount_pitch_deg: float = 0.0

    def __post_init__(self) -> None:
        require(
            self,
            beam_count="[1, 100000]",
            beam_min_deg="[-90, 90]",
            beam_max_deg="[-90, 90]",
            azimuth_step_deg="(0, 360]",
            min_range_m="[0, inf)",
            max_range_m="(0, inf)",
            range_noise_std_m="[0, inf)",
            dropout_prob="[0, 1)",
            mixed_pixel_prob="[0, 1]",
            mixed_pixel_gap_m="(0, inf)",
            mount_x_m="(-inf, inf)",
            mount_y_m="(-inf, inf)",
            mount_z_m="(0, inf)",
            mount_roll_deg="[-90, 90]",
            mount_pitch_deg="[-90, 90]",
        )
        if self.beam_min_deg > self.beam_max_deg:
            raise MtrmapError("SpinningLidar.beam_min_deg must not exceed beam_max_deg")
        if self.max_range_m <= self.min_range_m:
            raise MtrmapError(
                f"SpinningLidar.max_range_m ({self.max_range_m:g}) must exceed min_range_m "
                f"({self.min_range_m:g})"
            )
        if any(not (math.isfinite(e) and -90 <= e <= 90) for e in self.beam_elevations_deg):
            raise MtrmapError("SpinningLidar.beam_elevations_deg must be finite, in [-90, 90]")

    @property
    def elevations_rad(self) -> np.ndarray:
        """(B,) beam elevation angles, rad, ascending."""
        if self.beam_elevations_deg:
            return np.radians(np.sort(np.asarray(self.beam_elevations_deg, np.float64)))
        return np.radians(np.linspace(self.beam_min_deg, self.beam_max_deg, self.beam_count))

    @property
    def azimuths_rad(self) -> np.ndarray:
        """(A,) firing azimuths of one turn, rad, from 0 counter-clockwise."""
        count = max(1, int(round(360.0 / self.azimuth_step_deg)))
        return np.arange(count) * (2 * math.pi / count)

    def directions(self) -> np.ndarray:
        """(B, A, 3) unit ray directions in the sensor frame (beam row, azimuth column)."""
        elev = self.elevations_rad[:, None]
        az = self.azimuths_rad[None, :]
        return np.stack(
            np.broadcast_arrays(np.cos(elev) * np.cos(az), np.cos(elev) * np.sin(az), np.sin(elev)),
            axis=-1,
        )

    def mount_rotation(self) -> np.ndarray:
        """(3, 3) sensor-to-body rotation from the mount's roll and pitch."""
        roll, pitch = math.radians(self.mount_roll_deg), math.radians(self.mount_pitch_deg)
        return rotation_rpy(roll, pitch, 0.0)


def rotation_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """(3, 3) rotation R = Rz(yaw) Ry(pitch) Rx(roll), rad (positive pitch: nose down)."""
    cr, sr, cp, sp, cy, sy = (f(a) for a in (roll, pitch, yaw) for f in (math.cos, math.sin))
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


# The presets. Noise, dropout and mixed-pixel rates are [est] for natural ground.
LIDAR_PRESETS: dict[str, SpinningLidar] = {
    # [vlp16] 16 beams +-15 deg, 0.2 deg at 10 Hz, 100 m, 3 cm; min range 0.5 m [est].
    "vlp16": SpinningLidar(),
    # [os1] OS1-32, 45 deg vertical field with 32 evenly spaced beams (the uniform beam
    # option), 1024 columns at 10 Hz (0.3516 deg), 0.8 .. 120 m, 1.5 cm 1 sigma [os1];
    # dropout 2 % [est].
    "os1-32": SpinningLidar(
        name="os1-32",
        beam_count=32,
        beam_min_deg=-22.5,
        beam_max_deg=22.5,
        azimuth_step_deg=360.0 / 1024,
        min_range_m=0.8,
        max_range_m=120.0,
        range_noise_std_m=0.015,
    ),
}


def lidar_preset(name: str, **changes) -> SpinningLidar:
    """A preset by name (``vlp16``, ``os1-32``), with optional fields changed."""
    if name not in LIDAR_PRESETS:
        raise MtrmapError(
            f"no lidar preset {name!r}; the presets are {', '.join(LIDAR_PRESETS)}, or give a "
            "YAML/JSON file of SpinningLidar fields"
        )
    return replace(LIDAR_PRESETS[name], **changes)


def load_lidar(spec, folder=None) -> tuple[SpinningLidar, bool]:
    """(SpinningLidar, whether it states its own mount) of a preset name, a YAML/JSON file of
    SpinningLidar fields (a relative path also looked up in ``folder``), or a SpinningLidar."""
    from pathlib import Path

    from mtrmap.config import load_config, read_config_file

    if isinstance(spec, SpinningLidar):
        return spec, True
    if spec in LIDAR_PRESETS:
        return lidar_preset(spec), False
    path = Path(spec)
    if not path.is_absolute() and folder is not None and not path.is_file():
        path = Path(folder) / path
    if not path.is_file():
        raise MtrmapError(
            f"lidar {spec} is neither a preset ({', '.join(LIDAR_PRESETS)}) nor a file"
        )
    own = any(str(k).startswith("mount_") for k in read_config_file(path))
    return load_config(SpinningLidar, path), own


def robot_lidar(robot, override=None, folder=None) -> SpinningLidar:
    """The lidar of ``robot`` (a :class:`~mtrmap.robots.RobotFile`), mounted where its file
    says: its ``sensors.lidar`` model, or ``override`` (a preset name, a file, or a
    SpinningLidar: ``--sensor``), whose own mount is kept only where it states one (a
    SpinningLidar, or a file naming ``mount_*`` fields). ``folder``: where a relative lidar
    file is."""
    mount = robot.lidar_mount()
    lidar, own_mount = load_lidar(override if override is not None else mount.lidar, folder)
    if own_mount:
        return lidar
    return replace(
        lidar, mount_x_m=mount.x_m, mount_y_m=mount.y_m, mount_z_m=mount.z_m,
        mount_roll_deg=mount.roll_deg, mount_pitch_deg=mount.pitch_deg,
    )  # fmt: skip
