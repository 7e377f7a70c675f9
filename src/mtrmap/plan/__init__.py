"""Planning with an MTrMap: a direction-aware Hybrid A* for a car-like robot driving forward.

    from mtrmap.plan import DirectionalCostmap, PlannerConfig, plan_path
    costmap = DirectionalCostmap.from_mtrmap(mtr, front_offset_m=robot.length_m / 2)
    plan = plan_path(costmap, start=(x, y, yaw), goal=(gx, gy, None))   # plan.poses (N, 3)

``mtrmap plan`` (:mod:`mtrmap.plan.run`) does this for any elevation map file.
"""

from mtrmap.plan.costmap import CostConfig, DirectionalCostmap, geometric_costmap, isotropic
from mtrmap.plan.hybrid_astar import NoPathError, Plan, PlannerConfig, Search, plan_path

__all__ = [
    "CostConfig",
    "DirectionalCostmap",
    "NoPathError",
    "Plan",
    "PlannerConfig",
    "Search",
    "geometric_costmap",
    "isotropic",
    "plan_path",
]
