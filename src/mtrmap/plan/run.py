"""Planning on an elevation map end to end (``mtrmap plan``): its MTrMap (computed with a
student, or read), the costmap of the chosen variant, the search, the path file."""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mtrmap.errors import MtrmapError
from mtrmap.fsutil import atomic_write_bytes
from mtrmap.grid import ElevationMap, MTrMap
from mtrmap.models.checkpoint import read_meta
from mtrmap.plan.costmap import (
    CostConfig,
    DirectionalCostmap,
    geometric_costmap,
    isotropic,
)
from mtrmap.plan.hybrid_astar import Plan, PlannerConfig, plan_path
from mtrmap.robots import RobotFile, robot_for_model


@dataclass(frozen=True)
class PlanRequest:
    """What ``mtrmap plan`` was asked for beyond the map and the poses.

    Attributes:
        isotropic: None (the directional MTrMap), "min", "max" or "geometric".
        turning_radius_m: None: the robot's (its steering spec).
    """

    isotropic: str | None = None
    min_probability: float = CostConfig.min_probability
    weight: float = CostConfig.weight
    unknown_cost: float | None = None
    margin_cells: int = CostConfig.margin_cells
    turning_radius_m: float | None = None
    fill_holes_cells: int = 0


@dataclass(frozen=True)
class PlanResult:
    plan: Plan
    costmap: DirectionalCostmap
    mtrmap: MTrMap | None


def plan_on_map(
    emap: ElevationMap,
    start: tuple[float, float, float],
    goal: tuple[float, float, float | None],
    request: PlanRequest,
    model: Path,
    mtrmap_path: Path | None = None,
    robot_file: RobotFile | None = None,
    any_robot: bool = False,
) -> PlanResult:
    """Plan from ``start`` to ``goal`` on ``emap`` with the student at ``model`` (or the MTrMap
    in ``mtrmap_path``), for ``robot_file`` (default: the robot the student was trained for).

    Raises:
        MtrmapError: ``robot_file`` is another robot than the model's, unless ``any_robot``
            (:func:`mtrmap.robots.robot_for_model`).
    """
    meta = read_meta(model)
    robot_file = robot_for_model(meta, str(model), robot_file, any_robot)
    robot = robot_file.robot
    cost = CostConfig(
        request.min_probability, request.weight, request.unknown_cost, request.margin_cells
    )
    front = robot.length_m / 2
    mtr = None
    if request.isotropic == "geometric":
        thresholds, window = geometric_baseline(meta, model, emap.resolution)
        costmap = geometric_costmap(emap, thresholds, window, front, cost)
    else:
        mtr = (
            read_mtrmap(mtrmap_path, emap) if mtrmap_path else compute_mtrmap(emap, model, request)
        )
        if request.isotropic:
            costmap = isotropic(mtr, request.isotropic, front, cost)
        else:
            costmap = DirectionalCostmap.from_mtrmap(mtr, front, cost)
    radius = request.turning_radius_m or planning_radius(robot_file)
    planner = PlannerConfig(radius, point_turns=robot.drivetrain.turns_on_spot)
    return PlanResult(plan_path(costmap, start, goal, planner), costmap, mtr)


def geometric_baseline(meta: dict, model: Path, resolution: float):
    """(GeometricThresholds, window in metres) of the geometric baseline a student checkpoint
    carries (its ``geometric_baseline`` entry), for maps at ``resolution``."""
    from mtrmap.mapping.geometric import GeometricThresholds

    entry = meta.get("geometric_baseline")
    if entry is None:
        raise MtrmapError(f"{model} carries no geometric baseline thresholds")
    return GeometricThresholds(**entry["thresholds"]), entry["patch_cells"] * resolution


def planning_radius(robot: RobotFile) -> float:
    """The turning radius paths are planned with: the robot centre's smallest turning radius
    times :data:`~mtrmap.robots.TURNING_MARGIN` (:attr:`RobotFile.planning_radius_m`). An
    Ackermann robot's comes from its steering; a robot that turns on the spot drives arcs no
    tighter than its ``motion.turning_radius_m`` (its wheels slip more on tighter ones) and
    turns on the spot where that pays."""
    return robot.planning_radius_m


def compute_mtrmap(emap: ElevationMap, model: Path, request: PlanRequest) -> MTrMap:
    from mtrmap.mapping.mtrmapper import MTrMapper

    return MTrMapper.from_checkpoint(model).map(emap, request.fill_holes_cells).mtrmap


def read_mtrmap(path: Path, emap: ElevationMap) -> MTrMap:
    """The MTrMap in ``path``, refused unless it is on ``emap``'s grid."""
    from mtrmap.io import is_mtrmap_file, load_mtrmap

    if not is_mtrmap_file(path):
        raise MtrmapError(f"--mtrmap {path} is not an MTrMap .npz (make one with mtrmap map)")
    mtr = load_mtrmap(path)
    same = mtr.shape == emap.shape and abs(mtr.resolution - emap.resolution) < 1e-9
    same = same and np.allclose(mtr.origin, emap.origin)
    if not same:
        raise MtrmapError(
            f"--mtrmap {path} is {mtr.shape[1]} x {mtr.shape[0]} cells at {mtr.resolution:g} m "
            f"from {mtr.origin}, the map {emap.shape[1]} x {emap.shape[0]} at "
            f"{emap.resolution:g} m from {emap.origin}: make it from this map"
        )
    return mtr


def write_path_csv(path: Path, poses: np.ndarray) -> None:
    """PATH.csv: a header ``x,y,yaw_deg`` and one row per pose (metres, degrees), atomically."""
    buffer = io.StringIO()
    buffer.write("x,y,yaw_deg\n")
    for x, y, yaw in poses:
        buffer.write(f"{x:.4f},{y:.4f},{np.degrees(yaw):.3f}\n")
    atomic_write_bytes(path, buffer.getvalue().encode())
