"""``mtrmap plan`` (a direction-aware Hybrid A* path over an elevation map's MTrMap),
``mtrmap drive`` (follow a path in the MuJoCo simulation and judge the drive) and
``mtrmap navigate`` (the closed loop: sense, map, plan and drive on its own)."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from mtrmap.cli.common import (
    DRIFT_PERCENT,
    FINITE,
    NATURAL,
    POSITIVE,
    MtrmapError,
    add_fill_holes_arg,
    add_map_reading_args,
    add_robot_args,
    check_output_file,
    given_robot,
    load_map_from_args,
    resolve_model,
    robot_alone_from_args,
)


def parse_pose(text: str, option: str, yaw_required: bool) -> tuple[float, float, float | None]:
    """``X,Y,YAW_DEG`` (or ``X,Y`` where the yaw is optional) -> (x, y, yaw rad or None)."""
    parts = [p.strip() for p in text.split(",")]
    counts = (3,) if yaw_required else (2, 3)
    form = "X,Y,YAW_DEG" if yaw_required else "X,Y[,YAW_DEG]"
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = []
    if len(values) not in counts or not all(math.isfinite(v) for v in values):
        raise MtrmapError(f"{option} expects {form} (metres, degrees), got {text!r}")
    yaw = math.radians(values[2]) if len(values) == 3 else None
    return values[0], values[1], yaw


def cmd_plan(args: argparse.Namespace) -> None:
    from mtrmap.plan.run import PlanRequest, plan_on_map, write_path_csv

    start = parse_pose(args.start, "--start", yaw_required=True)
    goal = parse_pose(args.goal, "--goal", yaw_required=False)
    check_output_file(args.out, "--out")
    check_output_file(args.png, "--png")
    emap = load_map_from_args(args.elevation, args)
    given = {
        "min_probability": args.min_probability,
        "weight": args.weight,
        "margin_cells": args.margin_cells,
    }  # None: the library's defaults (mtrmap.plan.costmap.CostConfig)
    request = PlanRequest(
        isotropic=args.isotropic,
        unknown_cost=args.unknown_cost,
        turning_radius_m=args.turning_radius,
        fill_holes_cells=args.fill_holes,
        **{k: v for k, v in given.items() if v is not None},
    )
    mtr_path = Path(args.mtrmap) if args.mtrmap else None
    model = resolve_model(args.model)
    result = plan_on_map(emap, start, goal, request, model, mtr_path, given_robot(args),
                         args.any_robot)  # fmt: skip
    write_path_csv(Path(args.out), result.plan.poses)
    p = result.plan
    print(
        f"path of {p.length_m:.2f} m ({len(p.poses)} poses, cost {p.cost:.2f}) in "
        f"{p.seconds * 1000:.0f} ms, {p.expansions} expansions -> {args.out}"
    )
    if args.png:
        from mtrmap.viz import save_figure
        from mtrmap.viz.plan import plot_plan

        save_figure(plot_plan(emap, result, start, goal), args.png)
        print(f"figure -> {args.png}")


def cmd_drive(args: argparse.Namespace) -> None:
    from mtrmap.config import to_dict
    from mtrmap.fsutil import atomic_write_bytes
    from mtrmap.sim.drive import (
        TRACK_COLUMNS,
        DriveConfig,
        drive_path,
        drive_physics,
        read_path_csv,
    )

    check_output_file(args.out, "--out")
    check_output_file(args.plot, "--plot")
    path = read_path_csv(args.path)
    emap = load_map_from_args(args.elevation, args)
    goal_yaw = None if args.goal_yaw is None else math.radians(args.goal_yaw)
    robot_file = robot_alone_from_args(args)
    cfg = DriveConfig.for_robot(robot_file, speed_mps=args.speed)
    robot, steering = robot_file.robot, robot_file.steering
    physics = drive_physics(robot)
    result = drive_path(emap, path, cfg, robot, steering, goal_yaw_rad=goal_yaw, physics=physics)
    record = {
        **result.summary(),
        "goal_yaw_deg": args.goal_yaw,
        "map": str(args.elevation),
        "path": str(args.path),
        "config": to_dict(cfg),
        "robot": to_dict(robot),
        "steering": to_dict(steering),
        "physics": to_dict(physics),
        "track_columns": list(TRACK_COLUMNS),
        "track": [[round(float(v), 4) for v in row] for row in result.track],
    }
    atomic_write_bytes(args.out, (json.dumps(record, indent=1) + "\n").encode())
    verdict = "success" if result.success else "failure"
    print(
        f"{verdict}: {result.reason}; {result.distance_m:.2f} m in {result.time_s:.1f} s, "
        f"{result.goal_distance_m:.2f} m from the goal -> {args.out}"
    )
    if args.plot:
        from mtrmap.viz import save_figure
        from mtrmap.viz.drive import plot_drive

        fig = plot_drive(emap, path, result, cfg.max_tilt_deg, title=Path(args.path).name)
        save_figure(fig, args.plot)
        print(f"figure -> {args.plot}")


def cmd_navigate(args: argparse.Namespace) -> None:
    from mtrmap.config import to_dict
    from mtrmap.fsutil import atomic_write_bytes
    from mtrmap.hardware import machine_summary
    from mtrmap.navigation.loop import NavigateConfig, Navigator

    start = parse_pose(args.start, "--start", yaw_required=True)
    goal = parse_pose(args.goal, "--goal", yaw_required=False)
    for path, option in ((args.out, "--out"), (args.plot, "--plot")):
        check_output_file(path, option)
    given = {"seed": args.seed, "time_limit_s": args.time_limit, "isotropic": args.isotropic}
    given |= {"cycle_hz": args.cycle_hz, "speed_mps": args.speed,
              "max_reverse_climb_deg": args.max_reverse_climb,
              "max_reverse_descent_deg": args.max_reverse_descent,
              "plan_time_s": args.plan_time, "plan_wait_s": args.plan_wait,
              "pose": args.pose, "drift": None if args.drift is None else args.drift / 100,
              "fix_every_s": args.fix_every}  # fmt: skip
    cfg = NavigateConfig(**{k: v for k, v in given.items() if v is not None})
    terrain = load_map_from_args(args.terrain, args)
    model = resolve_model(args.model)
    # the lidar: --sensor's model (a preset or file), where the robot file mounts it
    navigator = Navigator(terrain, model, args.sensor, cfg, robot=given_robot(args),
                          any_robot=args.any_robot)  # fmt: skip
    frames = _frame_writer(Path(args.frames), goal) if args.frames else None
    result = navigator.run(start, goal, frames)
    record = {
        **result.summary(),
        "terrain": str(args.terrain),
        "start": list(args.start.split(",")),
        "goal": list(args.goal.split(",")),
        "sensor": args.sensor or "vlp16",
        "config": to_dict(cfg),
        "machine": machine_summary(),
        "track": [[round(float(v), 4) for v in row] for row in result.track],
    }
    atomic_write_bytes(args.out, (json.dumps(record, indent=1) + "\n").encode())
    verdict = "success" if result.success else "failure"
    ms = result.compute_ms["total"]
    print(
        f"{verdict} ({result.reason}): {result.detail}; {result.distance_m:.1f} m in "
        f"{result.time_s:.1f} s, {result.cycles} cycles, {result.replans} plans; compute "
        f"{ms['median']:.0f} ms median, {ms['p95']:.0f} ms p95 a cycle "
        f"({'keeps up' if result.keeps_up else 'does not keep up'} at {cfg.cycle_hz:g} Hz) "
        f"-> {args.out}"
    )
    if args.plot:
        from mtrmap.viz import save_figure
        from mtrmap.viz.navigation import plot_navigation

        save_figure(
            plot_navigation(terrain, result, start, goal, Path(args.terrain).name), args.plot
        )
        print(f"figure -> {args.plot}")


def _frame_writer(folder: Path, goal):
    """A callback that draws each cycle into FOLDER/cycle_NNNN.png."""
    folder.mkdir(parents=True, exist_ok=True)

    def write(cycle) -> None:
        import matplotlib.pyplot as plt

        from mtrmap.viz import save_figure
        from mtrmap.viz.navigation import plot_cycle

        fig = plot_cycle(cycle, goal)
        save_figure(fig, folder / f"cycle_{cycle.index:04d}.png")
        plt.close(fig)

    return write


def add_parsers(sub) -> None:
    p = sub.add_parser(
        "plan",
        help="plan a forward path for the robot with its MTrMap (direction-aware Hybrid A*)",
        description="Hybrid A* over (x, y, yaw) with the robot's turning radius, driving "
        "forward. A pose's P(traversable) is read from the MTrMap at the robot's front centre, "
        "interpolated between the two nearest headings; poses below --min-probability are "
        "forbidden, the rest cost 1 + weight * (1 - P) per metre; unknown cells are forbidden "
        "unless --unknown-cost is given. Writes PATH.csv (x, y, yaw_deg, a row every 0.05 m). "
        "Exit 0 with a path, 3 when no path exists, 2 for bad input.",
    )
    p.add_argument("elevation", help="elevation map file (any format mtrmap reads)")
    p.add_argument("--start", required=True, help="X,Y,YAW_DEG of the robot's centre (map frame)")
    p.add_argument("--goal", required=True, help="X,Y[,YAW_DEG]: without a yaw, any heading")
    p.add_argument("--out", required=True, help="PATH.csv to write")
    p.add_argument("--mtrmap", help="use this MTrMap .npz (default: computed with --model)")
    p.add_argument("--model", default="default", help="student checkpoint, or default (shipped)")
    p.add_argument("--png", help="also draw the map, the path and the start and goal here")
    p.add_argument(
        "--isotropic",
        choices=("min", "max", "geometric"),
        help="plan with an isotropic cost instead, for comparison: the min or max of the MTrMap "
        "over headings, or the geometric baseline's isotropic costmap",
    )
    p.add_argument(
        "--min-probability",
        type=POSITIVE,
        help="poses with a lower P(traversable) are forbidden (default 0.7)",
    )
    p.add_argument(
        "--weight",
        type=float,
        help="lambda: cost per metre is 1 + lambda * (1 - P) (default 5)",
    )
    p.add_argument(
        "--margin-cells",
        type=NATURAL,
        help="read each pose's P as the least within this many cells (default 2)",
    )
    p.add_argument(
        "--unknown-cost",
        type=float,
        help="allow unknown cells at this extra cost per metre (default: forbidden)",
    )
    p.add_argument(
        "--turning-radius",
        type=POSITIVE,
        help="minimum turning radius of the robot's centre, m (default: its robot file's, "
        "with the planner's margin)",
    )
    add_fill_holes_arg(p)
    add_map_reading_args(p)
    add_robot_args(p)
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser(
        "drive",
        help="follow a path (PATH.csv) in the MuJoCo simulation and say whether it was driven",
        description="Places the robot (--robot, or the one --model was made for: the Hunter "
        "SE for the shipped model) at the path's first pose on the elevation map, lets it "
        "settle, and follows the path with pure pursuit at --speed. The path is a CSV with "
        "columns x, y, yaw_deg (at least) of the robot's centre, map frame, metres, degrees "
        "counter-clockwise from +x. Success: within 0.5 m of the last pose (and within 30 deg "
        "of --goal-yaw when given), |roll| and |pitch| never over 45 deg, no stall (under "
        "5 cm of progress in 3 s), within the time limit. RESULT.json holds success, reason, "
        "final_x, final_y, final_yaw_deg, time_s, distance_m, max_roll_deg, max_pitch_deg, "
        "tracking errors, the config and the track. Exit 0 whether or not the drive "
        "succeeded (RESULT.json says); 2 for bad input (a malformed path, a start off the map "
        "or on unknown cells, a speed <= 0).",
    )
    p.add_argument("elevation", metavar="MAP", help="elevation map file (any format mtrmap reads)")
    p.add_argument("--path", required=True, help="PATH.csv with columns x, y, yaw_deg")
    p.add_argument("--out", required=True, help="RESULT.json to write")
    p.add_argument("--plot", help="also draw the path, the track and the tilt here (.png, .pdf)")
    p.add_argument(
        "--speed",
        type=POSITIVE,
        metavar="V",
        help="cruise speed in m/s (default: the robot file's motion.speed_mps)",
    )
    p.add_argument(
        "--goal-yaw",
        dest="goal_yaw",
        type=FINITE,
        metavar="DEG",
        help="goal heading in degrees counter-clockwise from +x; the drive must end within "
        "30 deg of it",
    )
    add_map_reading_args(p)
    add_robot_args(p, check_model=False)
    p.set_defaults(func=cmd_drive)

    p = sub.add_parser(
        "navigate",
        help="the closed loop: the robot senses, maps, plans and drives on its own to a goal",
        description="Places the robot (--robot, or the model's own) at --start with an empty "
        "map and repeats, at "
        "--cycle-hz: one lidar turn from its simulated pose (rolling and pitching with the "
        "ground), fused into its own elevation map (heights with variance, outliers "
        "rejected); the robot-centred 20 m MTrMap window updated with the student; a "
        "Hybrid A* replan from its pose, unknown cells allowed at a cost, kept unless a new "
        "plan is clearly cheaper; one cycle of pure pursuit in MuJoCo. RESULT.json holds "
        "mtrmap drive's keys (success, reason, final pose, time, distance, tilt) and reason "
        "(reached, no path, stall, tilt, time out, left the path; the give-up rule is in "
        "docs/guide/navigation.md), replans, cycles, the observed share of "
        "the terrain, compute per cycle (scan, fuse, map, plan: median and p95 ms) and "
        "keeps_up (whether that compute fits a cycle on this machine). Exit 0 whether or "
        "not the robot arrived; 2 for bad input (a start or goal off the map, on unknown "
        "cells or under the robot, an unreadable sensor file).",
    )
    p.add_argument("terrain", metavar="TERRAIN", help="the world's elevation map (any format)")
    p.add_argument("--start", required=True, help="X,Y,YAW_DEG of the robot's centre (map frame)")
    p.add_argument("--goal", required=True, help="X,Y[,YAW_DEG] to reach (within 0.5 m)")
    p.add_argument("--out", required=True, help="RESULT.json to write")
    p.add_argument("--sensor", help="vlp16 (default), os1-32, or a YAML/JSON lidar file")
    p.add_argument(
        "--isotropic",
        choices=("min", "max", "geometric"),
        help="plan with an isotropic cost instead (min / max of the 8 directions, or the "
        "geometric baseline), for comparison",
    )
    p.add_argument("--model", default="default", help="student checkpoint, or default (shipped)")
    p.add_argument("--plot", help="draw the terrain, the plans, the track and the map here")
    p.add_argument("--frames", metavar="DIR", help="write one PNG per cycle into DIR")
    p.add_argument("--seed", type=NATURAL, help="lidar noise seed (default 0)")
    p.add_argument("--time-limit", type=POSITIVE, metavar="S", help="simulated seconds")
    p.add_argument("--cycle-hz", type=POSITIVE, help="cycles per second (default 2)")
    p.add_argument(
        "--speed",
        type=POSITIVE,
        metavar="V",
        help="cruise speed, m/s (default: the robot file's motion.speed_mps)",
    )
    p.add_argument(
        "--max-reverse-climb",
        type=float,
        metavar="DEG",
        help="never back up a slope steeper than this on the robot's map (default 15: the "
        "Hunter SE stalls backing up 20 deg, which it climbs forward)",
    )
    p.add_argument(
        "--max-reverse-descent",
        type=float,
        metavar="DEG",
        help="never back down a slope steeper than this (default 35; a 25 cm step's "
        "smoothed slope is steeper: the Hunter SE tipped over backing down 30 cm)",
    )
    p.add_argument(
        "--plan-time",
        type=POSITIVE,
        metavar="S",
        help="a cycle's search stops after this much compute and goes on next cycle where it "
        "stopped (default 0.25: half the 2 Hz cycle; lower it on a slower computer)",
    )
    p.add_argument(
        "--pose",
        choices=("odometry", "true"),
        help="the pose the robot registers, maps, plans and follows with: odometry (default; "
        "its wheels and gyro, slip included, drift growing on slopes and rough ground) or "
        "true (the simulator's)",
    )
    p.add_argument(
        "--drift",
        type=DRIFT_PERCENT,
        metavar="PCT",
        help="odometry error beyond slip, %% of the distance driven (0..50, default 0): the "
        "wheels' scale and a gyro bias that each stray a 10 m drive by this much",
    )
    p.add_argument(
        "--fix-every",
        type=POSITIVE,
        metavar="S",
        help="a localisation corrects the odometry this often, with a jump (default never)",
    )
    p.add_argument(
        "--plan-wait",
        type=POSITIVE,
        metavar="S",
        help="standing this long without a plan while the search runs on is 'no path', not "
        "a proof (default 30)",
    )
    add_map_reading_args(p)
    add_robot_args(p)
    p.set_defaults(func=cmd_navigate)
