"""``mtrmap scan``: the elevation map a robot's lidar makes of a terrain (simulated)."""

from __future__ import annotations

import argparse
import json

from mtrmap.cli.common import (
    COUNT,
    NATURAL,
    MtrmapError,
    add_map_reading_args,
    add_robot_args,
    check_output_file,
    load_map_from_args,
    robot_alone_from_args,
)


def cmd_scan(args: argparse.Namespace) -> None:
    import numpy as np

    from mtrmap.config import to_dict
    from mtrmap.fsutil import save_npz
    from mtrmap.sensing.scan import ScanConfig, scan_terrain
    from mtrmap.sensing.trajectory import check_on_terrain, random_trajectory

    check_output_file(args.out, "--out")
    if args.trajectory and args.poses is not None:
        raise MtrmapError("give either --trajectory CSV or --poses N, not both")
    robot_file = robot_alone_from_args(args)
    # --sensor's model (or the robot's own), mounted where the robot file says
    from mtrmap.sensing.lidar import robot_lidar

    lidar, robot = robot_lidar(robot_file, args.sensor), robot_file.robot
    cfg = ScanConfig(fusion=args.fusion)
    terrain = load_map_from_args(args.terrain, args)
    if args.trajectory:
        from mtrmap.sim.drive import read_path_csv

        poses = read_path_csv(args.trajectory)
        check_on_terrain(terrain, poses)
    else:
        rng = np.random.default_rng(args.seed)
        poses = random_trajectory(terrain, args.poses or 5, rng)
    smap = scan_terrain(terrain, poses, lidar, cfg, np.random.default_rng(args.seed + 1), robot)
    meta = {"terrain": str(args.terrain), "seed": args.seed, "lidar": to_dict(lidar),
            "robot": to_dict(robot)}  # fmt: skip
    meta["scan"] = to_dict(cfg)
    save_npz(args.out, {**smap.arrays(), "config_json": np.array(json.dumps(meta))})
    print(
        f"{len(poses)} scans with {lidar.name} -> {args.out}: {smap.known_fraction:.1%} of "
        f"{terrain.shape[0]} x {terrain.shape[1]} cells known"
    )


def add_parsers(sub) -> None:
    p = sub.add_parser(
        "scan",
        help="the elevation map a robot's lidar makes of a terrain (MuJoCo ray casting)",
        description="Drives the robot along a trajectory on TERRAIN, casts one lidar turn per "
        "pose on the terrain's MuJoCo height field, and fuses the returns into an elevation "
        "map on the terrain's grid: heights (NaN where no return), variance and hits layers. "
        "No holes are filled. Show it with  mtrmap plot MAP.npz.",
    )
    p.add_argument("terrain", help="elevation map of the terrain (any format mtrmap reads)")
    p.add_argument("--out", required=True, help="output .npz (heights, variance, hits, poses)")
    p.add_argument("--trajectory", help="CSV of poses with columns x, y, yaw_deg (map frame)")
    p.add_argument("--poses", type=COUNT, help="a random trajectory of N poses (default 5)")
    p.add_argument("--seed", type=NATURAL, default=0, help="trajectory and noise seed (0)")
    p.add_argument(
        "--sensor",
        help="lidar preset (vlp16 (default), os1-32) or a YAML/JSON of SpinningLidar fields",
    )
    p.add_argument(
        "--fusion", choices=("mean", "max"), default="mean", help="per-cell height (mean)"
    )
    add_map_reading_args(p)
    add_robot_args(p, check_model=False)  # the body the lidar rides on, tilting with the ground
    p.set_defaults(func=cmd_scan)
