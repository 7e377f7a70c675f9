"""A private ROS 2 graph on loopback for the tests: a stock rclpy peer in the test process and
mtrmap's nodes as child processes.

Every graph runs on its own ``ROS_DOMAIN_ID`` with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``
(the stock rmw then neither sends nor listens beyond ``lo``), so tests never reach another
machine and parallel runs on one machine never see each other.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest


def domain_id() -> int:
    """A domain of this process's own (0..101 are the usual ones; 102..232 fit Fast DDS's
    port arithmetic)."""
    return 102 + os.getpid() % 120


class Graph:
    """The test's rclpy peer (``peer``, spun in a thread) and the node processes it started."""

    def __init__(self, tmp: Path):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.tmp = tmp
        self.env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id()),
                        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")  # fmt: skip
        self.env.pop("ROS_LOCALHOST_ONLY", None)
        os.environ.update(ROS_DOMAIN_ID=self.env["ROS_DOMAIN_ID"],
                          ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")  # fmt: skip
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id())
        self.peer = rclpy.create_node("mtrmap_test_peer", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.peer)
        self._spin = threading.Thread(target=self.executor.spin, daemon=True)
        self._spin.start()
        self.procs: list[tuple[subprocess.Popen, Path]] = []

    def start(self, *args: str, name: str) -> subprocess.Popen:
        """``mtrmap ARGS`` as a child process in its own process group, its output in a log."""
        log = self.tmp / f"{name}.log"
        proc = subprocess.Popen(
            [sys.executable, "-m", "mtrmap.cli", *args],
            env=self.env,
            stdout=log.open("w"),
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        self.procs.append((proc, log))
        return proc

    def log(self, proc: subprocess.Popen) -> str:
        return next(log for p, log in self.procs if p is proc).read_text()

    def wait_for_node(self, name: str, proc: subprocess.Popen, timeout: float = 60.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if name in self.peer.get_node_names():
                return
            if proc.poll() is not None:
                pytest.fail(f"{name} exited with {proc.returncode}:\n{self.log(proc)}")
            time.sleep(0.1)
        pytest.fail(f"{name} never showed in the graph:\n{self.log(proc)}")

    def wait_matched(self, pub_or_sub, timeout: float = 20.0) -> None:
        """Until the publisher (or subscription) has matched a peer: DDS discovery."""
        count = getattr(pub_or_sub, "get_subscription_count", None) or pub_or_sub.get_publisher_count  # noqa: E501
        deadline = time.monotonic() + timeout
        while count() == 0:
            if time.monotonic() > deadline:
                pytest.fail(f"no peer matched {pub_or_sub.topic_name} in {timeout:g} s")
            time.sleep(0.05)

    def collect(self, msg_type, topic: str, raw: bool = False):
        """A subscription on ``topic`` and the list it appends messages to."""
        got: list = []
        sub = self.peer.create_subscription(msg_type, topic, got.append, 10, raw=raw)
        return sub, got

    def stop(self, proc: subprocess.Popen, sig=signal.SIGINT, timeout: float = 5.0) -> float:
        """Signal ``proc``'s group; the seconds it took to exit."""
        start = time.monotonic()
        os.killpg(proc.pid, sig)
        proc.wait(timeout)
        return time.monotonic() - start

    def close(self) -> None:
        for proc, _ in self.procs:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(5)
        self.executor.shutdown()
        self.peer.destroy_node()
        self.context.try_shutdown()


def wait_for(got: list, n: int = 1, timeout: float = 30.0) -> list:
    deadline = time.monotonic() + timeout
    while len(got) < n:
        if time.monotonic() > deadline:
            pytest.fail(f"{len(got)} of {n} messages in {timeout:g} s")
        time.sleep(0.02)
    return got


class RtpsSniffer:
    """Counts DDS packets (UDP payloads that start with RTPS's magic, ``b"RTPS"``) sent or
    received on every interface but loopback, from an AF_PACKET socket (root, or
    CAP_NET_RAW). Other traffic on the machine does not count, so the check holds on a machine
    that talks to the network for other reasons while the test runs."""

    def __init__(self):
        import socket

        self.sock = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.ntohs(0x0003))
        self.sock.settimeout(0.2)
        self.leaks: list[str] = []
        self.seen = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:

        while not self._stop.is_set():
            try:
                frame, addr = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            if addr[0] == "lo":
                continue
            self.seen += 1
            port = rtps_port(frame)
            if port is not None:
                self.leaks.append(f"{addr[0]}: RTPS to port {port}")

    def close(self) -> list[str]:
        self._stop.set()
        self._thread.join(timeout=2)
        self.sock.close()
        return self.leaks


def rtps_port(frame: bytes) -> int | None:
    """The UDP destination port of an Ethernet frame carrying an RTPS message (IPv4, UDP,
    payload starting b"RTPS"), else None."""
    if len(frame) < 14 + 20 + 8 + 4 or frame[12:14] != b"\x08\x00":  # IPv4 only
        return None
    ip = frame[14:]
    header = (ip[0] & 0x0F) * 4
    if ip[9] != 17 or ip[header + 8 : header + 12] != b"RTPS":  # UDP, RTPS's magic
        return None
    return int.from_bytes(ip[header + 2 : header + 4], "big")


def tx_packets() -> dict[str, int]:
    """Packets sent so far per network interface other than loopback."""
    out = {}
    for dev in Path("/sys/class/net").iterdir():
        if dev.name != "lo" and (dev / "statistics" / "tx_packets").exists():
            out[dev.name] = int((dev / "statistics" / "tx_packets").read_text())
    return out


def assert_close_nan(a: np.ndarray, b: np.ndarray, atol: float) -> None:
    np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
    np.testing.assert_allclose(np.nan_to_num(a), np.nan_to_num(b), atol=atol, rtol=0)
