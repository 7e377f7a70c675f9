"""Helpers shared by the command modules: reading maps, training options, configs."""

from __future__ import annotations

import argparse
from pathlib import Path

from mtrmap.errors import MtrmapError

__all__ = ["MtrmapError"]


def add_map_reading_args(p: argparse.ArgumentParser) -> None:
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


def add_fill_holes_arg(p: argparse.ArgumentParser) -> None:
    """``--fill-holes CELLS``, the same for every command that maps (map, evaluate)."""
    p.add_argument(
        "--fill-holes",
        dest="fill_holes",
        type=int,
        default=0,
        metavar="CELLS",
        help="fill unknown regions of up to CELLS cells with their nearest known heights "
        "before inference (default 0: none)",
    )


def add_training_args(p: argparse.ArgumentParser, config_name: str) -> None:
    """Options shared by train-teacher and distill (they override the preset)."""
    p.add_argument("--data", required=True, help="dataset folder")
    p.add_argument("--preset", default="release", help="tiny, release (default) or paper")
    p.add_argument("--config", help=f"YAML/JSON overriding {config_name} fields")
    p.add_argument("--epochs", type=int)
    p.add_argument("--batch-size", dest="batch_size", type=int)
    p.add_argument("--lr", type=float)
    p.add_argument("--seed", type=int)
    p.add_argument("--precision", choices=("fp32", "bf16"))
    p.add_argument("--threads", type=int, help="torch CPU threads")
    p.add_argument("--device", default="cpu", help="cpu (default), cuda, cuda:1, ...")


def load_map_from_args(path: str, args: argparse.Namespace):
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
    if not args.resample:
        return emap
    scale = emap.resolution / args.resample
    cells = emap.shape[0] * emap.shape[1] * scale * scale
    if cells > 50e6:
        raise MtrmapError(
            f"resampling {emap.describe()} to {args.resample:g} m would make {cells / 1e6:.0f} M "
            "cells; crop the map to the area the robot drives in first"
        )
    return emap.resample(args.resample)


def stage_config(cls, section: str, args: argparse.Namespace):
    """A stage config: defaults <- preset <- --config file <- command-line options."""
    from mtrmap.config import from_dict, merge_dicts, to_dict
    from mtrmap.presets import stage

    values = merge_dicts(to_dict(cls()), stage(args.preset, section))
    if args.config:
        import yaml

        values = merge_dicts(values, yaml.safe_load(Path(args.config).read_text()) or {})
    train = values["train"]
    for name in ("epochs", "batch_size", "lr", "seed", "precision", "threads"):
        if getattr(args, name, None) is not None:
            train[name] = getattr(args, name)
    if getattr(args, "max_samples", None) is not None:
        values["max_train_samples"] = args.max_samples
    return from_dict(cls, values, where=f"{section} config")


def resolve_model(name: str | None) -> Path:
    if name in (None, "default"):
        from mtrmap.pretrained import pretrained_student

        return pretrained_student()
    return Path(name)
