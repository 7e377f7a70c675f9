"""Commands on maps: demo, map, export, plot."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from mtrmap.cli.common import (
    NATURAL,
    NON_NEGATIVE,
    SHARE,
    MtrmapError,
    add_fill_holes_arg,
    add_map_reading_args,
    add_robot_args,
    check_output_file,
    check_output_folder,
    load_map_from_args,
    resample_from_args,
    resolve_model,
    robot_from_args,
)


def cmd_demo(args: argparse.Namespace) -> None:
    from mtrmap.workflows.demo import run_demo

    model = None if args.model in (None, "default") else Path(args.model)
    check_output_folder(args.out, "--out")
    run_demo(Path(args.out), args.input, lambda p: load_map_from_args(p, args), model)


def cmd_map(args: argparse.Namespace) -> None:
    import time

    from mtrmap.mapping.mtrmapper import check_memory, save_mtrmap

    if _is_bag_run(args):
        return cmd_map_bag(args)
    check_output_file(args.out, "--out")
    check_output_file(args.png, "--png")
    emap = load_map_from_args(args.elevation, args)
    check_memory(emap.shape)  # before the model is loaded (and, with auto, timed)
    mapper = _load_mapper(args)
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


def _load_mapper(args: argparse.Namespace):
    from mtrmap.mapping.mtrmapper import MTrMapper

    model = resolve_model(args.model)
    robot_from_args(args, model)  # refuses a model for another robot
    backend = "onnx" if args.providers and args.backend == "auto" else args.backend
    return MTrMapper.from_checkpoint(
        model,
        args.device,
        backend,
        args.threads,
        args.precision,
        providers=args.providers,
        observed_threshold=args.observed_threshold,
        unseen_penalty=args.unseen_penalty,
    )


def _is_bag_run(args: argparse.Namespace) -> bool:
    """A bag in and a bag (not an .npz) out: map every GridMap message."""
    from mtrmap.io import detect_format

    path = Path(args.elevation)
    if Path(args.out).suffix.lower() == ".npz" or not path.exists():
        return False
    return detect_format(path) in ("ros1", "ros2")


def cmd_map_bag(args: argparse.Namespace) -> None:
    """``mtrmap map RUN.bag --out OUT_BAG``: every GridMap message, into a bag of the same kind."""
    import sys

    from tqdm import tqdm

    from mtrmap.io.gridmap_stream import check_output_bag, map_gridmap_bag
    from mtrmap.io.npz import check_resolution

    _refuse_single_map_options(args)
    src, out = Path(args.elevation), Path(args.out)
    check_output_bag(src, out)
    check_output_file(out, "--out")
    mapper = _load_mapper(args)

    def to_mtrmap(emap):
        if args.resolution is not None:
            check_resolution(src, emap.resolution, args.resolution)
        emap = resample_from_args(emap, args)
        return mapper.map(emap, fill_holes_cells=args.fill_holes).mtrmap

    summary = map_gridmap_bag(
        src,
        out,
        to_mtrmap,
        layer=args.layer or "elevation",
        topic=args.topic,
        progress=lambda items, total: tqdm(items, total=total, desc="mapping", unit="msg"),
    )
    ms = np.asarray(summary.mapping_s) * 1000
    print(
        f"{summary.written} GridMap message(s) mapped: {ms.mean():.0f} ms mean, "
        f"{np.median(ms):.0f} ms median per message ({1000 / ms.mean():.2f} messages/s) "
        f"-> {out}"
    )
    if summary.interrupted:
        print(
            f"interrupted after {summary.written} of {summary.total} messages: {out} is a valid "
            f"bag of {summary.written}",
            file=sys.stderr,
        )
        raise KeyboardInterrupt


def _refuse_single_map_options(args: argparse.Namespace) -> None:
    for given, option, why in (
        (args.png, "--png", "draws one map"),
        (args.index, "--index", "picks one message"),
        (args.height_range, "--height-range", "applies to PNG files"),
        (args.height_scale, "--height-scale", "applies to arrays of numbers"),
    ):
        if given:
            raise MtrmapError(
                f"{option} {why}; with a bag --out every GridMap message is mapped into a bag: "
                f"drop {option}, or write one message's MTrMap with --out OUT.npz"
            )


def cmd_export(args: argparse.Namespace) -> None:
    from mtrmap.mapping.export import ONNX_NAME, export_onnx

    model = resolve_model(args.model)
    # The shipped model lives in the installed package, which is no place to write to.
    out = args.out or (ONNX_NAME if args.model in (None, "default") else model / ONNX_NAME)
    check_output_file(out, "--out")
    path, diff = export_onnx(model, Path(out))
    print(f"ONNX model -> {path} (max |ONNX - PyTorch| logit on a random map: {diff:.2e})")


def cmd_plot(args: argparse.Namespace) -> None:
    from mtrmap.io import is_mtrmap_file, load_mtrmap
    from mtrmap.viz import plot_elevation, plot_mtrmap, save_figure

    out = Path(args.output or Path(args.file).with_suffix(".png").name)
    check_output_file(out, "--output")
    if is_mtrmap_file(args.file):
        fig = plot_mtrmap(load_mtrmap(args.file), title=Path(args.file).name)
    else:
        emap = load_map_from_args(args.file, args)
        fig = plot_elevation(emap, title=f"{Path(args.file).name}: {emap.describe()}")
    save_figure(fig, out)
    print(f"wrote {out}")


def add_parsers(sub) -> None:
    """Register this module's commands."""
    p = sub.add_parser(
        "demo",
        help="map the showcase scene (or --input FILE) with the shipped model and plot it",
        description="Builds a scene with a steep slope, a narrow path, a large step and rough "
        "ground (or reads --input), generates its MTrMap with the shipped model (or --model), "
        "and writes the elevation and 8-direction figures, the MTrMap and a per-feature summary "
        "of traversable headings to --out.",
    )
    p.add_argument("--out", default="mtrmap_demo", help="output folder (default mtrmap_demo)")
    p.add_argument("--input", help="use this elevation map file instead of the showcase scene")
    p.add_argument("--model", default="default", help="student checkpoint, or default (shipped)")
    add_map_reading_args(p)
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser(
        "map",
        help="generate an MTrMap (8 directional maps) from an elevation map or a bag of them",
        description="Reads any format load_elevation reads and writes OUT.npz with "
        "trav (8, H, W) = P(traversable) per heading k*45 deg (NaN where unknown), "
        "resolution, origin, headings_rad, model_id and the filled-cells layer. "
        "Bag mode: with a ROS 1 .bag or ROS 2 bag folder in and a bag path out (not .npz), "
        "maps EVERY GridMap message of the topic (--topic, or the only one) in order and "
        "writes a bag of the same kind (ROS 1 .bag; ROS 2 folder, same sqlite3/mcap storage): "
        "per message the same header, info, bag timestamp and layers, plus trav_k0..trav_k7 "
        "and observed (least observed share of the footprint over the headings, or 1 where "
        "known). --layer, --resample, --fill-holes and --backend apply per message. The bag "
        "is written beside OUT and renamed onto it when complete: Ctrl-C leaves a valid bag "
        "of the messages mapped so far, a bad message leaves nothing. OUT must not exist.",
    )
    p.add_argument("elevation", help="elevation map file, or a bag (see bag mode)")
    p.add_argument(
        "--out", required=True, help="MTrMap .npz to write, or a bag (.bag / ROS 2 folder)"
    )
    p.add_argument("--model", default="default", help="student checkpoint, or default (shipped)")
    p.add_argument("--png", help="also draw the 8-direction figure here")
    add_mapper_args(p)
    add_map_reading_args(p)
    p.set_defaults(func=cmd_map)

    p = sub.add_parser(
        "export",
        help="export the student to ONNX (dynamic height and width)",
        description="Reads a student checkpoint (--model) and writes an ONNX model of it "
        "with dynamic height and width, checked against PyTorch on a test map and stamped "
        "with the weights' hash (--out). The shipped model already carries one.",
    )
    p.add_argument("--model", default="default", help="student checkpoint, or default")
    p.add_argument(
        "--out",
        help="ONNX file (default: CKPT/student.onnx; for the shipped model ./student.onnx)",
    )
    p.set_defaults(func=cmd_export)

    p = sub.add_parser(
        "plot",
        help="plot an elevation map or an MTrMap",
        description="Draws a hillshaded elevation view, or the 8-direction figure "
        "for an MTrMap .npz. Reads every format load_elevation reads.",
    )
    p.add_argument("file", help="elevation map or MTrMap file")
    p.add_argument("-o", "--output", help="figure path (.png, .pdf, .svg); default FILE.png here")
    add_map_reading_args(p)
    p.set_defaults(func=cmd_plot)


def add_mapper_args(p: argparse.ArgumentParser) -> None:
    """How the student runs (backend, precision, unknown policy, robot): the same options for
    every command that maps live or from files (map, ros2 mapper)."""
    p.add_argument(
        "--backend",
        choices=("auto", "torch", "onnx"),
        default="auto",
        help="auto (default): the fastest backend that agrees with PyTorch fp32 on this machine "
        "(measured once, cached; ONNX Runtime where PyTorch is not installed); torch (pip "
        "install 'mtrmap[train]'); onnx",
    )
    p.add_argument(
        "--providers",
        type=lambda text: tuple(p.strip() for p in text.split(",") if p.strip()),
        help="onnx backend: ONNX Runtime execution providers in order of preference, e.g. "
        "TensorrtExecutionProvider,CUDAExecutionProvider,CPUExecutionProvider (default CPU)",
    )
    p.add_argument(
        "--precision",
        choices=("auto", "fp32", "bf16"),
        default="auto",
        help="torch backend: bf16 convolutions; auto (default) uses them where the CPU or GPU "
        "runs bf16 natively (AMX / AVX-512 BF16, CUDA)",
    )
    add_fill_holes_arg(p)
    p.add_argument(
        "--observed-threshold",
        type=SHARE,
        default=0.5,
        metavar="SHARE",
        help="students that read the unknown mask (the shipped one): a cell and heading gets a "
        "value when at least this share of the robot's footprint there was observed (0.5)",
    )
    p.add_argument(
        "--unseen-penalty",
        type=NON_NEGATIVE,
        default=None,
        metavar="LOGITS",
        help="students that read the unknown mask: logits taken off P(traversable) per unseen "
        "share of the footprint, so that partly seen cells are conservative (default: the "
        "value the checkpoint carries, fitted on validation lidar maps; 0 turns it off)",
    )
    p.add_argument(
        "--threads", type=NATURAL, default=0, help="CPU threads (0 = the process's default)"
    )
    p.add_argument("--device", default="cpu", help="torch backend: cpu (default), cuda, ...")
    add_robot_args(p)
