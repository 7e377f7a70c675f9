"""``mtrmap robot``: robot files, imported from a URDF and drawn (issue 31)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from mtrmap.cli.common import check_output_file
from mtrmap.errors import MtrmapError


def cmd_robot(args: argparse.Namespace) -> None:
    from mtrmap.robots import load_robot, save_robot

    if args.action == "import":
        from mtrmap.robots.urdf import import_urdf

        if not args.out:
            raise MtrmapError("mtrmap robot import needs --out robot.yaml (the file to write)")
        check_output_file(Path(args.out), "--out")
        robot = import_urdf(
            args.file, tuple(Path(p) for p in args.package_path), tuple(args.exclude_link),
            args.sensor_link, _xacro_args(args.xacro_arg),
        )  # fmt: skip
        save_robot(robot, args.out)  # written only once the whole import succeeded
        print(f"wrote {args.out} ({robot.robot.name}, {robot.drive}); check it with "
              f"`mtrmap robot show {args.out} --png robot.png`")  # fmt: skip
        _print_figures(robot)
        return
    robot = load_robot(args.file)
    _print_figures(robot)
    if args.png:
        from mtrmap.viz.robot import draw_robot

        check_output_file(Path(args.png), "--png")
        draw_robot(robot.robot, robot.steering, robot.drive, args.png)
        print(f"wrote {args.png}")


def _xacro_args(values: list[str]) -> dict[str, str]:
    """{name: value} of ``--xacro-arg name:=value`` options."""
    out = {}
    for value in values:
        name, sep, text = value.partition(":=")
        if not sep or not name:
            raise MtrmapError(f"--xacro-arg takes NAME:=VALUE (as xacro does), got {value!r}")
        out[name] = text
    return out


def _print_figures(robot) -> None:
    from mtrmap.viz.robot import derived_figures

    figures = derived_figures(robot.robot, robot.steering, robot.drive, 0.04)
    mount = robot.lidar_mount()
    figures["lidar"] = {
        "model": mount.lidar, "mount_m": [mount.x_m, mount.y_m, mount.z_m],
        "tilt_deg": [mount.roll_deg, mount.pitch_deg],
        "from": "the sensors section" if robot.sensors else "none given: on top of the body",
    }  # fmt: skip
    motion = robot.motion_limits()
    figures["motion"] = {
        "speed_mps": motion.speed_mps, "reverse_speed_mps": motion.reverse_speed_mps,
        **({"yaw_rate_deg_s": motion.yaw_rate_deg_s, "turning_radius_m": motion.turning_radius_m}
           if motion.turning_radius_m is not None else {}),
        "planning_radius_m": round(robot.planning_radius_m, 3),
        "from": "the motion section" if robot.motion else "none given: the stated default",
    }  # fmt: skip
    figures["source"] = robot.source  # what was measured, and what defaulted or estimated
    print(json.dumps(figures, indent=1))


def add_parsers(sub) -> None:
    """Register this module's commands."""
    p = sub.add_parser(
        "robot",
        help="import a robot file from a URDF, or show one (figures and a drawing)",
        description="`mtrmap robot import ROBOT.urdf --out robot.yaml [--package-path DIR]` "
        "reads the wheels (continuous joints with a cylinder or STL/OBJ/DAE mesh collision, on "
        "two or three axles), the "
        "steering joints, the chassis collisions and the masses, and writes a robot file: "
        "sizes, masses, wheels and steering, with the Hunter SE's values for what a URDF does "
        "not hold (torque, friction, label limits), named in its source field. "
        "`mtrmap robot show robot.yaml [--png robot.png]` prints the figures derived from a "
        "robot file (footprint, clearance, turning radius, the patch it needs) and draws its "
        "top and side views. The shipped Hunter SE file is src/mtrmap/robots/hunter_se.yaml. "
        "Exit 2 on a URDF without wheels, a wheel of zero size, a mesh not found, a mass <= 0, "
        "or a robot file with an unknown or out-of-range field; nothing is written then.",
    )
    p.add_argument("action", choices=("import", "show"), help="import a URDF, or show a file")
    p.add_argument("file", metavar="FILE", help="the URDF (import) or the robot file (show)")
    p.add_argument("--out", help="import: the robot file to write (.yaml or .json)")
    p.add_argument(
        "--package-path",
        action="append",
        default=[],
        metavar="DIR",
        help="import: a folder holding ROS packages, for package:// mesh URIs and xacro's "
        "$(find pkg) (repeatable)",
    )
    p.add_argument(
        "--exclude-link",
        action="append",
        default=[],
        metavar="LINK",
        help="import: leave this link's collisions, and those of the links below it, out of "
        "the chassis (an arm, a rocker-bogie's links beside the wheels); their masses still "
        "count (repeatable)",
    )
    p.add_argument(
        "--xacro-arg",
        action="append",
        default=[],
        metavar="NAME:=VALUE",
        help="import: an argument of a .urdf.xacro (repeatable); a .xacro file is expanded "
        "with the xacro package, $(find pkg) through --package-path",
    )
    p.add_argument(
        "--sensor-link",
        metavar="LINK",
        help="import: the lidar's link, whose pose is the sensors section's mount (default: "
        "the one link named as a lidar: velodyne, os1, lidar, ...)",
    )
    p.add_argument("--png", help="show: draw the robot's top and side views here")
    p.set_defaults(func=cmd_robot, parser=p)
