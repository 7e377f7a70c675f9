"""The closed loop: the robot senses, maps, plans and drives on its own (``mtrmap navigate``).

The robot starts with an empty map at its start pose and repeats one cycle, at ``cycle_hz``,
until it reaches the goal, fails or gives up. Each cycle runs the nodes a robot would run,
each a small object with a typed input and output (docs/design.md §11):

1. **sense**: one turn of the lidar from the robot's simulated pose (the MuJoCo base body,
   so the sensor rolls and pitches with the ground): map-frame points;
2. **fuse**: :class:`~mtrmap.sensing.fusion.ElevationFusion` adds them to the world-frame
   elevation map (heights with variance, outliers rejected; never the terrain's heights);
3. **map**: :class:`~mtrmap.mapping.rolling.RollingMTrMapper` turns the robot-centred window
   (20 m) into its MTrMap, recomputing only what changed, and the window's directions are
   pasted into the robot's MTrMap of everything it has seen;
4. **plan**: the Hybrid A* from the current pose on that MTrMap, unknown cells allowed at a
   cost (the goal usually lies beyond what the robot has seen), kept or replaced with
   hysteresis (:class:`~mtrmap.navigation.replanner.Replanner`);
5. **drive**: pure pursuit along the plan for one cycle of simulated time
   (:class:`~mtrmap.sim.drive.Vehicle`).

Lockstep, honest about time: the simulation waits while a cycle computes. The compute of
each part is timed, and ``keeps_up`` says whether the cycle's compute (its 95th percentile)
fits the cycle's simulated time on this machine.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mtrmap.config import require
from mtrmap.errors import MtrmapError
from mtrmap.grid import ElevationMap, MTrMap
from mtrmap.mapping.mtrmapper import MTrMapper
from mtrmap.mapping.rolling import RollingMTrMapper
from mtrmap.models.checkpoint import read_meta
from mtrmap.navigation.replanner import MAX_EXPANSIONS, Decision, Replanner
from mtrmap.navigation.verdict import Judge, believed_arrival
from mtrmap.plan.costmap import ISOTROPIC, CostConfig, DirectionalCostmap, isotropic
from mtrmap.plan.hybrid_astar import PlannerConfig
from mtrmap.plan.run import geometric_baseline, planning_radius
from mtrmap.robot import RobotSpec, SteeringSpec
from mtrmap.robots import RobotFile, robot_for_model
from mtrmap.sensing.fusion import ElevationFusion, FusionConfig, height_error
from mtrmap.sensing.lidar import SpinningLidar, robot_lidar
from mtrmap.sensing.raycast import TerrainRaycaster
from mtrmap.sensing.scan import believed_frame, register, scan_points
from mtrmap.sim.drive import DriveConfig, Vehicle
from mtrmap.sim.odometry import POSE_SOURCES, OdometryConfig

REASONS = (
    "reached", "no path", "stall", "tilt", "time out", "left the map", "left the path", "lost",
    "physics",
)  # fmt: skip
PARTS = ("scan", "fuse", "map", "plan")
# Following a plan for a cycle and moving less than this means the robot is held by something:
# a bump is recorded there and the next cycle plans afresh (1 cm: a 0.5 s cycle at 0.2 m/s
# moves 10 cm).
STUCK_M = 0.01


@dataclass(frozen=True)
class NavigateConfig:
    """How the robot navigates.

    Attributes:
        cycle_hz: sense-map-plan cycles per second of simulated time. 2 Hz: at 0.5 m/s the
            robot moves 0.25 m a cycle, less than the planner's 0.3 m step and a small part
            of the 10 m the window sees ahead, and a cycle's compute fits it on a 2-core CPU
            (``keeps_up``; docs/bench/navigate.json measures it).
        speed_mps: cruise speed (None: the robot file's ``motion.speed_mps``).
        window_m: side of the robot-centred MTrMap window recomputed each cycle.
        isotropic: None (the 8 directions), or the planner's isotropic variant "min", "max"
            (of the 8 directions) or "geometric" (the slope / step / roughness baseline).
        unknown_cost: extra cost per metre of an unknown cell (they are allowed).
        min_probability: poses below this P(traversable) are forbidden.
        replan_gain: a new plan replaces the current one only below (1 - gain) of its cost.
        goal_tolerance_m: the robot's centre this close to the goal is success.
        time_limit_s: None: 3 x the start-goal distance / speed + 30 s.
        stall_time_s, stall_distance_m: moving less than this in that long, while following
            a plan (commanded to move), is a stall (:mod:`mtrmap.navigation.verdict`).
        give_up_cycles: this many cycles in a row in which the planner proves the goal out
            of reach (on what is known, unknown cells at their cost), or finds the goal's own
            cells forbidden from within ``look_m``, is "no path".
        plan_expansions, plan_time_s: one cycle's search budget, in poses expanded and in
            seconds of compute (None: no time limit). A search that spends it goes on next
            cycle where it stopped, while the robot follows its current plan or, without one,
            stands (:class:`~mtrmap.navigation.replanner.Replanner`); one search spends at
            most mtrmap plan's 50,000 expansions. 0.25 s: half the 2 Hz cycle, the rest is
            the map's.
        plan_wait_s: standing this long without a plan while the search runs on, or until
            the search has spent its whole budget, is "no path" (not a proof: the detail
            says so). 30 s: the whole budget takes about 25 s of 2 Hz cycles.
        look_m: a goal whose own cells the robot's map forbids is a verdict only once the
            robot has come this near it; until then they count as unknown and the robot
            drives nearer to look (3 m: a VLP-16 0.65 m up returns rings every 0.2 m there).
        reverse: plans may back up (penalised, at the reverse speed): a dead end the robot
            could not see from afar is left backward.
        commit_tilt_deg: while the robot rolls or pitches more than this, it is crossing
            something (a step's edge, a ramp's lip) and keeps following its plan forward
            without replanning. Stopping there left it hung over a 0.3 m step it would have
            driven down, its lidar, tipped, seeing the step's foot worst: edge returns
            between top and foot (mixed pixels) made a bump there that the new plan backed
            away from.
        max_reverse_climb_deg, max_reverse_descent_deg: backing up a slope steeper than
            the first, or down one steeper than the second (on the robot's fused map), is
            forbidden. The MTrMap's directions are directions of travel from forward drives;
            the Hunter SE crossed every ramp backward that it crossed forward except the
            climbs of 20 deg and more, where it stalled, and it tipped over backing down a
            30 cm drop (benchmarks/reverse.py): 15 deg is the steepest climb it backed up,
            35 deg the steepest descent, which a 25 cm step's smoothed slope exceeds.
        unseen_penalty: the mapper's penalty on partly seen footprints (logits per unseen
            share); None: the checkpoint's (2.12 for the shipped student).
        uncertain_as_unknown: a pose that only the unseen penalty forbids (its P is below
            ``min_probability`` with the penalty and not without) counts as unknown, allowed
            at the unknown cost, not forbidden. The penalty keeps a map read once as safe as
            a clean one; in the loop, where unknown cells are allowed and re-observed every
            cycle, forbidding them made the partly seen frontier worse than the unseen ground
            beyond it: a step's edge, whose foot a lidar above it never sees, was forbidden
            while the unknown was not, and the robot could not go down the step.
        pose: "odometry": the robot registers its returns, maps, plans and follows with the
            pose it estimates (:mod:`mtrmap.sim.odometry`: its wheels and gyro, slip
            included); "true": with the simulator's pose. Success, tilt and the map's error
            are judged on the true pose either way; a robot whose estimate is within half
            the goal tolerance of the goal believes it has arrived (it aims at the goal, not
            at the tolerance's edge), and ends "lost" where the truth is not within it.
        drift: the odometry's error beyond slip, as a fraction of the distance driven
            (:meth:`~mtrmap.sim.odometry.OdometryConfig.for_drift`: 0.01 is 1 %).
        fix_every_s: a localisation corrects the estimate this often, with a jump (None:
            never).
        seed: the lidar's noise and dropout, and the odometry's gyro noise and fixes.
    """

    cycle_hz: float = 2.0
    speed_mps: float | None = None
    window_m: float = 20.0
    isotropic: str | None = None
    unknown_cost: float = 1.0
    min_probability: float = CostConfig.min_probability
    replan_gain: float = 0.15
    goal_tolerance_m: float = 0.5
    time_limit_s: float | None = None
    stall_time_s: float = 8.0
    stall_distance_m: float = 0.15
    give_up_cycles: int = 3
    plan_expansions: int = 6000
    plan_time_s: float | None = 0.25
    plan_wait_s: float = 30.0
    look_m: float = 3.0
    reverse: bool = True
    commit_tilt_deg: float = 15.0
    max_reverse_climb_deg: float = 15.0
    max_reverse_descent_deg: float = 35.0
    unseen_penalty: float | None = None
    uncertain_as_unknown: bool = True
    pose: str = "odometry"
    drift: float = 0.0
    fix_every_s: float | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        require(
            self,
            cycle_hz="(0, 50]",
            window_m="[2, 200]",
            unknown_cost="[0, inf)",
            min_probability="[0, 1]",
            replan_gain="[0, 1)",
            goal_tolerance_m="(0, inf)",
            stall_time_s="(0, inf)",
            stall_distance_m="[0, inf)",
            give_up_cycles="[1, 1000]",
            plan_expansions="[100, 10000000]",
            plan_wait_s="(0, inf)",
            look_m="[0, inf)",
            max_reverse_climb_deg="[0, 90]",
            commit_tilt_deg="[0, 90]",
            max_reverse_descent_deg="[0, 90]",
        )
        if self.isotropic is not None and self.isotropic not in ISOTROPIC:
            raise MtrmapError(
                f"isotropic must be one of {', '.join(ISOTROPIC)}, got {self.isotropic!r}"
            )
        if self.time_limit_s is not None:
            require(self, time_limit_s="(0, inf)")
        if self.speed_mps is not None:
            require(self, speed_mps="(0, 2]")
        if self.unseen_penalty is not None:
            require(self, unseen_penalty="[0, inf)")
        if self.plan_time_s is not None:
            require(self, plan_time_s="(0, 60]")
        if self.pose not in POSE_SOURCES:
            raise MtrmapError(
                f"pose must be one of {', '.join(POSE_SOURCES)} (the robot's estimate, or the "
                f"simulator's), got {self.pose!r}"
            )
        require(self, drift="[0, 0.5]")
        if self.fix_every_s is not None:
            require(self, fix_every_s="(0, inf)")

    def odometry(self) -> OdometryConfig | None:
        """The robot's odometry, or None where it uses the true pose."""
        if self.pose == "true":
            return None
        return OdometryConfig.for_drift(self.drift, fix_every_s=self.fix_every_s, seed=self.seed)

    def time_limit_for(self, distance_m: float, speed_mps: float) -> float:
        """The time limit of a task ``distance_m`` apart for a robot cruising at
        ``speed_mps``."""
        if self.time_limit_s is not None:
            return self.time_limit_s
        return 3.0 * distance_m / speed_mps + 30.0


@dataclass
class Cycle:
    """What one cycle saw and decided (for frames and the record)."""

    index: int
    time_s: float
    pose: tuple[float, float, float]
    fused: ElevationMap
    window: MTrMap
    path: np.ndarray | None
    directions: np.ndarray | None
    replanned: bool
    compute_s: dict[str, float]


@dataclass
class NavigationResult:
    """The outcome of one navigation (map frame, SI units; degrees where named so).

    The first nine fields are ``mtrmap drive``'s. ``reason`` is one of :data:`REASONS`;
    ``detail`` says it in words. ``observed_fraction``: share of the terrain's cells the
    robot measured. ``compute_ms``: {part: {median, p95}} per cycle, parts scan, fuse, map,
    plan, their total, and "robot" (fuse + map + plan: without the simulator's ray casting,
    which a real lidar does in its own hardware); ``keeps_up`` holds the total's p95 against
    a cycle. ``max_offset_m``, ``p95_offset_m``: the robot centre's distance from the plan
    it was following (the follower's tracking error in the loop). ``recomputed_fraction``:
    the median share of the window the rolling mapper recomputed per cycle;
    ``changed_fraction`` and ``new_fraction``: the median shares of the window's cells whose
    fused height moved past the mapper's tolerance, and that the robot saw for the first
    time (each dirties the 45 x 45 cells its receptive field reaches). ``pose``: the pose the
    robot worked with ("odometry" or "true"); ``pose_error_m``: the distance between its
    estimate and the truth per cycle (median, p95, max, final); ``map_error_m``: its fused
    map's |height - terrain| over the cells it measured (median, p95), which the estimate's
    error moves. The final pose is the true one.
    """

    success: bool
    reason: str
    final_x: float
    final_y: float
    final_yaw_deg: float
    time_s: float
    distance_m: float
    max_roll_deg: float
    max_pitch_deg: float
    detail: str
    replans: int
    cycles: int
    observed_fraction: float
    compute_ms: dict
    keeps_up: bool
    cycle_hz: float
    max_offset_m: float
    p95_offset_m: float
    recomputed_fraction: float
    changed_fraction: float
    new_fraction: float
    pose: str = "true"
    pose_error_m: dict = field(default_factory=dict)
    map_error_m: dict = field(default_factory=dict)
    plans: list = field(repr=False, default_factory=list)
    track: np.ndarray = field(repr=False, default=None)
    observed: ElevationMap = field(repr=False, default=None)

    def summary(self) -> dict:
        """RESULT.json's scalar fields."""
        skip = {"plans", "track", "observed"}
        out = {}
        for name in self.__dataclass_fields__:
            if name in skip:
                continue
            value = getattr(self, name)
            out[name] = round(value, 4) if isinstance(value, float) else value
        return out


@dataclass
class _Log:
    """What a run accumulates: per-cycle compute (s) and recomputed share, the plans adopted,
    the give-up rule's state, the nearest the robot came to the goal."""

    judge: Judge
    timings: list = field(default_factory=list)
    recomputed: list = field(default_factory=list)
    plans: list = field(default_factory=list)
    decision: Decision | None = None  # this cycle's
    moved_m: float | None = None  # how far the robot moved following last cycle's plan
    nearest_m: float = math.inf  # to the goal
    pose_errors: list = field(default_factory=list)  # |estimated - true| (m) per cycle


class Navigator:
    """The driver of the loop: it owns the nodes and steps them (module docstring)."""

    def __init__(
        self,
        terrain: ElevationMap,
        model: Path,
        lidar: SpinningLidar | str | None = None,
        cfg: NavigateConfig = NavigateConfig(),
        fusion: FusionConfig | None = None,
        robot: RobotFile | None = None,
        any_robot: bool = False,
    ):
        meta = read_meta(model)
        # the model's robot, or ``robot`` if it is the same one (any_robot: any, with a warning)
        robot = robot_for_model(meta, str(model), robot, any_robot)
        self.robot: RobotSpec = robot.robot
        self.steering: SteeringSpec = robot.steering
        # a SpinningLidar as given; a preset or file (or None: the robot's own) where the
        # robot file mounts its lidar
        lidar = robot_lidar(robot, lidar)
        self.terrain, self.lidar, self.cfg = terrain, lidar, cfg
        self.fusion = ElevationFusion(
            terrain, fusion or FusionConfig(range_noise_std_m=lidar.range_noise_std_m)
        )
        self.caster = TerrainRaycaster(terrain)
        mapper = MTrMapper.from_checkpoint(model, unseen_penalty=cfg.unseen_penalty)
        self.rolling = RollingMTrMapper(mapper)
        self.trav = np.full((8, *terrain.shape), np.nan, np.float32)
        self.cost, self.replanner = loop_replanner(robot, cfg, terrain.resolution)
        self.geometric = None
        if cfg.isotropic == "geometric":
            self.geometric = geometric_baseline(meta, model, terrain.resolution)
        self.rng = np.random.default_rng(cfg.seed)
        drive = DriveConfig.for_robot(robot, speed_mps=cfg.speed_mps)
        self.speed_mps = drive.speed_mps  # the robot file's, or cfg's
        self.vehicle = Vehicle(terrain, drive, self.robot, self.steering, None, cfg.odometry())
        self._mount_height = 0.0
        self._reverse_limits = (cfg.max_reverse_climb_deg, cfg.max_reverse_descent_deg)

    # -- the nodes --

    def sense(self) -> tuple[np.ndarray, np.ndarray]:
        """(M, 3) map-frame lidar returns and the sensor's (3,) origin."""
        position, body = self.vehicle.body_frame()
        lidar = self.lidar
        mount = np.array([lidar.mount_x_m, lidar.mount_y_m, lidar.mount_z_m - self._mount_height])
        origin, rotation = position + body @ mount, body @ lidar.mount_rotation()
        ranges = scan_points(self.caster, lidar, origin, rotation, self.rng)
        # placed where the robot believes it is: the true frame's offset applied to its estimate
        true, believed = np.array(self.vehicle.pose()), np.array(self.vehicle.estimated_pose())
        dz = self.vehicle.estimated_height() - float(position[2])
        points = register(ranges, lidar, self.caster, (origin, rotation), true, believed, dz)
        return points, believed_frame(origin, true, believed, dz)[0]

    def map(self, x: float, y: float) -> tuple[ElevationMap, MTrMap]:
        """The fused window around (x, y) and its MTrMap, which is pasted into the robot's
        MTrMap of everything it has seen."""
        window = self.fusion.window(x, y, self.cfg.window_m)
        mtr = self.rolling.update(window).mtrmap
        trav = mtr.trav
        penalty = self.rolling.mapper.unseen_penalty
        if self.cfg.uncertain_as_unknown and penalty and mtr.observed is not None:
            trav = uncertain_as_unknown(trav, mtr.observed, penalty, self.cfg.min_probability)
        r0, c0 = (int(round(v)) for v in self.terrain.world_to_cell(*_corner_centre(window)))
        rows, cols = window.shape
        self.trav[:, r0 : r0 + rows, c0 : c0 + cols] = trav
        return window, mtr

    def costmap(self) -> DirectionalCostmap:
        front = self.robot.length_m / 2
        elevation = None
        if self.geometric is not None:
            from mtrmap.plan.costmap import geometric_costmap

            thresholds, window = self.geometric
            elevation = self.fusion.elevation()
            costmap = geometric_costmap(elevation, thresholds, window, front, self.cost)
        else:
            whole = MTrMap(
                resolution=self.terrain.resolution, origin=self.terrain.origin, trav=self.trav
            )
            if self.cfg.isotropic in ("min", "max"):
                costmap = isotropic(whole, self.cfg.isotropic, front, self.cost)
            else:
                costmap = DirectionalCostmap.from_mtrmap(whole, front, self.cost)
        if self.cfg.reverse:
            if elevation is None:
                elevation = self.fusion.elevation()
            costmap.limit_reverse_slopes(elevation, *self._reverse_limits)
        return costmap

    # -- the driver --

    def run(
        self,
        start: tuple[float, float, float],
        goal: tuple[float, float, float | None],
        on_cycle: Callable[[Cycle], None] | None = None,
    ) -> NavigationResult:
        """Navigate from ``start`` (x, y, yaw rad) to ``goal`` (x, y, yaw rad or None).

        Raises:
            MtrmapError: a start or goal off the map, on unknown terrain, or the goal under
                the robot at the start; everything after the start is a result, never an
                exception.
        """
        check_task(self.terrain, self.robot, start, goal, self.cfg.goal_tolerance_m)
        failure = self._start(start)
        distance = math.hypot(goal[0] - start[0], goal[1] - start[1])
        limit = self.cfg.time_limit_for(distance, self.speed_mps)
        log = _Log(Judge.of(self.cfg, self.robot.drivetrain.turns_on_spot))
        reason, detail = (_reason_of(failure), failure) if failure else ("", "")
        while not reason:
            reason, detail = self._verdict(goal, limit, log)
            if reason:
                break
            cycle = self._cycle(len(log.timings), goal, log)
            if on_cycle is not None:
                on_cycle(cycle)
            reason, detail = self._drive(cycle, goal, log)
        return self._result(reason, detail, log)

    def _start(self, start) -> str:
        """Place and settle the robot; measure its sensor mount's height above the ground."""
        failure = self.vehicle.start(start)
        x, y, _ = self.vehicle.pose()
        position, _ = self.vehicle.body_frame()
        ground = float(self.terrain.sample_bilinear(np.array([x]), np.array([y]))[0])
        self._mount_height = float(position[2] - ground)
        return failure

    def _verdict(self, goal, limit: float, log: _Log) -> tuple[str, str]:
        """("", "") to go on, or the reason and detail to stop before this cycle."""
        x, y, _ = self.vehicle.pose()
        distance = math.hypot(goal[0] - x, goal[1] - y)
        log.nearest_m = min(log.nearest_m, distance)
        if distance <= self.cfg.goal_tolerance_m:
            return "reached", "reached the goal"
        lost = believed_arrival(goal, (x, y), self.vehicle.estimated_pose(), self.cfg)
        if lost:
            return "lost", lost
        if self.vehicle.time_s >= limit:
            return "time out", f"time limit {limit:.0f} s passed"
        return "", ""

    def _cycle(self, index: int, goal, log: _Log) -> Cycle:
        """Sense, fuse, map and plan from the pose the robot believes it has, timing each."""
        x, y, yaw = self.vehicle.estimated_pose()
        log.pose_errors.append(_distance(self.vehicle.pose(), (x, y)))
        t0 = time.perf_counter()
        points, origin = self.sense()
        t1 = time.perf_counter()
        self.fusion.add(points, origin)
        t2 = time.perf_counter()
        fused, window = self.map(x, y)
        t3 = time.perf_counter()
        stuck = log.moved_m is not None and log.moved_m < STUCK_M
        roll, pitch = self.vehicle.attitude()
        committed = max(abs(roll), abs(pitch)) > math.radians(self.cfg.commit_tilt_deg)
        decision = self.replanner.update(self.costmap(), (x, y, yaw), goal, stuck, committed)
        t4 = time.perf_counter()
        compute = {"scan": t1 - t0, "fuse": t2 - t1, "map": t3 - t2, "plan": t4 - t3}
        log.timings.append(compute)
        stats = self.rolling.stats
        log.recomputed.append(
            (stats.recomputed_fraction, stats.changed_fraction, stats.new_fraction)
        )
        if decision.replanned:
            log.plans.append(decision.path)
        log.decision = decision
        cycle = Cycle(
            index, self.vehicle.time_s, (x, y, yaw), fused, window, decision.path,
            decision.directions, decision.replanned, compute,
        )  # fmt: skip
        return cycle

    def _drive(self, cycle: Cycle, goal, log: _Log) -> tuple[str, str]:
        """Follow the cycle's plan (or brake without one) for one period; the reason and
        detail to stop (the plant's failure, or the give-up rule's), or ("", "")."""
        period = 1.0 / self.cfg.cycle_hz
        log.moved_m = None
        decision = log.decision
        if cycle.path is None:
            why = log.judge.standing(self.vehicle.time_s, decision.reason, decision.expansions)
            if why:
                return "no path", self._seen(why, goal, log) if decision.goal_forbidden else why
            failure = self.vehicle.hold(period)
        else:
            before = self.vehicle.estimated_pose()  # what the robot itself can tell
            failure = self.vehicle.follow(cycle.path, period, cycle.directions)
            log.moved_m = self.robot.drivetrain.motion(before, self.vehicle.estimated_pose())
            if not failure:  # judged on the truth
                stall = log.judge.following(period, self.vehicle.pose())
                if stall:
                    return "stall", stall
        return (_reason_of(failure), failure) if failure else ("", "")

    def _seen(self, why: str, goal, log: _Log) -> str:
        """A forbidden goal's verdict with how well its cells were seen: the share of the
        robot's stand area there that the fused map measured, and from how near."""
        half = math.hypot(self.robot.length_m, self.robot.width_m) / 2
        known = self.fusion.known
        r0, c0 = (int(round(v)) for v in self.terrain.world_to_cell(goal[0] - half, goal[1] - half))
        r1, c1 = (int(round(v)) for v in self.terrain.world_to_cell(goal[0] + half, goal[1] + half))
        r0, c0 = max(r0, 0), max(c0, 0)
        share = float(known[r0 : r1 + 1, c0 : c1 + 1].mean()) if r1 >= r0 and c1 >= c0 else 0.0
        return (
            f"{why}; its cells {100 * share:.0f} % measured, seen from {log.nearest_m:.1f} m "
            f"(nearest the robot came)"
        )

    def _result(self, reason: str, detail: str, log: _Log) -> NavigationResult:
        x, y, yaw = self.vehicle.pose()
        believed, fused = self.vehicle.estimated_pose(), self.fusion.elevation()
        timings, recomputed = log.timings, log.recomputed
        parts = {p: [t[p] for t in timings] for p in PARTS}
        parts["total"] = [sum(t.values()) for t in timings]
        # what the robot itself computes: a real lidar delivers its points (the scan here is
        # the simulator casting rays), so this is the figure to hold against a robot's CPU
        parts["robot"] = [t["fuse"] + t["map"] + t["plan"] for t in timings]
        compute_ms = {
            p: {
                "median": round(1000 * float(np.median(v)), 1) if v else math.nan,
                "p95": round(1000 * float(np.percentile(v, 95)), 1) if v else math.nan,
            }
            for p, v in parts.items()
        }
        p95 = compute_ms["total"]["p95"]
        keeps_up = bool(timings) and p95 <= 1000.0 / self.cfg.cycle_hz
        stats = self.vehicle.stats()
        return NavigationResult(
            success=reason == "reached",
            reason=reason,
            final_x=x,
            final_y=y,
            final_yaw_deg=math.degrees(yaw),
            time_s=self.vehicle.time_s,
            distance_m=stats["distance_m"],
            max_roll_deg=stats["max_roll_deg"],
            max_pitch_deg=stats["max_pitch_deg"],
            detail=detail,
            replans=self.replanner.replans,
            cycles=len(timings),
            observed_fraction=float(self.fusion.known.mean()),
            compute_ms=compute_ms,
            keeps_up=keeps_up,
            cycle_hz=self.cfg.cycle_hz,
            max_offset_m=stats["max_offset_m"],
            p95_offset_m=stats["p95_offset_m"],
            recomputed_fraction=_median_of(recomputed, 0),
            changed_fraction=_median_of(recomputed, 1),
            new_fraction=_median_of(recomputed, 2),
            pose=self.cfg.pose,
            pose_error_m=error_stats([*log.pose_errors, _distance((x, y), believed)]),
            map_error_m=height_error(fused.heights, self.terrain.heights),
            plans=log.plans,
            track=self.vehicle.track(),
            observed=fused,
        )


def navigate(
    terrain: ElevationMap,
    start: tuple[float, float, float],
    goal: tuple[float, float, float | None],
    model: Path,
    lidar: SpinningLidar,
    cfg: NavigateConfig = NavigateConfig(),
    on_cycle: Callable[[Cycle], None] | None = None,
) -> NavigationResult:
    """Navigate ``terrain`` from ``start`` to ``goal`` with the student at ``model`` and
    ``lidar`` (module docstring)."""
    return Navigator(terrain, Path(model), lidar, cfg).run(start, goal, on_cycle)


def loop_replanner(
    robot: RobotFile, cfg: NavigateConfig, resolution: float
) -> tuple[CostConfig, Replanner]:
    """The loop's cost rules and its replanner for ``robot`` on a map of ``resolution`` m
    cells: Hybrid A* at the robot's planning radius (turns on the spot for a skid robot), its
    stand area its footprint grown by the costmap's margin."""
    cost = CostConfig(cfg.min_probability, unknown_cost=cfg.unknown_cost)
    planner = PlannerConfig(
        planning_radius(robot),
        reverse=cfg.reverse,
        max_expansions=MAX_EXPANSIONS,
        point_turns=robot.robot.drivetrain.turns_on_spot,
    )
    margin = cost.margin_cells * resolution
    stand = (robot.robot.length_m / 2 + margin, robot.robot.width_m / 2 + margin)
    budget = dict(cycle_expansions=cfg.plan_expansions, cycle_s=cfg.plan_time_s, look_m=cfg.look_m)
    return cost, Replanner(planner, cfg.replan_gain, stand_m=stand, **budget)


def check_task(terrain: ElevationMap, robot: RobotSpec, start, goal, tolerance_m: float) -> None:
    """Refuse a start or goal off the map (with half the robot's diagonal to spare), on
    unknown terrain, or a goal the robot already stands on."""
    reach = math.hypot(robot.length_m, robot.width_m) / 2
    x0, x1, y0, y1 = terrain.extent
    for name, (x, y, *_) in (("start", start), ("goal", goal)):
        if not all(math.isfinite(v) for v in (x, y)):
            raise MtrmapError(f"the {name} must be finite numbers, got ({x}, {y})")
        if not (x0 + reach <= x <= x1 - reach and y0 + reach <= y <= y1 - reach):
            raise MtrmapError(
                f"the {name} ({x:g}, {y:g}) is off the map or within {reach:.2f} m of its edge "
                f"(the map spans x {x0:.2f}..{x1:.2f}, y {y0:.2f}..{y1:.2f} m)"
            )
        z = float(terrain.sample_bilinear(np.array([x]), np.array([y]))[0])
        if not math.isfinite(z):
            raise MtrmapError(f"the {name} ({x:g}, {y:g}) is on unknown terrain (NaN heights)")
    if math.hypot(goal[0] - start[0], goal[1] - start[1]) <= max(tolerance_m, reach):
        raise MtrmapError(
            f"the goal ({goal[0]:g}, {goal[1]:g}) is under the robot at the start: give a goal "
            f"farther than {max(tolerance_m, reach):.2f} m"
        )


def _reason_of(failure: str) -> str:
    """The :data:`REASONS` word of a vehicle's failure text."""
    if failure.startswith("tipped over"):
        return "tilt"
    for reason in ("left the map", "left the path"):
        if failure.startswith(reason):
            return reason
    return "physics"


def uncertain_as_unknown(
    trav: np.ndarray, observed: np.ndarray, penalty: float, min_probability: float
) -> np.ndarray:
    """(8, H, W) ``trav`` with NaN where only the unseen penalty puts P below
    ``min_probability`` = t: P = sigmoid(l - penalty (1 - observed)) < t <= sigmoid(l), with l
    the network's logit (``observed``: (8, H, W) footprint shares). Equivalently
    sigmoid(logit(t) - penalty (1 - observed)) <= P < t, evaluated only where P < t and the
    footprint was partly unseen (a small share of a map: no logit of every cell)."""
    with np.errstate(invalid="ignore"):
        candidates = np.flatnonzero((trav < min_probability) & (observed < 1))
    if not len(candidates):
        return trav
    threshold = math.log(min_probability / (1 - min_probability))
    unseen = 1 - observed.ravel()[candidates]
    floor = 1 / (1 + np.exp(np.float32(penalty) * unseen - np.float32(threshold)))
    out = trav.copy()
    flat = out.ravel()
    flat[candidates[trav.ravel()[candidates] >= floor]] = np.nan
    return out


def _distance(a, b) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])


def error_stats(errors: list[float]) -> dict[str, float]:
    """The median, 95th percentile and largest of ``errors`` (m), and the last."""
    e = np.asarray(errors, np.float64)
    return {"median": round(float(np.median(e)), 4), "p95": round(float(np.percentile(e, 95)), 4),
            "max": round(float(e.max()), 4), "final": round(float(e[-1]), 4)}  # fmt: skip


def _median_of(rows: list[tuple], i: int) -> float:
    """The median of field ``i`` over the cycles that have it (a first frame has no change)."""
    values = [r[i] for r in rows if math.isfinite(r[i])]
    return float(np.median(values)) if values else math.nan


def _corner_centre(emap: ElevationMap) -> tuple[float, float]:
    """The map-frame centre of ``emap``'s cell (0, 0)."""
    return emap.origin[0] + emap.resolution / 2, emap.origin[1] + emap.resolution / 2
