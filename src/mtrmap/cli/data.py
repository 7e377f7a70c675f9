"""Commands that make data: terrain, simulate, info."""

from __future__ import annotations

import argparse
from pathlib import Path

from mtrmap.cli.common import (
    COUNT,
    NATURAL,
    POSITIVE,
    MtrmapError,
    add_map_reading_args,
    check_output_file,
    check_output_folder,
    load_map_from_args,
)


def cmd_terrain(args: argparse.Namespace) -> None:
    from mtrmap.config import from_dict, load_config, to_dict
    from mtrmap.terrain.batch import write_tiles
    from mtrmap.terrain.tile import TileConfig

    check_output_folder(args.out, "--out")
    cfg = load_config(TileConfig, args.config) if args.config else TileConfig()
    overrides = {}
    if args.kinds:
        overrides["kinds"] = tuple(k.strip() for k in args.kinds.split(",") if k.strip())
    if args.kind_weights:
        overrides["kind_weights"] = _kind_weights(args.kind_weights)
    if args.size_m is not None:
        overrides["size_m"] = args.size_m
    if args.resolution is not None:
        overrides["resolution_m"] = args.resolution
    cfg = from_dict(TileConfig, {**to_dict(cfg), **overrides})
    paths = write_tiles(Path(args.out), cfg, args.count, args.seed, workers=args.workers)
    print(f"{len(paths)} tiles in {args.out} (config: {Path(args.out) / 'terrain_config.json'})")


def _kind_weights(text: str) -> dict[str, float]:
    """``narrow_path=2,flat=0.5`` -> {"narrow_path": 2.0, "flat": 0.5}."""
    weights = {}
    for item in filter(None, (part.strip() for part in text.split(","))):
        name, sep, value = item.partition("=")
        try:
            weights[name.strip()] = float(value)
        except ValueError:
            sep = ""
        if not sep:
            raise MtrmapError(
                f"--kind-weights expects NAME=NUMBER pairs like narrow_path=2,flat=0.5; "
                f"got {item!r}"
            )
    return weights


def _simulate_config(args: argparse.Namespace):
    """The SimulateConfig from --config (a saved plan.json / config file) and the options."""
    import dataclasses

    from mtrmap.config import from_dict, read_config_file
    from mtrmap.robots import load_robot, simulate_with_robot
    from mtrmap.sim.batch import SimulateConfig

    cfg = SimulateConfig()
    if args.config:
        path = Path(args.config)
        data = read_config_file(path)
        if "config" in data and "format" in data:  # a dataset's plan.json
            cfg = from_dict(SimulateConfig, data["config"], where=str(path))
        else:
            cfg = from_dict(SimulateConfig, data, where=str(path))
    if args.robot:
        robot = load_robot(args.robot)
        robot.require_simulated()
        cfg = simulate_with_robot(cfg, robot)
    plan = cfg.plan
    if args.samples is not None:
        plan = dataclasses.replace(plan, samples=args.samples)
    if args.split:
        plan = dataclasses.replace(plan, force_split=args.split)
    return dataclasses.replace(
        cfg, plan=plan, seed=args.seed if args.seed is not None else cfg.seed
    )


def cmd_simulate(args: argparse.Namespace) -> None:
    cfg = _simulate_config(args)
    if args.poses:
        _simulate_poses(args, cfg)
        return
    if not args.terrains or not args.out:
        raise MtrmapError(
            "give --terrains DIR --out DATASET (or --terrain FILE --poses CSV --out CSV)"
        )
    from mtrmap.sim.batch import simulate_dataset

    check_output_folder(args.out, "--out")
    out = simulate_dataset(
        Path(args.terrains),
        Path(args.out),
        cfg,
        workers=args.workers,
        backend=args.backend,
        address=args.address,
        only_splits=tuple(s.strip() for s in (args.only_splits or "").split(",") if s.strip()),
    )
    if args.robot:  # the dataset keeps its robot's file, steering included, for its models
        from mtrmap.robots import ROBOT_FILE, load_robot, save_robot

        save_robot(load_robot(args.robot), Path(out) / ROBOT_FILE)
    from mtrmap.data import Dataset

    counts = Dataset(out).manifest["counts"]
    for split, c in counts.items():
        print(
            f"{split}: {c['samples']} samples, {c['traversable']} traversable, "
            f"{c['non_traversable']} non-traversable, {c['invalid']} invalid"
        )
    print(f"dataset in {out}")


def _simulate_poses(args: argparse.Namespace, cfg) -> None:
    from mtrmap.sim.poses import read_poses, simulate_poses, write_results

    if not args.terrain or not args.out:
        raise MtrmapError("--poses needs --terrain FILE and --out RESULT.csv")
    check_output_file(args.out, "--out")
    if args.plot_dir:
        check_output_folder(args.plot_dir, "--plot-dir")
    emap = load_map_from_args(args.terrain, args)
    poses = read_poses(Path(args.poses))
    trajectories = [] if args.plot_dir else None
    results = simulate_poses(emap, poses, cfg.sim, cfg.labels, trajectories)
    write_results(Path(args.out), poses, results)
    if args.plot_dir:
        from mtrmap.viz import save_figure
        from mtrmap.viz.rollout import plot_rollout

        for i, (pose, (outcome, label), traj) in enumerate(
            zip(poses, results, trajectories, strict=True)
        ):
            if traj:
                title = f"pose {i}: x={pose[0]:g} y={pose[1]:g} heading={pose[2]:g}°"
                save_figure(
                    plot_rollout(traj, outcome, label, title, cfg.labels),
                    Path(args.plot_dir) / f"rollout_{i:04d}.png",
                )
    n_trav = sum(1 for _, label in results if label == 1)
    n_bad = sum(1 for _, label in results if label == -1)
    print(
        f"{len(poses)} poses: {n_trav} traversable, {len(poses) - n_trav - n_bad} not, "
        f"{n_bad} invalid -> {args.out}"
    )


def cmd_info(args: argparse.Namespace) -> None:
    from mtrmap.data.dataset import Dataset, describe

    ds = Dataset(args.dataset)
    if args.verify:
        ds.verify()
    print(describe(ds))
    if args.verify:
        print("  every file matches its checksum in the manifest")
    if args.resimulate:
        from mtrmap.sim.verify import resimulate_shards

        checks = resimulate_shards(Path(args.dataset), args.resimulate)
        for c in checks:
            verdict = (
                "identical" if c.identical else f"{c.labels_differ} of {c.samples} labels differ"
            )
            print(f"  {c.file}: re-simulated, {verdict}")
        same = sum(c.identical for c in checks)
        print(f"  {same} / {len(checks)} re-simulated shards byte-identical")


def add_parsers(sub) -> None:
    """Register this module's commands."""
    p = sub.add_parser(
        "terrain",
        help="generate procedural terrain tiles (.npz)",
        description="Writes tile_00000.npz ... into --out, one per tile, with keys "
        "heights, resolution, origin, generator, config, kind_names, kind_map. The "
        "same --seed gives the same bytes; existing tiles of the same config are kept.",
    )
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--count", type=COUNT, default=299, help="number of tiles (paper: 299)")
    p.add_argument("--seed", type=NATURAL, default=0, help="root random seed")
    p.add_argument("--kinds", help="comma-separated terrain types (default: all registered)")
    p.add_argument(
        "--kind-weights",
        help="relative frequency of terrain types, e.g. narrow_path=2,flat=0.5 (others weigh 1)",
    )
    p.add_argument("--size-m", type=POSITIVE, help="tile side in metres (default 21)")
    p.add_argument("--resolution", type=POSITIVE, help="cell size in metres (default 0.04)")
    p.add_argument("--config", help="TileConfig JSON/YAML file (command-line options override it)")
    p.add_argument("--workers", type=NATURAL, default=0, help="processes (default: all cores)")
    p.set_defaults(func=cmd_terrain)

    p = sub.add_parser(
        "simulate",
        help="simulate the robot on terrain tiles into a labelled dataset",
        description="Batch mode: --terrains DIR --out DATASET --samples N --seed S simulates "
        "samples in shards (resumable: re-run the same command after an interruption). Pose "
        "mode: --terrain FILE --poses POSES.csv --out RESULT.csv simulates chosen spots "
        "(columns x, y, heading_deg in the map frame).",
    )
    p.add_argument("--terrains", help="folder of terrain tiles (mtrmap terrain) or other maps")
    p.add_argument("--terrain", help="one elevation map (pose mode)")
    p.add_argument("--poses", help="CSV with x, y, heading_deg (pose mode)")
    p.add_argument("--out", help="dataset folder (batch) or RESULT.csv (pose mode)")
    p.add_argument("--samples", type=COUNT, help="total samples over all tiles (default 10000)")
    p.add_argument("--seed", type=NATURAL, help="root seed (default 0)")
    p.add_argument(
        "--split",
        choices=("train", "val", "test"),
        help="put every tile in this split (default: 70/15/15 by tile)",
    )
    p.add_argument(
        "--only-splits",
        metavar="SPLITS",
        help="simulate only these splits, e.g. val,test: the same plan, tiles and samples as "
        "the whole dataset, without paying for the training split (a model's test figures); "
        "rerun without the option to add the rest",
    )
    p.add_argument("--workers", type=NATURAL, default=0, help="processes (default: all cores)")
    p.add_argument(
        "--backend",
        choices=("local", "ray"),
        default="local",
        help="local processes or Ray tasks (pip install 'mtrmap[cluster]')",
    )
    p.add_argument("--address", help="Ray cluster address (default: start a local one)")
    p.add_argument("--config", help="SimulateConfig JSON/YAML, or a dataset's plan.json")
    p.add_argument(
        "--robot",
        help="the robot file to simulate (mtrmap robot import; default: the Hunter SE's); "
        "its size scales the label rules' lateral and displacement limits, and the dataset "
        "keeps the file as robot.yaml for the models trained on it",
    )
    p.add_argument("--plot-dir", help="pose mode: write one rollout figure per pose here")
    add_map_reading_args(p)
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser(
        "info",
        help="summarise a dataset: counts, label balance per terrain type",
        description="Prints samples per split and label, the label balance per terrain type "
        "and per heading bin of a dataset made by mtrmap simulate, and the 8-direction pattern "
        "(traversable at none, all, one axis k / k + 4, other) of the cells sampled at all 8 "
        "headings (val / test), per terrain type.",
    )
    p.add_argument("dataset", help="dataset folder")
    p.add_argument("--verify", action="store_true", help="also check every file's checksum")
    p.add_argument(
        "--resimulate",
        type=NATURAL,
        default=0,
        metavar="N",
        help="also re-simulate N shards from scratch and compare them with the dataset's "
        "(byte-identical under the dataset's MuJoCo release; otherwise the differing labels)",
    )
    p.set_defaults(func=cmd_info)
