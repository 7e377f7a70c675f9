"""The ``mtrmap`` command line: thin wrappers that parse arguments into configs and call the
library. Every command prints one line and exits 2 on bad input (:class:`MtrmapError`), and
on a failure of the file system or memory (OSError, MemoryError) that slipped past the checks
made before work starts.

Each command imports the library inside its function: that keeps ``mtrmap --help`` and argument
errors instant (about 0.3 s) instead of paying torch, MuJoCo and matplotlib (several seconds)
up front. These lazy imports are for start-up time only; nothing in the
library imports the CLI."""

from __future__ import annotations

import argparse
import sys
import warnings

from mtrmap.cli import data, learn, maps, planning, robots, ros2, sensing
from mtrmap.errors import EXTRAS, MtrmapError, missing_extra


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mtrmap",
        description="Multi-directional traversability maps for ground robots, learned from "
        "physics simulation. Each command explains itself with --help.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    for module in (maps, planning, sensing, data, learn, robots, ros2):
        module.add_parsers(sub)
    return parser


# The install layer (pyproject extra) each command needs beyond the runtime; see the README.
COMMAND_LAYERS = {
    "simulate": "sim",
    "info": "sim",
    "drive": "sim",
    "navigate": "sim",
    "behaviour": "train",
    "scan": "sim",
    "train-teacher": "train",
    "distill": "train",
    "evaluate": "train",
    "encoding-stats": "train",
    "bench": "train",
    "pipeline": "train",
    "ship": "train",
    "export": "train",
}


def require_layer(command: str) -> None:
    """Refuse a command whose install layer is missing, naming the extra, before any work."""
    import importlib.util

    layer = COMMAND_LAYERS.get(command)
    for package, extra in EXTRAS.items():
        if layer and (extra == layer or (layer == "train" and extra == "sim")):
            if importlib.util.find_spec(package) is None:
                raise MtrmapError(
                    f"this command needs the '{layer}' layer ({package} is missing): install "
                    f"it with  pip install 'mtrmap[{layer}]'  (in a clone of mtrmap: "
                    f"pip install '.[{layer}]')"
                )


def main(argv: list[str] | None = None) -> int:
    from mtrmap.ros2.node import split_ros_args

    parser = build_parser()
    argv, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(argv)
    args.ros_args = ros_args
    warnings.formatwarning = _warning_line(args.command)
    try:
        require_layer(args.command)
        if getattr(args, "device", None):
            from mtrmap.hardware import check_device

            check_device(args.device)
        args.func(args)
    except MtrmapError as err:
        print(f"mtrmap {args.command}: error: {err}", file=sys.stderr)
        return getattr(err, "exit_code", 2)  # 2: bad input; 3: mtrmap plan found no path
    except ModuleNotFoundError as err:  # a layer this install lacks (commands import lazily)
        top = (err.name or "").split(".")[0]
        if top not in EXTRAS:
            raise  # not an optional package: a bug, keep the traceback
        print(f"mtrmap {args.command}: error: {missing_extra(top)}", file=sys.stderr)
        return 2
    except OSError as err:  # the file system or the machine, not mtrmap: disk full, permissions
        where = f" {err.filename}" if err.filename else ""
        print(f"mtrmap {args.command}: error:{where} {err.strerror or err}", file=sys.stderr)
        return 2
    except MemoryError:
        print(
            f"mtrmap {args.command}: error: out of memory; use a smaller input or free memory",
            file=sys.stderr,
        )
        return 2
    except KeyboardInterrupt:
        print(f"mtrmap {args.command}: interrupted; finished outputs are kept", file=sys.stderr)
        return 130
    return 0


def _warning_line(command: str):
    """Warnings as one line a user reads, not a source line: ``mtrmap CMD: warning: ...``."""

    def line(message, category, filename, lineno, line=None) -> str:
        return f"mtrmap {command}: warning: {message}\n"

    return line


if __name__ == "__main__":
    sys.exit(main())
