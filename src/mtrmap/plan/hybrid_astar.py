"""Hybrid A* over (x, y, yaw) for a car-like robot driving forward (Dolgov et al. 2008).

The search expands forward arcs of the robot's turning radius (and half of it, and straight)
from continuous poses, and closes a pose's (x, y, yaw) bin once it is expanded. Each arc is
sampled every map cell: every sample pose must be allowed by the costmap, and the arc costs
its length times the mean cost per metre of its samples (1 + lambda (1 - P)). Near the goal a
Dubins curve to the goal is tried and kept when it is allowed (the analytic expansion).

With ``reverse`` the search also expands backward arcs, each metre ``reverse_cost`` times
dearer and each change of direction ``switch_cost_m`` extra: a robot that meets a dead end
backs out. A pose driven backward reads the MTrMap at the heading it *moves* in (its yaw + pi)
and at its rear, which leads when reversing: the labels are forward drives, so this assumes
the robot climbs, descends and crosses the same terrain as well backward as forward (a
front-back symmetric body; the Hunter SE's rear-wheel drive and rear-heavy mass make it an
approximation, which docs/guide/planning.md states).

With ``point_turns`` (a skid robot) the search also turns on the spot, by one eighth of a turn
at a time: every yaw the robot passes through (each 5 degrees) must be allowed where it stands,
and the turn costs ``point_turn_cost_m`` per radian times the mean cost per metre there. The
turn's poses carry direction 0 (:data:`mtrmap.paths.TURN`).

The heuristic uses that the map is fixed: a 2-D Dijkstra from the goal over an 8-connected
grid of the costmap at twice its cell size, where moving one cell in direction k costs its
length times the cost per metre of the best P of heading k in the cell it enters. It knows the
directions (a slope that may be descended but not climbed is one-way in it too), so the search
spends almost no expansions in dead ends.
"""

from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.sparse import csgraph

from mtrmap.config import require
from mtrmap.errors import MtrmapError
from mtrmap.grid import NUM_DIRECTIONS
from mtrmap.paths import TURN, direction_runs
from mtrmap.plan import dubins
from mtrmap.plan.costmap import DirectionalCostmap


class NoPathError(MtrmapError):
    """The goal cannot be reached from the start on this map (exit 3 in ``mtrmap plan``).

    ``exhausted``: the search stopped at ``max_expansions``, so this is a budget, not a
    proof; otherwise every allowed pose was expanded, or the goal is cut off outright."""

    exit_code = 3

    def __init__(self, message: str, exhausted: bool = False):
        super().__init__(message)
        self.exhausted = exhausted


@dataclass(frozen=True)
class PlannerConfig:
    """Search settings.

    Attributes:
        turning_radius_m: the tightest turn of a path (of the robot centre), required: the
            robot's, with a margin (:attr:`mtrmap.robots.RobotFile.planning_radius_m`).
        step_m: arc length of one expansion.
        xy_bin_m, yaw_bins: the closed set's bins.
        goal_tolerance_m, goal_yaw_tolerance_deg: a pose this close to the goal ends the search.
        dubins_within_m: try the analytic expansion from poses this close to the goal.
        heuristic_weight: w in f = g + w h (1: optimal for the discretisation; more: faster).
        max_expansions: give up (no path) after this many.
        sample_m: output path spacing.
        reverse: also drive backward (off by default: ``mtrmap plan`` plans forward).
        reverse_cost: a metre driven backward costs this times a metre forward.
        switch_cost_m: extra cost of each change between forward and backward.
        point_turns: also turn on the spot (a skid robot), by 45 degrees per expansion.
        point_turn_cost_m: a radian turned on the spot costs as many metres driven.
    """

    turning_radius_m: float
    step_m: float = 0.3
    xy_bin_m: float = 0.1
    yaw_bins: int = 72
    goal_tolerance_m: float = 0.2
    goal_yaw_tolerance_deg: float = 10.0
    dubins_within_m: float = 5.0
    heuristic_weight: float = 1.3
    max_expansions: int = 50_000
    sample_m: float = 0.05
    reverse: bool = False
    reverse_cost: float = 2.0
    switch_cost_m: float = 3.0
    point_turns: bool = False
    point_turn_cost_m: float = 1.0

    def __post_init__(self) -> None:
        require(
            self,
            turning_radius_m="(0, inf)",
            step_m="(0, inf)",
            xy_bin_m="(0, inf)",
            yaw_bins="[4, 3600]",
            goal_tolerance_m="(0, inf)",
            goal_yaw_tolerance_deg="(0, 180]",
            dubins_within_m="[0, inf)",
            heuristic_weight="[1, inf)",
            max_expansions="[1, inf)",
            sample_m="(0, 0.1]",
            reverse_cost="[1, inf)",
            switch_cost_m="[0, inf)",
            point_turn_cost_m="[0, inf)",
        )


@dataclass(frozen=True)
class Plan:
    """A planned path: (N, 3) poses x, y (m), yaw (rad) every ~``sample_m``, and its stats;
    ``directions`` (N,) int8: +1 where the robot drives forward into the pose, -1 backward."""

    poses: np.ndarray
    cost: float
    length_m: float
    expansions: int
    seconds: float
    directions: np.ndarray | None = None

    @property
    def reverses(self) -> bool:
        return self.directions is not None and bool((self.directions < 0).any())


def plan_path(
    costmap: DirectionalCostmap,
    start: tuple[float, float, float],
    goal: tuple[float, float, float | None],
    cfg: PlannerConfig,
) -> Plan:
    """The cheapest forward path from ``start`` (x, y, yaw rad) to ``goal`` (x, y, yaw rad or
    None for any heading) found by Hybrid A*.

    Raises:
        MtrmapError: a start or goal off the map, unknown or forbidden.
        NoPathError: the search exhausted every allowed pose (no path on this map), or spent
            ``cfg.max_expansions`` (``exhausted``: no proof).
    """
    search = Search(costmap, start, goal, cfg)
    plan = search.step()
    if plan is None:
        raise NoPathError(
            f"no path from the start to the goal on this map within {search.expansions} expansions",
            exhausted=True,
        )
    return plan


class Search:
    """A Hybrid A* search that can stop and go on: the anytime planner's unit of work.

    :meth:`step` expands until it finds the goal (a :class:`Plan`), reaches its budget of this
    call (None: call it again, the open list kept) or empties the open list (a proof:
    :class:`NoPathError`). The costmap is the one it was made with: a caller that goes on
    with a search while its map changes checks the plan on the new map
    (:meth:`DirectionalCostmap.path_cost`) before it trusts it.

    Raises (from the constructor): MtrmapError for a start or goal off the map, unknown or
    forbidden; NoPathError when the goal is cut off from the start even ignoring kinematics.
    """

    def __init__(
        self,
        costmap: DirectionalCostmap,
        start: tuple[float, float, float],
        goal: tuple[float, float, float | None],
        cfg: PlannerConfig,
    ):
        t0 = time.perf_counter()
        check_endpoints(costmap, start, goal)
        self.costmap, self.start, self.goal, self.cfg = costmap, tuple(start), goal, cfg
        self._search = _Search(costmap, cfg, start, goal)
        if not math.isfinite(self._search._h(start)):  # cut off even ignoring kinematics
            raise NoPathError("no path from the start to the goal on this map")
        self.seconds = time.perf_counter() - t0

    @property
    def expansions(self) -> int:
        """Poses expanded so far, over every call."""
        return self._search.expansions

    def step(self, max_expansions: int | None = None, deadline: float | None = None):
        """Go on searching until the goal (the :class:`Plan`), ``max_expansions`` more
        expansions (default: up to ``cfg.max_expansions`` in all) or the
        ``time.perf_counter()`` ``deadline`` (None: paused).

        Raises:
            NoPathError: every allowed pose was expanded (a proof, ``exhausted`` False).
        """
        t0 = time.perf_counter()
        total = self.cfg.max_expansions
        limit = total if max_expansions is None else min(total, self.expansions + max_expansions)
        found = self._search.run(limit, deadline)
        self.seconds += time.perf_counter() - t0
        if found is None:
            return None
        samples, cost = found
        poses, directions = resample_directed(samples, self.cfg.sample_m)
        length = float(np.hypot(*np.diff(poses[:, :2], axis=0).T).sum())
        return Plan(poses, cost, length, self.expansions, self.seconds, directions)

    def use_map(self, costmap: DirectionalCostmap) -> None:
        """Read ``costmap`` (the same grid, newer) for every expansion from now on, and its
        heuristic; the open list keeps the costs it was given on the older one."""
        search = self._search
        self.costmap = search.map = costmap
        search.heuristic = _heuristic_grid(costmap, self.goal, self.cfg)

    @property
    def spent(self) -> bool:
        """The search has used its whole budget (``cfg.max_expansions``)."""
        return self.expansions >= self.cfg.max_expansions


def check_endpoints(costmap: DirectionalCostmap, start, goal) -> None:
    """Refuse a start or goal the robot cannot stand on: off the map, unknown, forbidden."""
    for name, (x, y, yaw) in (("start", start), ("goal", goal)):
        _, _, inside = costmap.cells(np.array([x]), np.array([y]))
        if not inside[0]:
            raise MtrmapError(f"the {name} ({x:g}, {y:g}) is off the map")
        yaws = np.array([yaw]) if yaw is not None else np.arange(NUM_DIRECTIONS) * np.pi / 4
        p = costmap.probability(np.full(yaws.shape, x), np.full(yaws.shape, y), yaws)
        cost = costmap.cost_per_metre(p)
        heading = f" at {math.degrees(yaw):g} deg" if yaw is not None else " at any heading"
        if np.isnan(p).all() and costmap.cfg.unknown_cost is None:
            raise MtrmapError(
                f"the {name} ({x:g}, {y:g}){heading} is on unknown terrain (or within half the "
                "robot's length of the map's edge); unknown cells are forbidden"
            )
        if not np.isfinite(cost).any():
            raise MtrmapError(
                f"the {name} ({x:g}, {y:g}){heading} is forbidden: P(traversable) "
                f"{np.nanmax(p):.2f} < {costmap.cfg.min_probability:g}"
            )


def resample(poses: np.ndarray, spacing: float) -> np.ndarray:
    """Poses every ``spacing`` metres or less along a polyline of poses (the ends kept)."""
    d = np.hypot(*np.diff(poses[:, :2], axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(d)])
    n = max(int(math.ceil(s[-1] / spacing)), 1)
    t = np.linspace(0, s[-1], n + 1)
    yaw = np.unwrap(poses[:, 2])
    out = np.stack([np.interp(t, s, poses[:, i]) for i in (0, 1)] + [np.interp(t, s, yaw)], 1)
    out[:, 2] = np.mod(out[:, 2] + np.pi, 2 * np.pi) - np.pi
    return out


def resample_directed(samples: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """(poses (N, 3), directions (N,) int8) every ``spacing`` metres or less along (M, 4)
    samples x, y, yaw, direction; each run of one direction is resampled on its own and a cusp
    pose ends one run and starts the next."""
    poses, dirs = [], []
    for run, direction in direction_runs(samples[:, 3].astype(np.int8)):
        if run.stop - run.start >= 2:
            part = samples[run, :3]
            # a turn on the spot keeps its poses (every 5 degrees); a drive: every `spacing` m
            part = part if direction == TURN else resample(part, spacing)
            poses.append(part)
            dirs.append(np.full(len(part), direction, np.int8))
    return np.concatenate(poses), np.concatenate(dirs)


class _Search:
    """One Hybrid A* search (the state of a call to :func:`plan_path`)."""

    def __init__(self, costmap: DirectionalCostmap, cfg: PlannerConfig, start, goal):
        self.map, self.cfg, self.start, self.goal = costmap, cfg, start, goal
        self.curvatures = np.array([0.0, 0.5, -0.5, 1.0, -1.0]) / cfg.turning_radius_m
        n = max(int(math.ceil(cfg.step_m / (costmap.resolution * 0.9))), 2)
        self.s = np.linspace(0, cfg.step_m, n + 1)[1:]  # arc-length samples of a primitive
        self.heuristic = _heuristic_grid(costmap, goal, cfg)
        self.gears = (1, -1) if cfg.reverse else (1,)
        self._primitives()
        # the search's state, kept between calls of run()
        self.open = [(0.0, 0.0, 0, tuple(start), _START)]  # f, g, node, pose, last gear
        self.parents: dict[int, tuple[int, np.ndarray]] = {}
        self.closed: set[tuple[int, int, int]] = set()
        self.count, self.expansions = 1, 0

    def run(self, limit: int, deadline: float | None = None):
        """((M, 4) samples x, y, yaw, direction from the start to the goal, cost), or None
        once ``limit`` expansions in all or the ``deadline`` are reached (the state kept)."""
        cfg, open_heap, closed, parents = self.cfg, self.open, self.closed, self.parents
        while open_heap and self.expansions < limit:
            if deadline is not None and time.perf_counter() >= deadline:
                return None
            _, g, node, pose, gear = heapq.heappop(open_heap)
            key = (*self._bin(pose), gear)
            if key in closed:
                continue
            closed.add(key)
            self.expansions += 1
            final = self._finish(pose)
            if final is not None:
                tail, tail_cost = final
                return self._trace(parents, node, tail), g + tail_cost
            for end, samples, cost, move in self._expand(pose, gear):
                if (*self._bin(end), move) in closed:
                    continue
                h = self._h(end)
                if not math.isfinite(h):
                    continue
                parents[self.count] = (node, samples)
                f = g + cost + cfg.heuristic_weight * h
                heapq.heappush(open_heap, (f, g + cost, self.count, end, move))
                self.count += 1
        if open_heap:
            return None
        raise NoPathError("no path from the start to the goal on this map")

    def _bin(self, pose) -> tuple[int, int, int]:
        b = self.cfg.xy_bin_m
        k = int(np.floor(np.mod(pose[2], 2 * np.pi) / (2 * np.pi) * self.cfg.yaw_bins))
        return int(pose[0] // b), int(pose[1] // b), k % self.cfg.yaw_bins

    def _expand(self, pose, gear: int):
        """(end pose, (n, 4) samples, cost, gear) of each allowed primitive from ``pose``,
        reached in ``gear``: +1 forward, -1 backward, ``_START``, or a turn on the spot after
        either (:func:`_after_turn`: a turn keeps the gear before it, so that forward, a turn
        and backward still pay the switch)."""
        out = self._arcs(pose, gear)
        if self.cfg.point_turns:  # turns chain: 45 degrees per expansion, any number of them
            out += self._spot_turns(pose, gear)
        return out

    def _spot_turns(self, pose, gear: int):
        """Turns on the spot by +-45 degrees from ``pose`` where every yaw passed is allowed."""
        x, y, yaw = pose
        out = []
        for sign in (1.0, -1.0):
            turn = self._turn(x, y, yaw, yaw + sign * math.pi / 4)
            if turn is not None:
                out.append(((x, y, float(turn[0][-1, 2])), *turn, _after_turn(gear)))
        return out

    def _turn(self, x: float, y: float, yaw0: float, yaw1: float):
        """((n, 4) samples, cost) of a turn on the spot at (x, y) from ``yaw0`` to ``yaw1`` the
        short way, a sample every 5 degrees, or None where a yaw on the way is not allowed."""
        delta = _wrap(yaw1 - yaw0)
        n = max(int(math.ceil(abs(delta) / math.radians(5.0) - 1e-9)), 1)
        yaws = yaw0 + delta * np.arange(1, n + 1) / n
        xs, ys = np.full(n, x), np.full(n, y)
        per_metre = self.map.cost_per_metre(self.map.probability(xs, ys, yaws))
        if not np.isfinite(per_metre).all():
            return None
        samples = np.stack([xs, ys, yaws, np.full(n, TURN)], axis=1)
        return samples, self.cfg.point_turn_cost_m * abs(delta) * float(per_metre.mean())

    def _turn_drive_turn(self, pose):
        """(tail samples, cost) of the analytic tail of a robot that turns on the spot: turn to
        face the goal, drive straight to it, turn to its yaw; None where a pose is not allowed."""
        (x, y, yaw), (gx, gy, gyaw) = pose, self.goal
        if math.hypot(gx - x, gy - y) <= self.cfg.goal_tolerance_m:  # there: turn to its yaw
            return None if gyaw is None else self._turn(x, y, yaw, gyaw)
        bearing = math.atan2(gy - y, gx - x)
        parts, cost = [], 0.0
        if abs(_wrap(bearing - yaw)) > 1e-9:  # face the goal first
            first = self._turn(x, y, yaw, bearing)
            if first is None:
                return None
            parts, cost = [first[0]], first[1]
        distance = math.hypot(gx - x, gy - y)
        n = max(int(math.ceil(distance / (0.9 * self.map.resolution))), 1)
        t = np.arange(1, n + 1) / n
        line = np.column_stack([x + t * (gx - x), y + t * (gy - y), np.full(n, bearing)])
        per_metre = self.map.cost_per_metre(self.map.probability(*line.T))
        if not np.isfinite(per_metre).all():
            return None
        parts.append(np.column_stack([line, np.ones(n)]))
        cost += distance * float(per_metre.mean())
        if gyaw is not None and abs(_wrap(gyaw - bearing)) > math.radians(1.0):
            last = self._turn(gx, gy, bearing, gyaw)
            if last is None:
                return None
            parts.append(last[0])
            cost += last[1]
        return np.concatenate(parts), cost

    def _primitives(self) -> None:
        """Each arc of every gear, in the frame of the pose it starts from: (A, n) offsets
        along and across the heading and the heading's change, and each arc's move (+1, -1)."""
        kappa = np.tile(self.curvatures, len(self.gears))[:, None]
        self.moves = np.repeat(np.array(self.gears), len(self.curvatures))
        s = self.moves[:, None] * self.s[None, :]
        turn = kappa * s
        straight = np.abs(kappa) < 1e-12
        safe = np.where(straight, 1.0, kappa)
        self.along = np.where(straight, s, np.sin(turn) / safe)
        self.across = np.where(straight, 0.0, (1 - np.cos(turn)) / safe)
        self.turns = turn
        self.backward = (self.moves < 0)[:, None]
        self.travel = np.where(self.backward, np.pi, 0.0)  # heading of travel: yaw (+ pi back)

    def _arcs(self, pose, gear: int):
        """(end pose, (n, 4) samples, cost, move) of each allowed arc of every gear from
        ``pose``: one costmap read for all of them."""
        x, y, yaw = pose
        c, s = math.cos(yaw), math.sin(yaw)
        xs = x + c * self.along - s * self.across
        ys = y + s * self.along + c * self.across
        yaws = yaw + self.turns
        per_metre = self.map.cost_per_metre(
            self.map.probability(xs, ys, yaws + self.travel, self.backward)
        )
        ok = np.isfinite(per_metre).all(axis=1)
        if not ok.any():
            return []
        cfg = self.cfg
        last = _last_move(gear)
        samples = np.stack([xs, ys, yaws, np.broadcast_to(self.moves[:, None], xs.shape)], axis=2)
        mean = per_metre[ok].sum(axis=1) / per_metre.shape[1]
        out = []
        for i, m in zip(np.flatnonzero(ok), mean, strict=True):
            move = int(self.moves[i])
            scale = 1.0 if move > 0 else cfg.reverse_cost
            switch = cfg.switch_cost_m if last and last != move else 0.0
            end = (float(xs[i, -1]), float(ys[i, -1]), float(yaws[i, -1]))
            out.append((end, samples[i], cfg.step_m * scale * float(m) + switch, move))
        return out

    def _h(self, pose) -> float:
        """Cost-to-go estimate: the directional Dijkstra at the pose's front centre, and at
        least the straight distance."""
        grid, (x0, y0), cell = self.heuristic
        fx = pose[0] + self.map.front_offset_m * math.cos(pose[2])
        fy = pose[1] + self.map.front_offset_m * math.sin(pose[2])
        r, c = int((fy - y0) // cell), int((fx - x0) // cell)
        if not (0 <= r < grid.shape[0] and 0 <= c < grid.shape[1]):
            return math.inf
        return max(grid[r, c], math.hypot(self.goal[0] - pose[0], self.goal[1] - pose[1]))

    def _finish(self, pose):
        """(tail samples, cost) that end the search from ``pose``, or None: the pose is at the
        goal, or an allowed Dubins curve leads there."""
        cfg, (gx, gy, gyaw) = self.cfg, self.goal
        distance = math.hypot(gx - pose[0], gy - pose[1])
        yaw_ok = gyaw is None or abs(_wrap(pose[2] - gyaw)) <= math.radians(
            cfg.goal_yaw_tolerance_deg
        )
        if distance <= cfg.goal_tolerance_m and yaw_ok:
            return np.empty((0, 4)), 0.0
        if distance > cfg.dubins_within_m:
            return None
        tails = [self._dubins(pose)]
        if cfg.point_turns:  # the cheaper of a Dubins curve and turn, drive straight, turn
            tails.append(self._turn_drive_turn(pose))
        tails = [t for t in tails if t is not None]
        return min(tails, key=lambda t: t[1]) if tails else None

    def _dubins(self, pose):
        """(tail samples, cost) of the Dubins curve from ``pose`` to the goal, or None where a
        pose on it is not allowed."""
        cfg, (gx, gy, gyaw) = self.cfg, self.goal
        end_yaw = gyaw if gyaw is not None else math.atan2(gy - pose[1], gx - pose[0])
        found = dubins.shortest(tuple(pose), (gx, gy, end_yaw), cfg.turning_radius_m)
        if found is None:
            return None
        length, word, segments = found
        tail = dubins.sample(
            tuple(pose), word, segments, cfg.turning_radius_m, 0.9 * self.map.resolution
        )[1:]
        per_metre = self.map.cost_per_metre(
            self.map.probability(tail[:, 0], tail[:, 1], tail[:, 2])
        )
        if not np.isfinite(per_metre).all():
            return None
        tail = np.column_stack([tail, np.ones(len(tail))])  # the analytic tail drives forward
        return tail, length * float(per_metre.mean())

    def _trace(self, parents, node: int, tail: np.ndarray) -> np.ndarray:
        chunks = [tail]
        while node in parents:
            node, samples = parents[node]
            chunks.append(samples)
        chunks = [c for c in chunks[::-1] if len(c)]
        first = chunks[0][0, 3] if chunks else 1.0
        start = np.asarray([[*self.start, first]], np.float64)  # its gear: the first move's
        return np.concatenate([start, *chunks], axis=0)


_START = 2  # the gear of the start pose, reached by no move
_TURNED = {1: 3, 3: 3, -1: -3, -3: -3}  # the gear of a turn on the spot after a move (or turn)
_AFTER_START = 4  # the gear of a turn on the spot before any move


def _after_turn(gear: int) -> int:
    """The search gear of a turn on the spot made in ``gear``: it remembers the last move."""
    return _TURNED.get(gear, _AFTER_START)


def _last_move(gear: int) -> int:
    """+1 or -1: the direction of the last move before a state of ``gear``; 0: none yet."""
    return (gear > 0) - (gear < 0) if gear in _TURNED else 0


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _heuristic_grid(costmap: DirectionalCostmap, goal, cfg: PlannerConfig):
    """(cost-to-goal (h, w) grid, its origin, its cell size) of the front centre: Dijkstra from
    the goal's front-centre cells over the 8-connected coarse grid (see the module docstring)."""
    factor = 2
    trav = costmap.heading_probabilities()
    _, rows, cols = trav.shape
    h, w = rows // factor, cols // factor
    fine = trav[:, : h * factor, : w * factor]
    # optimistic: the best cell of each block; fmax skips NaN (an all-unknown block stays NaN,
    # forbidden) and, unlike nanmax, copies nothing (a fifth of a closed-loop cycle's plan)
    best = fine[:, 0::factor, 0::factor]
    for dr in range(factor):
        for dc in range(factor):
            if dr or dc:
                best = np.fmax(best, fine[:, dr::factor, dc::factor])
    per_metre = costmap.cost_per_metre(best)  # (8, h, w), inf where forbidden
    cell = costmap.resolution * factor
    index = np.arange(h * w).reshape(h, w)
    src, dst, weight = [], [], []
    for k in range(NUM_DIRECTIONS):
        dr, dc = round(math.sin(k * math.pi / 4)), round(math.cos(k * math.pi / 4))
        step = cell * math.hypot(dr, dc)
        r0, r1 = max(0, -dr), h - max(0, dr)
        c0, c1 = max(0, -dc), w - max(0, dc)
        a = index[r0:r1, c0:c1]
        b = index[r0 + dr : r1 + dr, c0 + dc : c1 + dc]
        cost = step * per_metre[k, r0 + dr : r1 + dr, c0 + dc : c1 + dc]
        ok = np.isfinite(cost)
        # reversed edges (b -> a): Dijkstra from the goal gives each cell its cost *to* the goal
        src.append(b[ok])
        dst.append(a[ok])
        weight.append(cost[ok])
    graph = sparse.csr_matrix(
        (np.concatenate(weight), (np.concatenate(src), np.concatenate(dst))), shape=(h * w, h * w)
    )
    goals = _goal_cells(costmap, goal, cell, (h, w))
    if not goals:
        return np.full((h, w), np.inf), costmap.origin, cell
    dist = csgraph.dijkstra(graph, directed=True, indices=goals, min_only=True)
    return dist.reshape(h, w), costmap.origin, cell


def _goal_cells(costmap: DirectionalCostmap, goal, cell: float, shape) -> list[int]:
    """Coarse cells the front centre occupies at the goal (every heading when none is given)."""
    gx, gy, gyaw = goal
    yaws = [gyaw] if gyaw is not None else list(np.linspace(0, 2 * np.pi, 16, endpoint=False))
    out = set()
    for yaw in yaws:
        fx = gx + costmap.front_offset_m * math.cos(yaw)
        fy = gy + costmap.front_offset_m * math.sin(yaw)
        r = int((fy - costmap.origin[1]) // cell)
        c = int((fx - costmap.origin[0]) // cell)
        if 0 <= r < shape[0] and 0 <= c < shape[1]:
            out.add(r * shape[1] + c)
    return sorted(out)
