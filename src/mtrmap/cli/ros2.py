"""``mtrmap ros2 ...``: the closed loop's parts as ROS 2 nodes (docs/guide/ros2.md)."""

from __future__ import annotations

import argparse

from mtrmap.cli.common import NON_NEGATIVE, POSITIVE


def add_parsers(sub) -> None:
    """Register ``mtrmap ros2`` and its node commands."""
    from mtrmap.cli.common import add_robot_args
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
    nodes = top.add_subparsers(dest="node", required=True, help="the node to run")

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
        "launch-file",
        help="print the path of mtrmap's ROS 2 launch file (for ros2 launch on a robot)",
        description="Prints the path of mtrmap.launch.py, which starts mtrmap's elevation "
        "(or takes elevation_mapping's map), mapper, planner and follower (or leaves /plan to "
        "Nav2) with ROS 2's launch on a robot that has ROS installed:  ros2 launch "
        '"$(mtrmap ros2 launch-file)" elevation:=external follower:=none. Its arguments: '
        "ros2 launch ... --show-args; the guide: docs/guide/ros2.md.",
    )
    p.set_defaults(func=cmd_launch_file)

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

    p = nodes.add_parser(
        "sim",
        help="the MuJoCo robot as a ROS 2 robot: /cmd_vel in; odometry, cloud, /tf, /clock out",
        description="Places the robot on TERRAIN at --start and steps MuJoCo in real time: "
        "publishes nav_msgs/Odometry (map -> base_link), the lidar's PointCloud2 in its own "
        "frame, /tf, /tf_static (the mount) and /clock; takes geometry_msgs/Twist on --cmd-vel "
        "and brakes when the last command is older than 0.5 s. Node name mtrmap_sim.",
    )
    p.add_argument("terrain", help="elevation map file the robot drives on")
    p.add_argument("--start", required=True, metavar="X,Y,YAW", help="start pose (m, m, deg)")
    p.add_argument("--lidar", metavar="NAME", help="lidar preset or file (default vlp16)")
    p.add_argument("--model", default="default", help="student whose robot to use")
    add_robot_args(p)
    p.add_argument("--cmd-vel", default="/cmd_vel", help="geometry_msgs/Twist topic")
    p.add_argument("--odom", default="/odom", help="nav_msgs/Odometry topic")
    p.add_argument("--points", default="/points", help="sensor_msgs/PointCloud2 topic")
    p.add_argument("--lidar-hz", type=POSITIVE, default=10.0, help="scans per second (10)")
    p.add_argument("--seed", type=int, default=0, help="the lidar's noise")
    add_pose_args(p)
    add_qos_args(p)
    p.set_defaults(func=cmd_sim)

    p = nodes.add_parser(
        "elevation",
        help="PointCloud2 and odometry in, a fused elevation GridMap out",
        description="Fuses each cloud (in the odometry's frame, its child frame, or a sensor "
        "frame /tf_static chains to it) into an elevation map with variance, and publishes the "
        "--window square around the robot as a GridMap (layers elevation, variance) with the "
        "cloud's stamp. The front end for robots without elevation_mapping. Node name "
        "mtrmap_elevation.",
    )
    p.add_argument("--points", default="/points", help="sensor_msgs/PointCloud2 topic")
    p.add_argument("--odom", default="/odom", help="nav_msgs/Odometry topic")
    p.add_argument("--output", default="/elevation_map", help="elevation GridMap topic")
    p.add_argument("--resolution", type=POSITIVE, default=0.04, help="cell size (m, 0.04)")
    p.add_argument("--size", type=POSITIVE, default=60.0, help="side of the fused map (m, 60)")
    p.add_argument("--window", type=POSITIVE, default=20.0, help="side published (m, 20)")
    p.add_argument(
        "--pose-tolerance",
        type=POSITIVE,
        default=0.2,
        metavar="S",
        help="a cloud with no odometry stamped within this of its own stamp is dropped, not "
        "placed with a stale pose (s, 0.2)",
    )
    add_qos_args(p)
    p.set_defaults(func=cmd_elevation)

    p = nodes.add_parser(
        "planner",
        help="direction-aware Hybrid A* on the latest MTrMap: nav_msgs/Path and a status",
        description="Plans every cycle from the pose on --odom to the latest PoseStamped on "
        "--goal on the robot's MTrMap of all windows seen (--map), with navigate's "
        "hysteresis; publishes nav_msgs/Path (empty without a plan) and a std_msgs/String "
        "status (following, replanned, reached, no path: WHY, budget spent, waiting: WHAT). "
        "Node name mtrmap_planner.",
    )
    p.add_argument("--map", default="/mtrmap", help="MTrMap GridMap topic (mapper's output)")
    p.add_argument("--odom", default="/odom", help="nav_msgs/Odometry topic")
    p.add_argument("--goal", default="/goal_pose", help="geometry_msgs/PoseStamped topic")
    p.add_argument("--path", default="/plan", help="nav_msgs/Path topic")
    p.add_argument("--status", default="/mtrmap/status", help="std_msgs/String topic")
    p.add_argument("--elevation", help="elevation GridMap topic: forbids backing up steep slopes")
    p.add_argument("--goal-yaw", action="store_true", help="reach the goal's heading too")
    p.add_argument("--cycle-hz", type=POSITIVE, default=2.0, help="planning cycles a second")
    p.add_argument("--model", default="default", help="student whose robot and penalty to use")
    add_robot_args(p)
    add_qos_args(p)
    p.set_defaults(func=cmd_planner)

    p = nodes.add_parser(
        "follower",
        help="nav_msgs/Path and odometry in, geometry_msgs/Twist out (pure pursuit)",
        description="navigate's follower: pure pursuit (Ackermann within its turning radius; "
        "skid robots also turn on the spot), backward where the path's poses face against its "
        "motion. A zero Twist when the path or pose is older than 0.5 s, the path is empty or "
        "its end is reached. Node name mtrmap_follower.",
    )
    p.add_argument("--path", default="/plan", help="nav_msgs/Path topic")
    p.add_argument("--odom", default="/odom", help="nav_msgs/Odometry topic")
    p.add_argument("--cmd-vel", default="/cmd_vel", help="geometry_msgs/Twist topic")
    p.add_argument("--rate", type=POSITIVE, default=20.0, help="commands a second (20)")
    p.add_argument(
        "--speed", type=POSITIVE, help="cruise speed (m/s; default: the robot file's motion)"
    )
    p.add_argument("--model", default="default", help="student whose robot to use")
    add_robot_args(p)
    add_qos_args(p)
    p.set_defaults(func=cmd_follower)

    p = nodes.add_parser(
        "navigate",
        help="the closed loop over ROS 2: the five nodes as processes on a private domain",
        description="Starts sim, elevation, mapper, planner and follower as separate processes "
        "on a private ROS_DOMAIN_ID (localhost discovery) unless the environment sets one, "
        "sends the goal on /goal_pose, judges the run by mtrmap navigate's rules on the "
        "robot's odometry and the planner's status, and writes RESULT.json with navigate's "
        "keys. --record writes every topic into a ROS 2 bag (MCAP) that mtrmap map BAG and "
        "rosbags read. Ctrl-C or SIGTERM stops every process; the nodes' logs go to "
        "OUT's folder.",
    )
    p.add_argument("terrain", help="elevation map file the robot drives on")
    p.add_argument("--start", required=True, metavar="X,Y,YAW", help="start pose (m, m, deg)")
    p.add_argument("--goal", required=True, metavar="X,Y[,YAW]", help="goal (m, m[, deg])")
    p.add_argument("--out", required=True, metavar="RESULT.json", help="the run's verdict")
    p.add_argument("--record", metavar="BAG", help="record every topic into this ROS 2 bag")
    p.add_argument("--model", default="default", help="student checkpoint (default: shipped)")
    add_robot_args(p)
    p.add_argument("--lidar", metavar="NAME", help="lidar preset or file (default vlp16)")
    p.add_argument(
        "--lidar-hz",
        type=POSITIVE,
        metavar="HZ",
        help="the simulated lidar's scans a second (default 10, a spinning lidar's rate)",
    )
    p.add_argument("--time-limit", type=POSITIVE, help="seconds of simulated time")
    add_pose_args(p)
    p.set_defaults(func=cmd_navigate)


def cmd_navigate(args: argparse.Namespace) -> None:
    import json
    from pathlib import Path

    from mtrmap.cli.common import check_output_file
    from mtrmap.cli.planning import parse_pose
    from mtrmap.fsutil import atomic_write_bytes
    from mtrmap.hardware import machine_summary
    from mtrmap.io import load_elevation
    from mtrmap.navigation.loop import NavigateConfig, check_task
    from mtrmap.ros2 import interfaces
    from mtrmap.ros2.navigate import Run, Task

    interfaces.require()
    start = parse_pose(args.start, "--start", yaw_required=True)
    goal = parse_pose(args.goal, "--goal", yaw_required=False)
    check_output_file(args.out, "--out")
    terrain = load_elevation(args.terrain)
    robot = _robot(args)
    given = {"pose": args.pose, "drift": args.drift / 100}
    cfg = NavigateConfig(**given, **({"time_limit_s": args.time_limit} if args.time_limit else {}))
    check_task(terrain, robot.robot, start, goal, cfg.goal_tolerance_m)
    task = Task(Path(args.terrain).resolve(), start, goal, args.robot, args.model, args.lidar,
                args.lidar_hz, cfg, any_robot=args.any_robot)  # fmt: skip
    out = Path(args.out)
    record = Path(args.record) if args.record else None
    result = Run(task, out.parent / f"{out.stem}_logs", record).run()
    result |= {"terrain": str(args.terrain), "start": args.start.split(","),
               "goal": args.goal.split(","), "transport": "ros2",
               "machine": machine_summary()}  # fmt: skip
    atomic_write_bytes(out, (json.dumps(result, indent=1) + "\n").encode())
    verdict = "success" if result["success"] else "failure"
    print(
        f"{verdict} ({result['reason']}): {result['detail']}; {result['distance_m']:.1f} m in "
        f"{result['time_s']:.1f} s, {result['cycles']} cycles, {result['replans']} plans -> {out}"
    )


def add_pose_args(p) -> None:
    """The sim's pose on /odom: the robot's odometry (with drift) or the simulator's."""
    from mtrmap.cli.common import DRIFT_PERCENT

    p.add_argument(
        "--pose",
        choices=("odometry", "true"),
        default="odometry",
        help="what the sim publishes on --odom (and /tf): the robot's own odometry (default; "
        "wheels and gyro, slip included) or the true pose; the truth is always on "
        "/mtrmap/sim/ground_truth",
    )
    p.add_argument(
        "--drift",
        type=DRIFT_PERCENT,
        default=0.0,
        metavar="PCT",
        help="odometry error beyond slip, %% of the distance driven (default 0)",
    )


def _robot(args: argparse.Namespace):
    """The robot file of --robot, checked against --model's robot (--any-robot to skip), or the
    model's own."""
    from mtrmap.cli.common import resolve_model, robot_from_args

    return robot_from_args(args, resolve_model(args.model))


def cmd_sim(args: argparse.Namespace) -> None:
    from mtrmap.cli.planning import parse_pose
    from mtrmap.io import load_elevation
    from mtrmap.ros2 import node as ros_node
    from mtrmap.ros2.sim import NODE_NAME, SimNode, SimOptions

    x, y, yaw = parse_pose(args.start, "--start", yaw_required=True)
    terrain = load_elevation(args.terrain)
    robot = _robot(args)
    from mtrmap.sensing.lidar import robot_lidar

    lidar = robot_lidar(robot, args.lidar)  # --lidar's model (or the robot's), as it mounts it

    def build(node):
        ros_node.declare_options(node, args, ["cmd_vel", "odom", "points", "lidar_hz"])
        opts = SimOptions(cmd_vel=args.cmd_vel, odom=args.odom, points=args.points,
                          lidar_hz=args.lidar_hz, seed=args.seed, pose=args.pose,
                          drift=args.drift / 100)  # fmt: skip
        return SimNode(node, terrain, robot, lidar, (x, y, yaw), opts, ros_node.qos(args))

    ros_node.run(NODE_NAME, args.ros_args, build)


def cmd_launch_file(args: argparse.Namespace) -> None:
    from mtrmap.ros2.loop import LAUNCH_FILE

    print(LAUNCH_FILE)


def cmd_elevation(args: argparse.Namespace) -> None:
    from mtrmap.ros2 import node as ros_node
    from mtrmap.ros2.elevation import NODE_NAME, ElevationNode, ElevationOptions

    def build(node):
        ros_node.declare_options(
            node, args, ["points", "odom", "output", "resolution", "size", "window",
                         "pose_tolerance"],
        )  # fmt: skip
        opts = ElevationOptions(args.points, args.odom, args.output, args.resolution,
                                args.size, args.window,
                                pose_tolerance_s=args.pose_tolerance)  # fmt: skip
        return ElevationNode(node, opts, ros_node.qos(args))

    ros_node.run(NODE_NAME, args.ros_args, build)


def cmd_planner(args: argparse.Namespace) -> None:
    from mtrmap.cli.common import resolve_model
    from mtrmap.mapping.mtrmapper import checkpoint_unseen_penalty
    from mtrmap.models.checkpoint import read_meta
    from mtrmap.navigation.loop import NavigateConfig
    from mtrmap.ros2 import node as ros_node
    from mtrmap.ros2.planner import NODE_NAME, PlannerNode, PlannerOptions

    robot = _robot(args)
    penalty = checkpoint_unseen_penalty(read_meta(resolve_model(args.model)))

    def build(node):
        ros_node.declare_options(node, args, ["map", "odom", "goal", "path", "status", "cycle_hz"])
        opts = PlannerOptions(args.map, args.odom, args.goal, args.path, args.status,
                              args.elevation, goal_yaw=args.goal_yaw)  # fmt: skip
        cfg = NavigateConfig(cycle_hz=args.cycle_hz)
        return PlannerNode(node, robot, cfg, penalty, opts, ros_node.qos(args))

    ros_node.run(NODE_NAME, args.ros_args, build)


def cmd_follower(args: argparse.Namespace) -> None:
    from mtrmap.ros2 import node as ros_node
    from mtrmap.ros2.follower import NODE_NAME, FollowerNode, FollowerOptions

    robot = _robot(args)
    if args.speed is None:  # the robot file's cruise speed, declared as the parameter's value
        args.speed = robot.motion_limits().speed_mps

    def build(node):
        ros_node.declare_options(node, args, ["path", "odom", "cmd_vel", "rate", "speed"])
        opts = FollowerOptions(args.path, args.odom, args.cmd_vel, args.rate, speed_mps=args.speed)
        return FollowerNode(node, robot, opts, ros_node.qos(args))

    ros_node.run(NODE_NAME, args.ros_args, build)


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
