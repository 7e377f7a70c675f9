"""Typed configuration of the physics and of the rollout protocol."""

from __future__ import annotations

from dataclasses import dataclass, field

from mtrmap.config import require
from mtrmap.errors import MtrmapError
from mtrmap.robot import RobotSpec

WHEEL_GEOMS = ("ellipsoid", "cylinder", "sphere")


@dataclass(frozen=True)
class PhysicsConfig:
    """MuJoCo settings; the README's simulation section says why each was chosen.

    Attributes:
        timestep_s: integration step.
        integrator, solver, cone, impratio, iterations, ls_iterations: MuJoCo options. Newton
            with an elliptic cone needs ~50 line-search iterations or it silently stops solving.
        wheel_geom: "ellipsoid" (tyre radius and width, rounded; default), "cylinder" (flat
            tread: ~40 contacts on planar ground, 3-4x slower) or "sphere" (no width).
        chassis_pool: 1 (default): the chassis collides with the terrain itself. > 1: with a
            copy max-pooled by this factor, which is ~30 % faster but inflates obstacles by up
            to a block and turned ~11 % of labels non-traversable in a test (README).
        chassis_segments: the chassis collision volume is this grid (along, across) of boxes.
        contact_margin_m: contact margin of the wheels (helps on sharp edges).
        wheel_armature_mass_ratio: the inertia of each driven wheel's drive (MuJoCo joint
            armature), as the mass it amounts to at the tyre's radius in multiples of the
            robot's mass per wheel: armature = ratio x mass_kg / wheels x radius^2. A numerical
            remedy: MuJoCo's contact solve stops a light wheel's slip by slowing the wheel
            rather than by pushing the body, so a skid robot on bare wheels (0, the labelling
            default, which every shipped dataset used) turns on the spot at 9-38 % of the rate
            Coulomb friction gives; 1 brings that to about three quarters
            (benchmarks/skid_turn.py). It also adds ratio x mass_kg of inertia along the
            heading (1 doubles what the motors accelerate and brake). The drives of skid
            robots use 1 (:func:`mtrmap.sim.drive.drive_physics`).
    """

    timestep_s: float = 0.008
    integrator: str = "implicitfast"
    solver: str = "Newton"
    cone: str = "elliptic"
    impratio: float = 10.0
    iterations: int = 50
    ls_iterations: int = 50
    wheel_geom: str = "ellipsoid"
    chassis_pool: int = 1
    chassis_segments: tuple[int, int] = (2, 2)
    contact_margin_m: float = 0.0
    wheel_armature_mass_ratio: float = 0.0

    def __post_init__(self) -> None:
        if self.wheel_geom not in WHEEL_GEOMS:
            raise MtrmapError(f"wheel_geom must be one of {WHEEL_GEOMS}, not {self.wheel_geom!r}")
        require(
            self,
            timestep_s="(0, 0.02]",
            impratio="[1, inf)",
            iterations="[1, inf)",
            ls_iterations="[1, inf)",
            chassis_pool="[1, inf)",
            contact_margin_m="[0, inf)",
            wheel_armature_mass_ratio="[0, inf)",
        )


@dataclass(frozen=True)
class ProtocolConfig:
    """The rollout protocol of docs/design.md §5.

    Attributes:
        speed_mps: constant forward command after settling (paper: 0.2 m/s).
        settle_time_s: longest hold with zero command before driving.
        settle_min_s, rest_speed_mps: settling ends early once the base moves slower than
            ``rest_speed_mps`` after at least ``settle_min_s`` (saves ~half the settle steps).
        drive_time_s: longest drive recorded; >= the label's time limit so labels can be
            re-derived with a longer limit without re-simulating.
        record_hz: pose recording rate (paper: ~50 Hz).
        drop_gap_m: the robot is placed this far above the ground.
        abort_tilt_deg: a drive stops early once roll or pitch exceeds this (far beyond any
            threshold a label would use).
    """

    speed_mps: float = 0.2
    settle_time_s: float = 0.5
    settle_min_s: float = 0.3
    rest_speed_mps: float = 0.005
    drive_time_s: float = 1.2
    record_hz: float = 50.0
    drop_gap_m: float = 0.01
    abort_tilt_deg: float = 70.0

    def __post_init__(self) -> None:
        require(
            self,
            speed_mps="(0, inf)",
            settle_time_s="[0, inf)",
            settle_min_s="[0, inf)",
            rest_speed_mps="[0, inf)",
            drive_time_s="(0, inf)",
            record_hz="(0, inf)",
            drop_gap_m="[0, inf)",
            abort_tilt_deg="(0, 180]",
        )


@dataclass(frozen=True)
class SimConfig:
    """Everything a simulation run needs besides terrain and samples."""

    robot: RobotSpec = field(default_factory=RobotSpec)
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    protocol: ProtocolConfig = field(default_factory=ProtocolConfig)
