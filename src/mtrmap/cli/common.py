"""Helpers shared by the command modules: reading maps, training options, configs."""

from __future__ import annotations

import argparse
import math
import os
import tempfile
from collections.abc import Callable
from pathlib import Path

from mtrmap.errors import MtrmapError

__all__ = ["MtrmapError"]


# --- option types: argparse refuses a bad value with exit 2 and "argument --x: ..." ---------


def _number(kind: type, test: Callable[[float], bool], rule: str) -> Callable[[str], float]:
    """An argparse ``type=``: ``kind`` (int or float), finite, passing ``test``."""

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected {rule}, got {text!r} (not {'an integer' if kind is int else 'a number'})"
            ) from None
        if not (math.isfinite(value) and test(value)):
            raise argparse.ArgumentTypeError(f"expected {rule}, got {text!r}")
        return value

    parse.__name__ = rule  # argparse names the type in some messages
    return parse


POSITIVE = _number(float, lambda v: v > 0, "a number > 0")
FINITE = _number(float, lambda v: True, "a finite number")
COUNT = _number(int, lambda v: v >= 1, "an integer >= 1")
NATURAL = _number(int, lambda v: v >= 0, "an integer >= 0")
NON_NEGATIVE = _number(float, lambda v: v >= 0, "a number >= 0")
SHARE = _number(float, lambda v: 0 <= v <= 1, "a share in [0, 1]")
DRIFT_PERCENT = _number(float, lambda v: 0 <= v <= 50, "a percentage in [0, 50]")


# --- outputs: checked before any work, so a bad path fails in a second, not after an hour ----


def check_output_file(path: str | Path | None, option: str) -> None:
    """Refuse an output file that cannot be written: its parent is a file, it is a folder, or
    the nearest existing folder above it does not take new files (read-only, /proc, ...).
    Creates nothing that stays: the check writes and removes one empty temporary file."""
    if path is None:
        return
    path = Path(path)
    if path.is_dir():
        raise MtrmapError(f"{option} {path} is a folder; give a file path")
    _check_creatable(path.parent, f"{option} {path}")


def check_output_folder(path: str | Path, option: str) -> None:
    """Refuse an output folder that cannot be made or written (see :func:`check_output_file`);
    creates nothing, so a refused command leaves the file system as it found it."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise MtrmapError(f"{option} {path} is a file, not a folder; choose another --out")
    _check_creatable(path, f"{option} {path}")


def _check_creatable(folder: Path, what: str) -> None:
    """``folder`` exists and takes new files, or can be made inside its nearest existing
    ancestor, which must."""
    existing = folder
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise MtrmapError(f"cannot write {what}: {existing} is a file, not a folder")
    try:
        fd, probe = tempfile.mkstemp(prefix=".mtrmap-write-test-", dir=existing)
    except OSError as err:
        raise MtrmapError(
            f"cannot write {what}: {existing} does not take new files ({err.strerror}); "
            "choose a writable folder"
        ) from None
    os.close(fd)
    os.unlink(probe)


def add_map_reading_args(p: argparse.ArgumentParser) -> None:
    """Options for formats that do not store everything (see mtrmap.io.load_elevation)."""
    g = p.add_argument_group("reading elevation maps")
    g.add_argument("--resolution", type=POSITIVE, help="cell size in metres (PNG, .npy)")
    g.add_argument(
        "--height-range",
        type=FINITE,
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
        "--index", type=NATURAL, default=0, help="which GridMap message of a bag (default 0)"
    )
    g.add_argument("--resample", type=POSITIVE, metavar="M", help="resample to this cell size (m)")
    g.add_argument(
        "--height-scale",
        dest="height_scale",
        type=POSITIVE,
        metavar="M_PER_UNIT",
        help="metres per stored unit of .npz / .npy / GeoTIFF heights, e.g. 0.01 for "
        "centimetres; required for integer heights",
    )


def add_fill_holes_arg(p: argparse.ArgumentParser) -> None:
    """``--fill-holes CELLS``, the same for every command that maps (map, evaluate)."""
    p.add_argument(
        "--fill-holes",
        dest="fill_holes",
        type=NATURAL,
        default=0,
        metavar="CELLS",
        help="fill unknown regions of up to CELLS cells with their nearest known heights "
        "before inference (default 0: none)",
    )


def add_training_args(p: argparse.ArgumentParser, config_name: str) -> None:
    """Options shared by train-teacher and distill (they override the preset)."""
    p.add_argument("--data", required=True, help="dataset folder")
    p.add_argument("--preset", default="release", help="tiny, release (default), robot or paper")
    p.add_argument("--config", help=f"YAML/JSON overriding {config_name} fields")
    p.add_argument("--epochs", type=COUNT, help="epochs (default: the preset's)")
    p.add_argument(
        "--batch-size", dest="batch_size", type=COUNT, help="samples per step (preset's)"
    )
    p.add_argument("--lr", type=POSITIVE, help="peak learning rate of the cosine schedule")
    p.add_argument("--seed", type=NATURAL, help="training seed (default: the preset's)")
    p.add_argument(
        "--precision",
        choices=("fp32", "bf16", "auto"),
        help="training precision; auto: bf16 where the device computes it natively, else fp32",
    )
    p.add_argument("--threads", type=NATURAL, help="torch CPU threads (0 = torch's default)")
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
        height_scale=args.height_scale,
    )
    return resample_from_args(emap, args)


def resample_from_args(emap, args: argparse.Namespace):
    """``emap`` at the ``--resample`` cell size (itself without the option); an error where that
    would make an unreasonably large map."""
    if args.resample is None:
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
    from mtrmap.config import from_dict, merge_dicts, read_config_file, to_dict
    from mtrmap.presets import stage

    values = merge_dicts(to_dict(cls()), stage(args.preset, section))
    if args.config:
        values = merge_dicts(values, read_config_file(args.config))
    train = values["train"]
    for name in ("epochs", "batch_size", "lr", "seed", "precision", "threads"):
        if getattr(args, name, None) is not None:
            train[name] = getattr(args, name)
    if getattr(args, "max_samples", None) is not None:
        values["max_train_samples"] = args.max_samples
    if getattr(args, "unlabelled_ratio", None) is not None:
        values["unlabelled"]["ratio"] = args.unlabelled_ratio
    return from_dict(cls, values, where=f"{section} config")


def resolve_model(name: str | None) -> Path:
    if name in (None, "default"):
        from mtrmap.pretrained import pretrained_student

        return pretrained_student()
    return Path(name)


def add_robot_args(p, check_model: bool = True) -> None:
    """``--robot FILE`` (and, where a model is used, ``--any-robot``)."""
    if not check_model:  # the robot alone: --robot, or the robot a model was made for
        p.add_argument(
            "--robot",
            metavar="FILE",
            help="the robot file (mtrmap robot import; default: the robot of --model)",
        )
        p.add_argument(
            "--model",
            default="default",
            help="without --robot, the robot this student was made for (default: the shipped "
            "model's)",
        )
        return
    p.add_argument(
        "--robot",
        metavar="FILE",
        help="the robot file this is for (mtrmap robot import); refused unless the model was "
        "made for the same robot (default: the model's own robot)",
    )
    p.add_argument(
        "--any-robot",
        action="store_true",
        help="use the model with another robot than its own (--robot): its maps then say "
        "what the model's robot can cross, not yours",
    )


def robot_alone_from_args(args):
    """The :class:`~mtrmap.robots.RobotFile` of a command that uses no model
    (:func:`add_robot_args` with ``check_model=False``): ``--robot``'s, or ``--model``'s own
    robot, as every command that uses one takes it."""
    from mtrmap.models.checkpoint import read_meta
    from mtrmap.robots import load_robot, robot_for_model

    if args.robot:
        return load_robot(args.robot)
    model = resolve_model(args.model)
    return robot_for_model(read_meta(model), str(model), None, False)


def given_robot(args):
    """``--robot``'s :class:`~mtrmap.robots.RobotFile`, or None: for the library entry points
    that check it against their model themselves (``plan_on_map``, ``Navigator``)."""
    from mtrmap.robots import load_robot

    return load_robot(args.robot) if getattr(args, "robot", None) else None


def robot_from_args(args, model: Path):
    """The :class:`~mtrmap.robots.RobotFile` to use with ``model``: ``--robot``'s, checked
    against the model's robot (``--any-robot`` to skip), or the model's own."""
    from mtrmap.models.checkpoint import read_meta
    from mtrmap.robots import load_robot, robot_for_model

    given = load_robot(args.robot) if getattr(args, "robot", None) else None
    return robot_for_model(read_meta(model), str(model), given, getattr(args, "any_robot", False))
