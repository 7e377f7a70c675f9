"""``mtrmap ros2 ...``: the closed loop's parts as ROS 2 nodes (docs/guide/ros2.md)."""

from __future__ import annotations

import argparse

from mtrmap.cli.common import NON_NEGATIVE, POSITIVE


def add_parsers(sub) -> None:
    """Register ``mtrmap ros2`` and its node commands."""
    from mtrmap.cli.maps import add_mapper_args
    from mtrmap.ros2.node import add_qos_args

    top = sub.add_parser(
        "ros2",
        help="run mtrmap's loop as ROS 2 nodes (mapper, elevation, planner, follower, sim)",
        description="The parts of mtrmap navigate as ROS 2 nodes on stock rclpy (pip install "
        "'mtrmap[ros2]', or a sourced ROS 2 installation). Every node takes --ros-args "
        "(-r from:=to, -p name:=value, --log-level) and honours ROS_DOMAIN_ID and "
        "ROS_AUTOMATIC_DISCOVERY_RANGE. Guide: docs/guide/ros2.md.",
    )
    nodes = top.add_subparsers(dest="node", required=True)

    p = nodes.add_parser(
        "build-msgs",
        help="generate grid_map_msgs and tf2_msgs into this environment (no ROS install)",
        description="PyPI has no wheels for grid_map_msgs and tf2_msgs. This generates both "
        "from their .msg definitions with the stock rosidl generators of the ros2 extra and "
        "the machine's cmake and C compiler (~20 s), and installs them into --prefix (default: "
        "this Python environment, beside the ROS wheels). A sourced ROS 2 with "
        "ros-$ROS_DISTRO-grid-map-msgs does not need it.",
    )
    p.add_argument("--prefix", help="install prefix (default: sys.prefix)")
    p.add_argument("--force", action="store_true", help="rebuild packages already importable")
    p.set_defaults(func=cmd_build_msgs)

    p = nodes.add_parser(
        "mapper",
        help="GridMap elevation in, MTrMap GridMap (trav_k0..trav_k7, observed) out",
        description="Subscribes to grid_map_msgs/GridMap on --input and publishes, per "
        "message, a GridMap with the input's header and info and the layers trav_k0..trav_k7 "
        "(P traversable toward heading k*45 deg, NaN unknown) and observed: the layers "
        "mtrmap map writes into a bag, by the same code. The newest message wins: a slow map "
        "never builds a queue. Node name mtrmap_mapper.",
    )
    p.add_argument("--input", default="/elevation_map", help="elevation GridMap topic")
    p.add_argument("--output", default="/mtrmap", help="MTrMap GridMap topic")
    p.add_argument("--layer", default="elevation", help="the input's elevation layer")
    p.add_argument(
        "--resample",
        type=POSITIVE,
        metavar="M",
        help="resample inputs to this cell size (default: refuse other cell sizes than the "
        "model's, in the log)",
    )
    p.add_argument(
        "--tolerance",
        type=NON_NEGATIVE,
        default=0.0,
        metavar="M",
        help="rolling mapper: heights that moved by at most this count as unchanged (default "
        "0: every output equals the full map's)",
    )
    p.add_argument("--model", default="default", help="student checkpoint, or default (shipped)")
    add_mapper_args(p)
    add_qos_args(p)
    p.set_defaults(func=cmd_mapper)


def cmd_build_msgs(args: argparse.Namespace) -> None:
    from mtrmap.ros2 import interfaces

    names = list(interfaces.PACKAGES) if args.force else interfaces.missing()
    if not names:
        print("grid_map_msgs and tf2_msgs are already importable; nothing to build (--force)")
        return
    built = interfaces.build(args.prefix, names)
    print(f"built {', '.join(built)}")


def cmd_mapper(args: argparse.Namespace) -> None:
    from mtrmap.cli.maps import _load_mapper
    from mtrmap.ros2 import node as ros_node
    from mtrmap.ros2.mapper import NODE_NAME, MapperNode, MapperOptions

    def build(node):
        ros_node.declare_options(
            node, args, ["input", "output", "layer", "resample", "tolerance", "model"]
        )
        mapper = _load_mapper(args)
        opts = MapperOptions(
            args.input, args.output, args.layer, args.resample, args.tolerance, args.fill_holes
        )
        return MapperNode(node, mapper, opts, ros_node.qos(args))

    ros_node.run(NODE_NAME, args.ros_args, build)
