"""The ``mtrmap`` command line: thin wrappers that parse arguments into configs and call the
library. Every command prints one line and exits 2 on bad input (:class:`MtrmapError`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from mtrmap.errors import MtrmapError


def _add_map_reading_args(p: argparse.ArgumentParser) -> None:
    """Options for formats that do not store everything (see mtrmap.io.load_elevation)."""
    g = p.add_argument_group("reading elevation maps")
    g.add_argument("--resolution", type=float, help="cell size in metres (PNG, .npy)")
    g.add_argument(
        "--height-range",
        type=float,
        nargs=2,
        metavar=("LO", "HI"),
        help="metres that PNG pixel 0..max maps to (0 = no data)",
    )
    g.add_argument(
        "--png-layout",
        choices=("image", "grid_map"),
        default="image",
        help="image: north up (default); grid_map: grid_map_cv / elevation_mapping order",
    )
    g.add_argument("--layer", help="grid_map layer (default elevation), npz key or R object")
    g.add_argument("--topic", help="GridMap topic of a bag with several")
    g.add_argument(
        "--index", type=int, default=0, help="which GridMap message of a bag (default 0)"
    )
    g.add_argument("--resample", type=float, metavar="M", help="resample to this cell size (m)")


def _load_map_from_args(path: str, args: argparse.Namespace):
    from mtrmap.io import load_elevation

    emap = load_elevation(
        path,
        resolution=args.resolution,
        height_range=args.height_range,
        png_layout=args.png_layout,
        layer=args.layer,
        topic=args.topic,
        index=args.index,
    )
    return emap.resample(args.resample) if args.resample else emap


def cmd_demo(args: argparse.Namespace) -> None:
    from mtrmap.demo import run_demo

    run_demo(Path(args.out), args.input, lambda p: _load_map_from_args(p, args))


def cmd_terrain(args: argparse.Namespace) -> None:
    from mtrmap.config import from_dict, load_config, to_dict
    from mtrmap.terrain.batch import write_tiles
    from mtrmap.terrain.tile import TileConfig

    cfg = load_config(TileConfig, args.config) if args.config else TileConfig()
    overrides = {}
    if args.kinds:
        overrides["kinds"] = tuple(k.strip() for k in args.kinds.split(",") if k.strip())
    if args.size_m:
        overrides["size_m"] = args.size_m
    if args.resolution:
        overrides["resolution_m"] = args.resolution
    cfg = from_dict(TileConfig, {**to_dict(cfg), **overrides})
    paths = write_tiles(Path(args.out), cfg, args.count, args.seed, workers=args.workers)
    print(f"{len(paths)} tiles in {args.out} (config: {Path(args.out) / 'terrain_config.json'})")


def cmd_plot(args: argparse.Namespace) -> None:
    from mtrmap.io import is_mtrmap_file, load_mtrmap
    from mtrmap.viz import plot_elevation, plot_mtrmap, save_figure

    out = Path(args.output or Path(args.file).with_suffix(".png").name)
    if is_mtrmap_file(args.file):
        fig = plot_mtrmap(load_mtrmap(args.file), title=Path(args.file).name)
    else:
        emap = _load_map_from_args(args.file, args)
        fig = plot_elevation(emap, title=f"{Path(args.file).name}: {emap.describe()}")
    save_figure(fig, out)
    print(f"wrote {out}")


def _simulate_config(args: argparse.Namespace):
    """The SimulateConfig from --config (a saved plan.json / config file) and the options."""
    import dataclasses
    import json

    from mtrmap.config import from_dict, load_config
    from mtrmap.robot import RobotSpec
    from mtrmap.sim.batch import SimulateConfig

    cfg = SimulateConfig()
    if args.config:
        path = Path(args.config)
        data = json.loads(path.read_text()) if path.suffix == ".json" else None
        if data is not None and "config" in data and "format" in data:  # a dataset's plan.json
            cfg = from_dict(SimulateConfig, data["config"], where=str(path))
        else:
            cfg = load_config(SimulateConfig, path)
    if args.robot:
        cfg = dataclasses.replace(
            cfg, sim=dataclasses.replace(cfg.sim, robot=load_config(RobotSpec, args.robot))
        )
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

    out = simulate_dataset(
        Path(args.terrains),
        Path(args.out),
        cfg,
        workers=args.workers,
        backend=args.backend,
        address=args.address,
    )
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
    emap = _load_map_from_args(args.terrain, args)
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


def _merge(base: dict, override: dict) -> dict:
    out = dict(base)
    for key, value in override.items():
        out[key] = (
            _merge(out[key], value)
            if isinstance(value, dict) and isinstance(out.get(key), dict)
            else value
        )
    return out


def _stage_config(cls, section: str, args: argparse.Namespace):
    """A stage config: defaults <- preset <- --config file <- command-line options."""
    from mtrmap.config import from_dict, to_dict
    from mtrmap.presets import stage

    values = _merge(to_dict(cls()), stage(args.preset, section))
    if args.config:
        import yaml

        values = _merge(values, yaml.safe_load(Path(args.config).read_text()) or {})
    train = values["train"]
    for name in ("epochs", "batch_size", "lr", "seed", "precision", "threads"):
        if getattr(args, name, None) is not None:
            train[name] = getattr(args, name)
    if getattr(args, "max_samples", None) is not None:
        values["max_train_samples"] = args.max_samples
    return from_dict(cls, values, where=f"{section} config")


def cmd_train_teacher(args: argparse.Namespace) -> None:
    from mtrmap.config import save_config
    from mtrmap.train.teacher import TeacherConfig, train_teacher

    cfg = _stage_config(TeacherConfig, "teacher", args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    save_config(cfg, out / "teacher_config.yaml")
    metrics = train_teacher(Path(args.data), out, cfg, device=args.device)
    print(f"best validation: {metrics}; checkpoints in {out}/best and {out}/last")


def cmd_distill(args: argparse.Namespace) -> None:
    from mtrmap.config import save_config
    from mtrmap.train.distill import StudentConfig, distill

    cfg = _stage_config(StudentConfig, "student", args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    save_config(cfg, out / "student_config.yaml")
    metrics = distill(Path(args.data), Path(args.teacher), out, cfg, device=args.device)
    print(f"best validation: {metrics}; checkpoints in {out}/best and {out}/last")


def _resolve_model(name: str | None) -> Path:
    if name in (None, "default"):
        from mtrmap.pretrained import pretrained_student

        return pretrained_student()
    return Path(name)


def cmd_map(args: argparse.Namespace) -> None:
    import time

    from mtrmap.mapping.mtrmapper import MTrMapper, save_mtrmap

    emap = _load_map_from_args(args.elevation, args)
    mapper = MTrMapper.from_checkpoint(
        _resolve_model(args.model), args.device, args.backend, args.threads
    )
    start = time.perf_counter()
    result = mapper.map(emap, fill_holes_cells=args.fill_holes)
    seconds = time.perf_counter() - start
    save_mtrmap(result, Path(args.out))
    known = np.isfinite(result.mtrmap.trav[0]).mean()
    print(
        f"MTrMap of {emap.describe()} in {seconds * 1000:.0f} ms ({known:.0%} of cells known, "
        f"{int(result.filled.sum())} filled) -> {args.out}"
    )
    if args.png:
        from mtrmap.viz import plot_mtrmap, save_figure

        save_figure(plot_mtrmap(result.mtrmap, emap, title=Path(args.elevation).name), args.png)
        print(f"figure -> {args.png}")


def cmd_export(args: argparse.Namespace) -> None:
    from mtrmap.mapping.export import export_onnx

    path, diff = export_onnx(_resolve_model(args.model), Path(args.out) if args.out else None)
    print(f"ONNX model -> {path} (max |ONNX - PyTorch| logit on a random map: {diff:.2e})")


def cmd_bench(args: argparse.Namespace) -> None:
    from mtrmap.bench import format_bench, run_bench

    results = run_bench(
        _resolve_model(args.model),
        teacher=args.teacher,
        json_out=args.json,
        threads=args.threads,
        repeats=args.repeats,
    )
    print(format_bench(results))


def cmd_evaluate(args: argparse.Namespace) -> None:
    from mtrmap.evaluate import evaluate, format_table

    results = evaluate(_resolve_model(args.model), args.data, args.split, args.device, args.json)
    print(format_table(results))
    if args.json:
        print(f"metrics in {args.json}")


def cmd_encoding_stats(args: argparse.Namespace) -> None:
    from mtrmap.data.dataset import Dataset
    from mtrmap.models.encoding import estimate_normalisation

    mu, sigma = estimate_normalisation(Dataset(args.data), limit=args.samples)
    print(
        f"gradient encoding over {args.data} (train split): mu = {mu:.5f} m, sigma = {sigma:.5f} m"
    )
    print(f"use them with: model: {{grad_mu_m: {mu:.5f}, grad_sigma_m: {sigma:.5f}}}")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mtrmap",
        description="Multi-directional traversability maps for ground robots, learned from "
        "physics simulation. Each command explains itself with --help.",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser(
        "demo",
        help="build a showcase scene (or read --input) and plot it",
        description="Builds a scene with a steep slope, a narrow path, a large step "
        "and rough ground, and writes its figures and a summary to --out.",
    )
    p.add_argument("--out", default="mtrmap_demo", help="output folder (default mtrmap_demo)")
    p.add_argument("--input", help="use this elevation map file instead of the showcase scene")
    _add_map_reading_args(p)
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser(
        "terrain",
        help="generate procedural terrain tiles (.npz)",
        description="Writes tile_00000.npz ... into --out, one per tile, with keys "
        "heights, resolution, origin, generator, config, kind_names, kind_map. The "
        "same --seed gives the same bytes; existing tiles of the same config are kept.",
    )
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--count", type=int, default=299, help="number of tiles (paper: 299)")
    p.add_argument("--seed", type=int, default=0, help="root random seed")
    p.add_argument("--kinds", help="comma-separated terrain types (default: all registered)")
    p.add_argument("--size-m", type=float, help="tile side in metres (default 21)")
    p.add_argument("--resolution", type=float, help="cell size in metres (default 0.04)")
    p.add_argument("--config", help="TileConfig JSON/YAML file (command-line options override it)")
    p.add_argument("--workers", type=int, default=0, help="processes (default: all cores)")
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
    p.add_argument("--samples", type=int, help="total samples over all tiles (default 10000)")
    p.add_argument("--seed", type=int, help="root seed (default 0)")
    p.add_argument(
        "--split",
        choices=("train", "val", "test"),
        help="put every tile in this split (default: 70/15/15 by tile)",
    )
    p.add_argument("--workers", type=int, default=0, help="processes (default: all cores)")
    p.add_argument(
        "--backend",
        choices=("local", "ray"),
        default="local",
        help="local processes or Ray tasks (pip install 'mtrmap[cluster]')",
    )
    p.add_argument("--address", help="Ray cluster address (default: start a local one)")
    p.add_argument("--config", help="SimulateConfig JSON/YAML, or a dataset's plan.json")
    p.add_argument("--robot", help="RobotSpec JSON/YAML replacing the Hunter SE defaults")
    p.add_argument("--plot-dir", help="pose mode: write one rollout figure per pose here")
    _add_map_reading_args(p)
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser(
        "info",
        help="summarise a dataset: counts, label balance per terrain type",
        description="Prints samples per split and label, and the label balance per "
        "terrain type and per heading bin of a dataset made by mtrmap simulate.",
    )
    p.add_argument("dataset", help="dataset folder")
    p.add_argument("--verify", action="store_true", help="also check every file's checksum")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser(
        "train-teacher",
        help="train the UniTraT teacher on a dataset",
        description="Trains UniTraT on the uni-directional patches of a dataset "
        "(mtrmap simulate). Resumes from OUT/last after an interruption; keeps the "
        "best validation checkpoint in OUT/best. Runs under torchrun for DDP.",
    )
    p.add_argument("--data", required=True, help="dataset folder")
    p.add_argument("--out", required=True, help="run folder (checkpoints, logs)")
    p.add_argument("--preset", default="release", help="tiny, release (default) or paper")
    p.add_argument("--config", help="YAML/JSON overriding TeacherConfig fields")
    p.add_argument("--epochs", type=int)
    p.add_argument("--batch-size", dest="batch_size", type=int)
    p.add_argument("--lr", type=float)
    p.add_argument("--seed", type=int)
    p.add_argument("--precision", choices=("fp32", "bf16"))
    p.add_argument("--threads", type=int, help="torch CPU threads")
    p.add_argument("--max-samples", dest="max_samples", type=int, help="cap training samples")
    p.add_argument("--device", default="cpu", help="cpu (default), cuda, cuda:1, ...")
    p.set_defaults(func=cmd_train_teacher)

    p = sub.add_parser(
        "distill",
        help="distil the teacher into the MultiTCNN student",
        description="Computes teacher soft labels for the training cells (cached, "
        "resumable) and trains MultiTCNN with a KL loss. Refuses to start without a "
        "trained teacher. Resumes from OUT/last; best validation in OUT/best.",
    )
    p.add_argument("--data", required=True, help="dataset folder")
    p.add_argument("--teacher", required=True, help="teacher checkpoint (e.g. RUN/best)")
    p.add_argument("--out", required=True, help="run folder")
    p.add_argument("--preset", default="release", help="tiny, release (default) or paper")
    p.add_argument("--config", help="YAML/JSON overriding StudentConfig fields")
    p.add_argument("--epochs", type=int)
    p.add_argument("--batch-size", dest="batch_size", type=int)
    p.add_argument("--lr", type=float)
    p.add_argument("--seed", type=int)
    p.add_argument("--precision", choices=("fp32", "bf16"))
    p.add_argument("--threads", type=int)
    p.add_argument("--device", default="cpu")
    p.set_defaults(func=cmd_distill)

    p = sub.add_parser(
        "map",
        help="generate an MTrMap (8 directional maps) from an elevation map",
        description="Reads any format load_elevation reads and writes OUT.npz with "
        "trav (8, H, W) = P(traversable) per heading k*45 deg (NaN where unknown), "
        "resolution, origin, headings_rad, model_id and the filled-cells layer.",
    )
    p.add_argument("elevation", help="elevation map file")
    p.add_argument("--out", required=True, help="MTrMap .npz to write")
    p.add_argument("--model", default="default", help="student checkpoint, or default (shipped)")
    p.add_argument("--png", help="also draw the 8-direction figure here")
    p.add_argument("--backend", choices=("torch", "onnx"), default="torch")
    p.add_argument(
        "--fill-holes",
        dest="fill_holes",
        type=int,
        default=0,
        metavar="CELLS",
        help="fill unknown regions of up to CELLS cells before inference",
    )
    p.add_argument("--threads", type=int, default=0)
    p.add_argument("--device", default="cpu")
    _add_map_reading_args(p)
    p.set_defaults(func=cmd_map)

    p = sub.add_parser("export", help="export the student to ONNX (dynamic height and width)")
    p.add_argument("--model", default="default", help="student checkpoint, or default")
    p.add_argument("--out", help="ONNX file (default: CKPT/student.onnx)")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser(
        "bench",
        help="measure MTrMap generation and patch classification speed",
        description="Frames per second for 10, 15 and 20 m maps (250, 375, 500 cells "
        "at 4 cm) with PyTorch and ONNX Runtime, the sliding-window teacher (timed "
        "on a smaller map, scaled by cell count), patch rates and peak memory.",
    )
    p.add_argument("--model", default="default", help="student checkpoint, or default")
    p.add_argument("--teacher", help="teacher checkpoint (default: the student's shipped teacher)")
    p.add_argument("--json", help="write results here")
    p.add_argument("--threads", type=int, default=0, help="CPU threads (0 = all cores)")
    p.add_argument("--repeats", type=int, default=10)
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser(
        "evaluate",
        help="score a teacher or student, with the geometric baseline",
        description="Prints a table and writes accuracy, balanced accuracy, "
        "precision/recall per class, confusion matrix, accuracy per terrain type and "
        "heading, and patch throughput for the model and the geometric baseline.",
    )
    p.add_argument("--model", required=True, help="checkpoint folder (e.g. RUN/best)")
    p.add_argument("--data", required=True, help="dataset folder")
    p.add_argument("--split", default="test", choices=("train", "val", "test"))
    p.add_argument("--json", help="write the metrics here")
    p.add_argument("--device", default="cpu")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser(
        "encoding-stats",
        help="re-estimate the gradient-encoding normalisation",
        description="Estimates mu and sigma of the 8 neighbour differences over "
        "the training patches of a dataset (the paper uses mu = 0, sigma = 6.41 cm).",
    )
    p.add_argument("--data", required=True, help="dataset folder")
    p.add_argument("--samples", type=int, default=20000, help="patches to use")
    p.set_defaults(func=cmd_encoding_stats)

    p = sub.add_parser(
        "plot",
        help="plot an elevation map or an MTrMap",
        description="Draws a hillshaded elevation view, or the 8-direction figure "
        "for an MTrMap .npz. Reads every format load_elevation reads.",
    )
    p.add_argument("file", help="elevation map or MTrMap file")
    p.add_argument("-o", "--output", help="figure path (.png, .pdf, .svg); default FILE.png here")
    _add_map_reading_args(p)
    p.set_defaults(func=cmd_plot)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        args.func(args)
    except MtrmapError as err:
        print(f"mtrmap {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"mtrmap {args.command}: interrupted; finished outputs are kept", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
