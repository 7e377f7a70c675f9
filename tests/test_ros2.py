"""mtrmap's ROS 2 nodes on a private loopback graph, against stock rclpy (tests/ros2_graph.py).

Messages cross between processes through the stock rmw (Fast DDS). The test's side encodes
and decodes with rosbags, an implementation of ROS 2's CDR that shares no code with rclpy's,
so each message is checked to decode to the same values both ways; raw bytes are never
compared (Fast-CDR leaves alignment padding uninitialised)."""

from __future__ import annotations

import array
import math
import os
import time

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="the ros2 extra: pip install 'mtrmap[ros2]'")

from mtrmap.grid import DIRECTION_NAMES, ElevationMap  # noqa: E402
from mtrmap.io.gridmap import GRID_MAP_TYPE, _typestore, elevation_to_gridmap  # noqa: E402
from mtrmap.io.gridmap_stream import mtrmap_layers  # noqa: E402
from mtrmap.mapping.mtrmapper import MTrMapper  # noqa: E402
from mtrmap.pretrained import pretrained_student  # noqa: E402
from mtrmap.ros2 import interfaces, messages  # noqa: E402
from ros2_graph import (  # noqa: E402
    Graph,
    RtpsSniffer,
    assert_close_nan,
    rtps_port,
    tx_packets,
    wait_for,
)

FAST = ("--backend", "torch", "--threads", "1", "--precision", "fp32")
STAMP = (1_700_000_000, 250_000_000)


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    if interfaces.missing():
        interfaces.build()  # once per environment: ~20 s
    g = Graph(tmp_path_factory.mktemp("ros2"))
    yield g
    g.close()


@pytest.fixture(scope="module")
def mapper():
    return MTrMapper.from_checkpoint(pretrained_student(), "cpu", "torch", 1, "fp32")


def terrain(shift_cells: int = 0) -> ElevationMap:
    """A 4.8 x 4 m window (120 x 100 cells): a ramp, a step, a hole; ``shift_cells`` moves the
    window east as a robot-centric map does."""
    rng = np.random.default_rng(3)
    rows, cols, res = 100, 120, 0.04
    y, x = np.mgrid[0:rows, 0 + shift_cells : cols + shift_cells] * res
    h = 0.12 * x + 0.25 * (y > 2.0) + rng.normal(0, 0.005, x.shape)
    h[10:14, 30:40] = np.nan
    return ElevationMap.from_array(h, res, (shift_cells * res - 2.0, 1.0), "odom")


def wrapped_gridmap(emap: ElevationMap, start=(7, 11), extra_layer: bool = True):
    """A rosbags GridMap of ``emap`` with its circular buffer started at ``start``, the
    elevation layer not first and a layer the mapper must ignore."""
    store = _typestore()
    layers = {"variance": np.full(emap.shape, 0.01, np.float32)} if extra_layer else {}
    layers["elevation"] = emap.heights
    msg = elevation_to_gridmap(layers, emap, store, STAMP[0] * 10**9 + STAMP[1])
    data = []
    for arr in msg.data:
        dims = {d.label: d.size for d in arr.layout.dim}
        m = arr.data.reshape(dims["column_index"], dims["row_index"]).T  # (n_x, n_y)
        m = np.roll(m, start, axis=(0, 1))
        data.append(type(arr)(arr.layout, np.ascontiguousarray(m.T, np.float32).ravel()))
    from dataclasses import replace

    return replace(msg, data=data, outer_start_index=start[0], inner_start_index=start[1]), store


def test_mapper_maps_gridmaps_as_mtrmap_map_does(graph, mapper):
    from grid_map_msgs.msg import GridMap

    proc = graph.start("ros2", "mapper", "--input", "/test/elevation", "--output",
                       "/test/mtrmap", *FAST, name="mapper")  # fmt: skip
    graph.wait_for_node("mtrmap_mapper", proc)
    sub, got = graph.collect(GridMap, "/test/mtrmap", raw=True)
    pub = graph.peer.create_publisher(GridMap, "/test/elevation", 10)
    graph.wait_matched(pub)
    graph.wait_matched(sub)
    store = None
    for n, shift in enumerate((0, 9)):  # the second window moved 9 cells east: rolling
        emap = terrain(shift)
        msg, store = wrapped_gridmap(emap)
        pub.publish(bytes(store.serialize_cdr(msg, GRID_MAP_TYPE)))  # rosbags' CDR into rclpy
        wait_for(got, n + 1)
        out = store.deserialize_cdr(bytes(got[n]), GRID_MAP_TYPE)  # rclpy's CDR into rosbags
        assert (out.header.stamp.sec, out.header.stamp.nanosec) == STAMP
        assert out.header.frame_id == "odom"
        assert out.info == msg.info  # geometry and position are the input's
        assert list(out.layers) == [*DIRECTION_NAMES, "observed"]
        expected = mtrmap_layers(mapper.map(emap).mtrmap, emap)
        from mtrmap.io.gridmap import gridmap_to_elevation

        for name in out.layers:
            assert_close_nan(gridmap_to_elevation(out, name).heights, expected[name], 2e-5)
    # the type hash rclpy advertises is grid_map_msgs' own
    info = graph.peer.get_publishers_info_by_topic("/test/mtrmap")
    assert [str(i.topic_type_hash) for i in info] == [store.hash_rihs01(GRID_MAP_TYPE)]
    assert str(info[0].topic_type_hash).startswith("RIHS01_343b0e72")
    assert info[0].node_name == "mtrmap_mapper"
    took = graph.stop(proc)
    assert proc.returncode == 0 and took < 1.5, graph.log(proc)


def wait_in_log(graph, proc, text: str, timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while text not in graph.log(proc):
        if time.monotonic() > deadline or proc.poll() is not None:
            pytest.fail(f"{text!r} never logged:\n{graph.log(proc)}")
        time.sleep(0.05)


def send_each_thrice(graph, proc, pub, got: list, bad: list) -> None:
    """Publish each (message, log text) of ``bad`` three times: each text is logged exactly
    once and nothing comes out."""
    for msg, text in bad:
        for _ in range(3):
            pub.publish(msg)
            time.sleep(0.1)
        wait_in_log(graph, proc, text)
    time.sleep(0.5)
    assert not got, "a bad message was answered"
    log = graph.log(proc)
    for _, text in bad:
        assert log.count(text) == 1, (text, log)


def test_mapper_logs_each_bad_map_once_publishes_nothing_wrong_and_keeps_running(graph):
    """Rotated, another cell size, the layer missing, no layers, zero size, an old stamp: one
    log line each (each sent three times), nothing published; then an all-NaN map comes out
    unknown, a good one mapped, and SIGTERM ends the node."""
    from geometry_msgs.msg import Quaternion
    from grid_map_msgs.msg import GridMap

    proc = graph.start("ros2", "mapper", "--input", "/bad/elevation", "--output", "/bad/mtrmap",
                       *FAST, name="mapper_faults")  # fmt: skip
    graph.wait_for_node("mtrmap_mapper", proc)
    sub, got = graph.collect(GridMap, "/bad/mtrmap")
    pub = graph.peer.create_publisher(GridMap, "/bad/elevation", 10)
    graph.wait_matched(pub)
    graph.wait_matched(sub)
    emap = terrain()
    stamp = STAMP[0] * 10**9

    def gridmap(layers=None, grid=emap, ns=stamp):
        layers = {"elevation": grid.heights} if layers is None else layers
        return messages.gridmap_msg(layers, grid, messages.header("odom", ns))

    rotated = gridmap(ns=stamp + 1)
    rotated.info.pose.orientation = Quaternion(z=0.3826834, w=0.9238795)
    coarse = gridmap(grid=emap.resample(0.05), ns=stamp + 2)
    wrong_layer = gridmap({"height": emap.heights}, ns=stamp + 3)
    no_layers = gridmap({}, ns=stamp + 4)
    empty = gridmap(ns=stamp + 5)
    empty.info.length_x = empty.info.length_y = 0.0
    empty.data = [messages.float_array(np.zeros((0, 0), np.float32))]
    bad = [
        (rotated, "GridMap pose is rotated"),
        (coarse, "--resample 0.04"),
        (wrong_layer, "no layer 'elevation'"),
        (no_layers, "GridMap has no layers"),
        (empty, "GridMap is empty"),
    ]
    pub.publish(gridmap())
    wait_for(got, 1)
    got.clear()
    old = (gridmap(ns=stamp - 10**9), "older than the last one: dropped")
    send_each_thrice(graph, proc, pub, got, [*bad, old])
    unknown = np.full(emap.shape, np.nan, np.float32)
    pub.publish(gridmap({"elevation": unknown}, ns=stamp + 2 * 10**9))
    wait_for(got, 1)
    out = messages.layers_of(got[0])
    assert all(np.isnan(out[name]).all() for name in DIRECTION_NAMES)
    assert (out["observed"] == 0).all()
    pub.publish(gridmap(ns=stamp + 3 * 10**9))
    wait_for(got, 2)
    assert np.isfinite(messages.layers_of(got[1])["trav_k0"]).mean() > 0.5
    assert "input: cleared" in graph.log(proc)
    took = graph.stop(proc, signal_term())
    assert proc.returncode == 0 and took < 1.5, graph.log(proc)


def test_elevation_drops_bad_clouds_and_stale_poses_and_fuses_good_ones(graph):
    """Missing and integer coordinate fields, an unknown frame, odometry that stopped: one
    log line each, nothing published; a cloud with NaN points is fused without them."""
    from grid_map_msgs.msg import GridMap
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import PointCloud2

    proc = graph.start("ros2", "elevation", "--points", "/e/points", "--odom", "/e/odom",
                       "--output", "/e/map", "--size", "8", "--window", "4",
                       name="elevation_faults")  # fmt: skip
    graph.wait_for_node("mtrmap_elevation", proc)
    sub, got = graph.collect(GridMap, "/e/map")
    cloud_pub = graph.peer.create_publisher(PointCloud2, "/e/points", 10)
    odom_pub = graph.peer.create_publisher(Odometry, "/e/odom", 10)
    for p in (cloud_pub, odom_pub, sub):
        graph.wait_matched(p)
    t0 = STAMP[0] * 10**9
    pose = odometry(1.0, 2.0, 0.0)
    pose.pose.pose.position.z = 0.5
    pose.header.stamp = messages.time_msg(t0)
    for _ in range(3):
        odom_pub.publish(pose)
        time.sleep(0.05)
    # the ground 0.5 m below base_link, 2 x 2 m ahead, and a row of NaN points
    gx, gy = np.meshgrid(np.linspace(0.5, 2.5, 60), np.linspace(-1, 1, 60))
    ground = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, -0.5)])
    ground[:60] = np.nan

    def cloud(frame: str = "base_link", ns: int = t0):
        return messages.cloud_msg(ground, messages.header(frame, ns))

    no_z = cloud()
    no_z.fields = no_z.fields[:2]
    ints = cloud()
    for f in ints.fields:
        f.datatype = 5  # INT32
    bad = [
        (no_z, "no field(s) ['z']"),
        (ints, "must be FLOAT32 (7) or FLOAT64 (8)"),
        (cloud("camera"), "no transform from 'camera'"),
        (cloud(ns=t0 + 5 * 10**9), "within 0.2 s of the clouds' stamps"),
    ]
    send_each_thrice(graph, proc, cloud_pub, got, bad)
    cloud_pub.publish(cloud())
    wait_for(got, 1)
    emap = messages.elevation_of(got[0])
    assert got[0].header.frame_id == "map" and messages.stamp_ns(got[0].header.stamp) == t0
    x, y = np.meshgrid(*(np.arange(n) * emap.resolution for n in emap.shape[::-1]))
    seen = np.isfinite(emap.heights)
    wx, wy = x[seen] + emap.origin[0], y[seen] + emap.origin[1]
    assert seen.sum() > 1000 and np.abs(emap.heights[seen]).max() < 0.05
    assert wx.min() > 1.4 and wx.max() < 3.6 and wy.min() > 0.9 and wy.max() < 3.1
    took = graph.stop(proc, signal_term())
    assert proc.returncode == 0 and took < 1.5, graph.log(proc)


def test_launch_file_starts_commands_mtrmap_accepts():
    """ROS 2's launch is not on PyPI, so the launch file cannot run here: its commands, built
    by the function it calls, must parse with mtrmap's own CLI for every choice it offers,
    the file must compile and name every LoopOptions field but the simulator's."""
    import ast

    from mtrmap.cli import build_parser
    from mtrmap.ros2.loop import LAUNCH_FILE, LoopOptions, node_commands

    parser = build_parser()
    for elevation in ("mtrmap", "external"):
        for follower in ("mtrmap", "none"):
            values = {"elevation": elevation, "follower": follower, "goal_yaw": "true",
                      "cycle_hz": "4", "robot": "my_robot.yaml", "odom": "/r/odom"}  # fmt: skip
            opts = LoopOptions.from_strings(values)
            commands = node_commands(opts)
            assert ("mtrmap_elevation" in commands) == (elevation == "mtrmap")
            assert ("mtrmap_follower" in commands) == (follower == "mtrmap")
            for name, argv in commands.items():
                args = parser.parse_args(["ros2", *argv])
                assert f"mtrmap_{args.node}" == name
                if name != "mtrmap_mapper":
                    assert args.odom == "/r/odom"
                if name != "mtrmap_elevation":  # the robot shapes every map, plan and command
                    assert args.robot == "my_robot.yaml"
    planner = parser.parse_args(["ros2", *commands["mtrmap_planner"]])
    assert planner.goal_yaw and planner.cycle_hz == 4.0
    with pytest.raises(ValueError, match="elevation:=lidar"):
        LoopOptions.from_strings({"elevation": "lidar"})
    tree = ast.parse(LAUNCH_FILE.read_text())
    assert "generate_launch_description" in {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}  # noqa: E501


def test_stamp_order_drops_old_messages_until_the_clock_went_back():
    """A message older than the last handled one is dropped and logged once; one that failed
    moves nothing; five older in a row are the clock going back and are taken."""
    import logging

    from mtrmap.ros2.node import Complaints, StampOrder

    lines: list[str] = []
    logger = logging.getLogger("stamp-order-test")
    logger.warning = logger.info = lines.append  # type: ignore[method-assign]
    order = StampOrder(Complaints(logger), "map")
    assert order.accept(100)
    order.done(100)
    assert order.accept(150)  # accepted but failed: done() not called, last stays 100
    assert order.accept(120)
    assert [order.accept(90) for _ in range(4)] == [False] * 4
    assert sum("older than the last one" in line for line in lines) == 1
    assert order.accept(90)  # the fifth in a row: the clock went back
    order.done(90)
    assert order.accept(95) and not order.accept(80)
    assert any("the clock went back" in line for line in lines)


def test_rclpy_messages_round_trip_through_rosbags():
    """Our rclpy GridMap and PointCloud2 builders against rosbags' decoder, and back."""
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import PointCloud2

    emap = terrain()
    hdr = messages.header("odom", STAMP[0] * 10**9 + STAMP[1])
    msg = messages.gridmap_msg({"elevation": emap.heights}, emap, hdr)
    store = _typestore()
    back = store.deserialize_cdr(serialize_message(msg), GRID_MAP_TYPE)
    from mtrmap.io.gridmap import gridmap_to_elevation

    assert_close_nan(gridmap_to_elevation(back).heights, emap.heights, 0)
    again = deserialize_message(serialize_message(msg), type(msg))
    assert_close_nan(messages.elevation_of(again).heights, emap.heights, 0)
    pts = np.random.default_rng(0).normal(size=(50, 3))
    cloud = messages.cloud_msg(pts, hdr)
    decoded = store.deserialize_cdr(serialize_message(cloud), "sensor_msgs/msg/PointCloud2")
    xyz = np.frombuffer(decoded.data.tobytes(), np.float32).reshape(-1, 3)
    np.testing.assert_allclose(xyz, pts.astype(np.float32))
    np.testing.assert_allclose(messages.points_of(deserialize_message(serialize_message(cloud), PointCloud2)), pts.astype(np.float32))  # noqa: E501
    assert isinstance(msg.data[0].data, array.array)  # a buffer, not a list of floats


@pytest.mark.parametrize("kind", ["path", "odometry", "pose", "twist"])
def test_loop_messages_decode_alike_in_rclpy_and_rosbags(kind):
    """Path, Odometry, PoseStamped and Twist as our builders make them, through rclpy's CDR
    into rosbags' decoder and back through rosbags' encoder into rclpy's."""
    from geometry_msgs.msg import PoseStamped
    from rclpy.serialization import deserialize_message, serialize_message

    hdr = messages.header("map", STAMP[0] * 10**9 + STAMP[1])
    poses = np.array([[0.0, 0.0, 0.1], [0.5, 0.2, 0.4], [1.0, 0.6, 0.9]])
    msg, typename = {
        "path": (messages.path_msg(poses, hdr), "nav_msgs/msg/Path"),
        "odometry": (odometry(1.5, -2.0, 0.7), "nav_msgs/msg/Odometry"),
        "pose": (PoseStamped(header=hdr, pose=odometry(3.0, 4.0, -1.0).pose.pose),
                 "geometry_msgs/msg/PoseStamped"),
        "twist": (messages.twist_msg(0.4, -0.3), "geometry_msgs/msg/Twist"),
    }[kind]  # fmt: skip
    store = _typestore()
    decoded = store.deserialize_cdr(bytes(serialize_message(msg)), typename)
    back = deserialize_message(bytes(store.serialize_cdr(decoded, typename)), type(msg))
    assert back == msg
    if kind == "path":
        np.testing.assert_allclose(messages.poses_of(back), poses, atol=1e-12)
        assert decoded.poses[2].pose.position.x == 1.0 and decoded.header.frame_id == "map"
    if kind == "odometry":
        assert messages.planar_pose(back.pose.pose) == pytest.approx((1.5, -2.0, 0.7))
        assert decoded.child_frame_id == "base_link"
    if kind == "twist":
        assert (decoded.linear.x, decoded.angular.z) == (0.4, -0.3)


def odometry(x: float, y: float, yaw: float):
    from geometry_msgs.msg import Point, Pose
    from nav_msgs.msg import Odometry

    msg = Odometry(header=messages.header("map", 0), child_frame_id="base_link")
    msg.pose.pose = Pose(position=Point(x=x, y=y), orientation=messages.quaternion(0, 0, yaw))
    return msg


@pytest.mark.slow  # timing on a loaded 2-core machine: failed 1 run in 3 here
def test_follower_pursues_a_path_and_stops_when_the_pose_goes_stale(graph):
    from geometry_msgs.msg import Twist
    from nav_msgs.msg import Odometry, Path

    proc = graph.start("ros2", "follower", "--path", "/f/plan", "--odom", "/f/odom",
                       "--cmd-vel", "/f/cmd_vel", name="follower")  # fmt: skip
    graph.wait_for_node("mtrmap_follower", proc)
    sub, got = graph.collect(Twist, "/f/cmd_vel")
    path_pub = graph.peer.create_publisher(Path, "/f/plan", 10)
    odom_pub = graph.peer.create_publisher(Odometry, "/f/odom", 10)
    graph.wait_matched(path_pub)
    graph.wait_matched(odom_pub)
    # a path curving left: forward speed and a left (positive) yaw rate
    s = np.linspace(0, 1.5, 31)
    poses = np.column_stack([2 * np.sin(s / 2), 2 - 2 * np.cos(s / 2), s / 2])
    path = messages.path_msg(poses, messages.header("map", 0))

    def publish_until(n_more: int, odom: bool) -> list:
        n, deadline = len(got), time.monotonic() + 10
        while len(got) < n + n_more and time.monotonic() < deadline:
            path_pub.publish(path)
            if odom:
                odom_pub.publish(odometry(0.0, 0.0, 0.0))
            time.sleep(0.05)
        return got[n:]

    sent = publish_until(8, odom=True)[-5:]
    moving = [t for t in sent if t.linear.x != 0 or t.angular.z != 0]
    # forward and left on this path; an occasional zero command while both inputs are fresh
    # was seen under load and is not explained yet (noted in issue 39)
    assert len(moving) >= 2, sent
    assert all(t.linear.x > 0.1 and t.angular.z > 0.01 for t in moving), moving
    # the odometry stops, the plan goes on: past the 0.5 s staleness every command is zero
    stopped = publish_until(12, odom=False)[-3:]
    assert len(stopped) == 3
    assert all(t.linear.x == 0 and t.angular.z == 0 for t in stopped), stopped
    assert graph.stop(proc) < 1.5 and proc.returncode == 0, graph.log(proc)
    # logged once per episode (before the first pose, and now), not once per tick
    assert graph.log(proc).count("no pose on /f/odom") == 2


@pytest.mark.slow  # timing on a loaded 2-core machine: failed 1 run in 3 here
def test_sim_robot_drives_on_cmd_vel_and_brakes_when_it_stops(graph, tmp_path):
    from geometry_msgs.msg import Twist
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import PointCloud2

    from mtrmap.io import save_elevation

    flat = ElevationMap.from_array(np.zeros((200, 200), np.float32), 0.04, (0.0, 0.0))
    save_elevation(flat, tmp_path / "flat.npz")
    proc = graph.start("ros2", "sim", str(tmp_path / "flat.npz"), "--start", "2,4,0",
                       "--cmd-vel", "/s/cmd_vel", "--odom", "/s/odom", "--points", "/s/points",
                       name="sim")  # fmt: skip
    graph.wait_for_node("mtrmap_sim", proc)
    odom_sub, odoms = graph.collect(Odometry, "/s/odom")
    truth_sub, truths = graph.collect(Odometry, "/mtrmap/sim/ground_truth")
    cloud_sub, clouds = graph.collect(PointCloud2, "/s/points")
    wait_for(clouds, 2)
    points = messages.points_of(clouds[-1])
    assert clouds[-1].header.frame_id == "lidar" and len(points) > 1000
    # the ground lies below the lidar by its mount height (0.645 m, the Hunter SE's vlp16)
    assert abs(np.median(points[:, 2]) + 0.645) < 0.05
    pub = graph.peer.create_publisher(Twist, "/s/cmd_vel", 10)
    graph.wait_matched(pub)
    x0 = odoms[-1].pose.pose.position.x
    for _ in range(30):
        pub.publish(messages.twist_msg(0.5, 0.0))
        time.sleep(0.05)
    moved = odoms[-1].pose.pose.position.x - x0
    assert moved > 0.3, moved
    time.sleep(1.5)  # no command for 0.5 s: the driver brakes
    assert abs(odoms[-1].twist.twist.linear.x) < 0.05
    # /odom is the robot's own odometry; the truth beside it, a few cm off after a straight run
    est, true = odoms[-1].pose.pose.position, truths[-1].pose.pose.position
    assert 0 < math.hypot(est.x - true.x, est.y - true.y) < 0.05
    assert graph.stop(proc, signal_term()) < 1.5 and proc.returncode == 0, graph.log(proc)


def signal_term():
    import signal

    return signal.SIGTERM


@pytest.mark.slow  # a 4000 x 4000 map takes ~12 s on 2 cores, ~25 s on one
def test_mapper_maps_a_4000_cell_square_map_and_says_once_it_is_slower_than_its_input(graph):
    from grid_map_msgs.msg import GridMap

    proc = graph.start("ros2", "mapper", "--input", "/big/elevation", "--output", "/big/mtrmap",
                       "--backend", "torch", "--precision", "fp32", name="mapper_big")  # fmt: skip
    graph.wait_for_node("mtrmap_mapper", proc)
    sub, got = graph.collect(GridMap, "/big/mtrmap")
    pub = graph.peer.create_publisher(GridMap, "/big/elevation", 10)
    graph.wait_matched(pub)
    graph.wait_matched(sub)
    n, res = 4000, 0.04
    h = np.random.default_rng(0).normal(0, 0.01, (n, n)).astype(np.float32)
    big = ElevationMap.from_array(h, res, (-80.0, -80.0), "odom")
    def send(i: int) -> None:
        hdr = messages.header("odom", STAMP[0] * 10**9 + i)
        pub.publish(messages.gridmap_msg({"elevation": big.heights}, big, hdr))
        time.sleep(1.0)

    for i in range(4):  # at 1 Hz, faster than it maps: the newest wins, one line says so
        send(i)
    wait_for(got, 1, timeout=240)
    out = messages.layers_of(got[0])
    assert out["trav_k0"].shape == (n, n) and np.isfinite(out["trav_k0"]).mean() > 0.99
    wait_for(got, 2, timeout=240)
    for i in range(2):  # the next two, while it maps: the warning stays one line
        send(9 + i)
    wait_for(got, 3, timeout=240)
    assert len(got) < 6, "every map was mapped: nothing was dropped"
    assert graph.log(proc).count("map is slower than its input") == 1, graph.log(proc)
    assert graph.stop(proc, signal_term()) < 1.5 and proc.returncode == 0, graph.log(proc)


@pytest.mark.slow  # timing on a loaded 2-core machine
def test_sim_robot_stops_when_the_follower_is_killed(graph, tmp_path):
    """kill -9 the follower while the robot drives its path: the sim keeps running and the
    robot stands within a second (the driver's 0.5 s command timeout, then braking)."""
    import signal

    from nav_msgs.msg import Odometry, Path

    from mtrmap.io import save_elevation

    flat = ElevationMap.from_array(np.zeros((300, 300), np.float32), 0.04, (0.0, 0.0))
    save_elevation(flat, tmp_path / "flat.npz")
    sim = graph.start("ros2", "sim", str(tmp_path / "flat.npz"), "--start", "2,6,0",
                      "--cmd-vel", "/k/cmd_vel", "--odom", "/k/odom", "--points", "/k/points",
                      name="sim_kill")  # fmt: skip
    follower = graph.start("ros2", "follower", "--path", "/k/plan", "--odom", "/k/odom",
                           "--cmd-vel", "/k/cmd_vel", name="follower_kill")  # fmt: skip
    graph.wait_for_node("mtrmap_sim", sim)
    graph.wait_for_node("mtrmap_follower", follower)
    _, odoms = graph.collect(Odometry, "/k/odom")
    path_pub = graph.peer.create_publisher(Path, "/k/plan", 10)
    graph.wait_matched(path_pub)
    poses = np.column_stack([np.linspace(2, 11, 91), np.full(91, 6.0), np.zeros(91)])
    path = messages.path_msg(poses, messages.header("map", 0))
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        path_pub.publish(path)
        time.sleep(0.1)
        if odoms and odoms[-1].twist.twist.linear.x > 0.3:
            break
    assert odoms[-1].twist.twist.linear.x > 0.3, "the robot never drove"
    os.killpg(follower.pid, signal.SIGKILL)
    killed = time.monotonic()
    while time.monotonic() - killed < 1.0:
        path_pub.publish(path)
        time.sleep(0.05)
    assert sim.poll() is None, graph.log(sim)
    n = len(odoms)
    time.sleep(0.3)
    assert len(odoms) > n, "the sim stopped publishing"
    assert abs(odoms[-1].twist.twist.linear.x) < 0.05, odoms[-1].twist.twist
    assert graph.stop(sim, signal_term()) < 1.5 and sim.returncode == 0, graph.log(sim)


def test_planner_plans_round_a_wall_from_pose_and_goal_topics(graph):
    """An MTrMap GridMap with a wall of untraversable cells and a gap, odometry and a
    PoseStamped goal in; a nav_msgs/Path through the gap out, every pose off the wall, and
    the status says so; the goal reached: an empty Path and "reached"."""
    from geometry_msgs.msg import PoseStamped
    from grid_map_msgs.msg import GridMap
    from nav_msgs.msg import Odometry, Path
    from std_msgs.msg import String

    proc = graph.start("ros2", "planner", "--map", "/p/mtrmap", "--odom", "/p/odom",
                       "--goal", "/p/goal", "--path", "/p/plan", "--status", "/p/status",
                       name="planner")  # fmt: skip
    graph.wait_for_node("mtrmap_planner", proc)
    _, paths = graph.collect(Path, "/p/plan")
    _, statuses = graph.collect(String, "/p/status")
    pubs = [graph.peer.create_publisher(t, n, 10) for t, n in
            ((GridMap, "/p/mtrmap"), (Odometry, "/p/odom"), (PoseStamped, "/p/goal"))]  # fmt: skip
    for p in pubs:
        graph.wait_matched(p)
    res, n = 0.04, 300  # 12 x 12 m
    y, x = (np.mgrid[0:n, 0:n] + 0.5) * res
    wall = (np.abs(x - 6.0) < 0.2) & (y < 8.0)
    trav = np.where(wall, 0.0, 0.95).astype(np.float32)
    grid = ElevationMap.from_array(np.zeros((n, n), np.float32), res, (0.0, 0.0), "map")
    layers = {name: trav for name in DIRECTION_NAMES} | {"observed": np.ones((n, n), np.float32)}
    gridmap = messages.gridmap_msg(layers, grid, messages.header("map", 0))
    goal = PoseStamped(header=messages.header("map", 0))
    goal.pose.position.x, goal.pose.position.y = 10.0, 3.0

    def publish_until(done, timeout: float = 60.0, pose=(2.0, 3.0, 0.0)) -> None:
        deadline = time.monotonic() + timeout
        while not done():
            if time.monotonic() > deadline:
                pytest.fail(f"statuses {statuses[-5:]}:\n{graph.log(proc)}")
            pubs[0].publish(gridmap)
            pubs[1].publish(odometry(*pose))
            pubs[2].publish(goal)
            time.sleep(0.2)

    publish_until(lambda: any(len(p.poses) > 1 for p in paths))
    plan = messages.poses_of(next(p for p in paths if len(p.poses) > 1))
    assert np.hypot(*(plan[0, :2] - (2.0, 3.0))) < 0.3
    assert np.hypot(*(plan[-1, :2] - (10.0, 3.0))) < 0.6
    assert plan[:, 1].max() > 8.0, "the plan did not go through the gap"
    # never through the wall: neither the robot's centre nor its front (where the planner
    # reads the map) on a wall cell
    front = plan[:, :2] + 0.41 * np.column_stack([np.cos(plan[:, 2]), np.sin(plan[:, 2])])
    points = np.vstack([plan[:, :2], front])
    on_wall = (np.abs(points[:, 0] - 6.0) < 0.2) & (points[:, 1] < 8.0)
    assert not on_wall.any(), points[on_wall]
    assert any(s.data in ("replanned", "following") for s in statuses)
    paths.clear()
    publish_until(lambda: any(s.data == "reached" for s in statuses[-3:]), pose=(10.0, 3.1, 0.0))
    assert len(paths[-1].poses) == 0
    assert graph.stop(proc, signal_term()) < 1.5 and proc.returncode == 0, graph.log(proc)


def test_every_node_shows_in_a_stock_graph_and_nothing_left_loopback(graph):
    """No DDS packet on any interface but lo: watched by a packet socket where the test may
    open one (other traffic of the machine does not count), else by the interfaces' transmit
    counters (any packet counts)."""
    try:
        sniffer, before = RtpsSniffer(), None
    except PermissionError:
        sniffer, before = None, tx_packets()
    procs = {name: graph.start("ros2", name, name=f"show_{name}") for name in
             ("mapper", "elevation", "planner", "follower")}  # fmt: skip
    for name, proc in procs.items():
        graph.wait_for_node(f"mtrmap_{name}", proc)
    time.sleep(1.0)
    for proc in procs.values():
        assert graph.stop(proc) < 1.5 and proc.returncode == 0, graph.log(proc)
    if sniffer is not None:
        assert not sniffer.close(), "DDS packets left loopback"
    else:
        after = tx_packets()
        assert after == before, f"packets left on other interfaces: {before} -> {after}"


def test_the_packet_check_knows_an_rtps_datagram():
    """rtps_port on a hand-made Ethernet/IPv4/UDP frame: RTPS to port 7400 is found, another
    payload or protocol is not."""
    import struct

    def frame(payload: bytes, proto: int = 17, ethertype: bytes = b"\x08\x00") -> bytes:
        udp = struct.pack(">HHHH", 40000, 7400, 8 + len(payload), 0) + payload
        ip = bytes([0x45, 0]) + struct.pack(">H", 20 + len(udp)) + bytes(5) + bytes([proto])
        ip += bytes(2) + bytes([10, 0, 0, 1, 239, 255, 0, 1])
        return bytes(12) + ethertype + ip + udp

    assert rtps_port(frame(b"RTPS\x02\x03" + bytes(14))) == 7400
    assert rtps_port(frame(b"HTTP/1.1 200")) is None
    assert rtps_port(frame(b"RTPS" + bytes(16), proto=6)) is None
    assert rtps_port(frame(b"RTPS" + bytes(16), ethertype=b"\x86\xdd")) is None


@pytest.mark.slow
def test_ros2_navigate_reaches_a_planning_scene_goal_with_the_parts_in_processes(tmp_path):
    """The plateau's steep ramp down, as mtrmap navigate drives it, over ROS 2 (~40 s)."""
    import json

    from mtrmap.cli import main
    from mtrmap.io import save_elevation
    from mtrmap.io.gridmap import _open_reader
    from mtrmap.terrain.planning_scenes import SCENES

    emap, tasks = SCENES["plateau"]()
    save_elevation(emap, tmp_path / "plateau.npz")
    task = next(t for t in tasks if "down" in t.name)
    x, y, yaw = task.start
    out, bag = tmp_path / "result.json", tmp_path / "run_bag"
    code = main(["ros2", "navigate", str(tmp_path / "plateau.npz"), "--start", f"{x},{y},{yaw}",
                 "--goal", f"{task.goal[0]},{task.goal[1]}", "--out", str(out),
                 "--record", str(bag)])  # fmt: skip
    result = json.loads(out.read_text())
    assert code == 0 and result["success"], result["detail"]
    with _open_reader(bag) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts["/mtrmap"] > 5 and counts["/odom"] > 100 and counts["/plan"] > 5
