"""The ``mtrmap`` command line: thin wrappers that parse arguments into configs and call the
library. Every command prints one line and exits 2 on bad input (:class:`MtrmapError`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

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
