"""Elevation GridMap in -> MTrMap GridMap out over ROS 2, against the student's own time.

    python benchmarks/ros2_latency.py [--side-m 20] [--frames 100] [--rate-hz 10]
                                      [--json docs/bench/ros2_latency.json]

The frames are the drive of ``benchmarks/rolling_map.py``: a robot-centred ``--side-m``
window (20 m: 500 x 500 cells at 4 cm) of a generated tile, the robot at 0.5 m/s, lidar
returns fused as they come. ``mtrmap ros2 mapper`` runs with its defaults in its own process on
a private loopback domain; a stock rclpy node in this process publishes the frames as
``grid_map_msgs/GridMap`` and takes the node's output. Each output is matched to its input by
the header stamp, and latency is its arrival minus the input's publication (one clock).

Conditions:

- ``paced``: each frame is sent when the previous output arrived: the latency of one map with
  nothing queued (the student's pass, the conversions and two DDS hops); the first
  ``WARMUP`` maps after the node started are left out;
- ``sensor``: frames at ``--rate-hz`` (a lidar's rate) whatever the node does: the rate it
  sustains, the inputs it drops (the newest wins), and the latency it keeps meanwhile.

The student's own time is the same frames through ``RollingMTrMapper`` in this process,
measured before the node starts so the two never share the cores; the node's own compute per
map is read from its ``/diagnostics``. The machine's measured FLOP rate is printed beside.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from mtrmap.hardware import machine, machine_summary, peak_gflops
from mtrmap.mapping.mtrmapper import MTrMapper
from mtrmap.mapping.rolling import RollingMTrMapper
from mtrmap.ros2 import interfaces, messages
from mtrmap.ros2.navigate import private_environment

sys.path.insert(0, str(Path(__file__).parent))
from rolling_map import frames  # noqa: E402

T0_NS = 1_700_000_000 * 10**9
# the node's first maps are left out: the full first map, the engine's first calls on a shape
# and the transport's first large samples (each took a second or more)
WARMUP = 3


def student_seconds(emaps) -> list[float]:
    """Per-frame seconds of the rolling mapper in this process (frame 0, the full first map
    and a warm-up, left out)."""
    rolling = RollingMTrMapper(MTrMapper.from_pretrained(), tolerance_m=0.0)
    out = []
    for i, emap in enumerate(tqdm(emaps, desc="student in-process", unit="map")):
        t = time.perf_counter()
        rolling.update(emap)
        if i:
            out.append(time.perf_counter() - t)
    return out


class Peer:
    """This process's rclpy node: the GridMap publisher, the output and /diagnostics."""

    def __init__(self, env: dict[str, str]):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from grid_map_msgs.msg import GridMap
        from rclpy.executors import SingleThreadedExecutor

        os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=int(env["ROS_DOMAIN_ID"]))
        self.node = rclpy.create_node("mtrmap_latency_bench", context=self.context)
        self.pub = self.node.create_publisher(GridMap, "/elevation_map", 10)
        self.arrived: dict[int, float] = {}
        self.sent: dict[int, float] = {}
        self.diagnostics: dict[str, str] = {}
        self.new = threading.Event()
        self.node.create_subscription(GridMap, "/mtrmap", self._out, 10)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._diag, 10)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        threading.Thread(target=self.executor.spin, daemon=True).start()

    def _out(self, msg) -> None:
        self.arrived[messages.stamp_ns(msg.header.stamp)] = time.perf_counter()
        self.new.set()

    def _diag(self, msg) -> None:
        for s in msg.status:
            if s.name == "mtrmap_mapper: map":
                self.diagnostics = {v.key: v.value for v in s.values}

    def send(self, msg, stamp: int) -> None:
        msg.header.stamp = messages.time_msg(stamp)
        self.sent[stamp] = time.perf_counter()
        self.pub.publish(msg)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


def paced(peer: Peer, msgs: list, base: int) -> list[float]:
    lat = []
    for i, msg in enumerate(tqdm(msgs, desc="paced", unit="map")):
        stamp = base + i * 10**8
        peer.new.clear()
        peer.send(msg, stamp)
        if not peer.new.wait(30.0):
            raise SystemExit(f"no output for frame {i} in 30 s")
        lat.append(peer.arrived[stamp] - peer.sent[stamp])
    return lat[WARMUP:]


def sensor(peer: Peer, msgs: list, base: int, rate_hz: float) -> dict:
    period = 1.0 / rate_hz
    start = time.perf_counter()
    stamps = []
    for i, msg in enumerate(tqdm(msgs, desc=f"at {rate_hz:g} Hz", unit="map")):
        stamp = base + i * 10**8
        stamps.append(stamp)
        peer.send(msg, stamp)
        time.sleep(max(0.0, start + (i + 1) * period - time.perf_counter()))
    time.sleep(3.0)  # the last map in flight
    got = [s for s in stamps if s in peer.arrived]
    span = peer.arrived[got[-1]] - peer.sent[stamps[0]]
    lat = [peer.arrived[s] - peer.sent[s] for s in got[1:]]
    return {"sent": len(stamps), "mapped": len(got), "rate_hz": (len(got) - 1) / span,
            "latency": lat}  # fmt: skip


def stats_ms(seconds: list[float]) -> dict:
    ms = 1000.0 * np.array(seconds)
    return {"median": round(float(np.median(ms)), 1),
            "p95": round(float(np.percentile(ms, 95)), 1), "n": len(ms),
            "each": [round(float(v), 1) for v in ms]}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--side-m", type=float, default=20.0)
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--rate-hz", type=float, default=10.0, help="the sensor condition's rate")
    parser.add_argument("--json", help="write the results here")
    parser.add_argument(
        "--node-args", default="", help="more options for mtrmap ros2 mapper, e.g. '--threads 1'"
    )
    parser.add_argument("--repeats", type=int, default=3, help="runs of both conditions")
    args = parser.parse_args()
    if interfaces.missing():
        interfaces.build()
    side = int(round(args.side_m / 0.04))
    emaps = list(tqdm(frames(side, args.frames), total=args.frames, desc="frames", unit="map"))
    flops = peak_gflops()
    hdr = messages.header("odom", 0)
    msgs = [messages.gridmap_msg({"elevation": e.heights}, e, hdr) for e in emaps]
    env = private_environment()
    runs = []
    for repeat in range(args.repeats):
        student = student_seconds(emaps)  # alone on the machine, right before the node's run
        node = subprocess.Popen([sys.executable, "-m", "mtrmap.cli", "ros2", "mapper",
                                 *args.node_args.split()], env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)  # fmt: skip
        peer = Peer(env)
        try:
            wait_for_node(peer, node)
            runs.append(one_run(peer, msgs, student, args.rate_hz))
        finally:
            peer.close()
            node.terminate()
            node.wait(10)
        print(f"run {repeat + 1}: {summary_line(runs[-1], args.rate_hz)}")
    result = {
        "machine": machine(),
        "machine_summary": machine_summary(),
        "peak_gflops": {k: round(v, 1) for k, v in flops.items()},
        "side_m": args.side_m,
        "cells": side * side,
        "frames": args.frames,
        "node_args": args.node_args,
        "repeats": args.repeats,
        "median_of_runs": median_of_runs(runs),
        "runs": runs,
    }
    print(machine_summary(), "| peak GFLOP/s", result["peak_gflops"])
    print(f"median of {args.repeats} runs: {summary_line(result['median_of_runs'], args.rate_hz)}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(result, indent=1) + "\n")


def wait_for_node(peer: Peer, node: subprocess.Popen) -> None:
    deadline = time.monotonic() + 120
    while ("mtrmap_mapper" not in peer.node.get_node_names()
           or peer.pub.get_subscription_count() == 0):  # fmt: skip
        if time.monotonic() > deadline or node.poll() is not None:
            raise SystemExit("mtrmap ros2 mapper did not start")
        time.sleep(0.1)


def node_compute(peer: Peer) -> dict[str, float]:
    """The node's own compute over the last condition (its last 100 maps), from the next
    /diagnostics."""
    time.sleep(1.2)
    d = peer.diagnostics
    return {"median": float(d["recent_median_ms"]), "p95": float(d["recent_p95_ms"])}


def one_run(peer: Peer, msgs: list, student: list[float], rate_hz: float) -> dict:
    lat_paced = paced(peer, msgs, T0_NS)
    paced_node = node_compute(peer)
    at_rate = sensor(peer, msgs, T0_NS + 10**12, rate_hz)
    sensor_node = node_compute(peer)
    lat = stats_ms(lat_paced)
    return {
        "student_in_process_ms": stats_ms(student),
        "paced": {"latency_ms": lat, "node_compute_ms": paced_node,
                  "transport_ms": round(lat["median"] - paced_node["median"], 1)},
        "sensor": {"input_hz": rate_hz, "sent": at_rate["sent"], "mapped": at_rate["mapped"],
                   "rate_hz": round(at_rate["rate_hz"], 2),
                   "latency_ms": stats_ms(at_rate["latency"]), "node_compute_ms": sensor_node},
    }  # fmt: skip


def median_of_runs(runs: list[dict]) -> dict:
    """Each figure's median over the runs (the per-map lists left out)."""

    def merge(items: list):
        first = items[0]
        if isinstance(first, dict):
            return {k: merge([i[k] for i in items]) for k in first if k != "each"}
        return round(float(np.median(items)), 2)

    return merge(runs)


def summary_line(run: dict, rate_hz: float) -> str:
    s, p, r = run["student_in_process_ms"], run["paced"], run["sensor"]
    lp, lr = p["latency_ms"], r["latency_ms"]
    return (
        f"student in-process {s['median']} ms (p95 {s['p95']}); paced over ROS 2: latency "
        f"{lp['median']} ms (p95 {lp['p95']}), the node's compute {p['node_compute_ms']['median']}"
        f" ms, transport {p['transport_ms']} ms; at {rate_hz:g} Hz in: {r['rate_hz']} Hz out "
        f"({r['mapped']} of {r['sent']} mapped), latency {lr['median']} ms (p95 {lr['p95']})"
    )


if __name__ == "__main__":
    main()
