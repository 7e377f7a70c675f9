"""What every mtrmap ROS 2 node shares: start-up, parameters, QoS, logging, shutdown.

A node is a stock ``rclpy`` node named in the ROS graph (``mtrmap_mapper``, ...). It honours
the user's ROS environment (``ROS_DOMAIN_ID``, ``ROS_AUTOMATIC_DISCOVERY_RANGE``,
``ROS_STATIC_PEERS``, ``RMW_IMPLEMENTATION``), takes ``--ros-args`` (remapping ``-r
from:=to``, parameters ``-p name:=value``, ``--params-file``, ``--log-level``), and declares
each of its command-line options as a parameter of the same name (dashes as underscores), so
``-p`` overrides a flag. It ends on SIGINT and SIGTERM (rclpy's handlers shut the context
down and the spin returns) and destroys itself on the way out.

Bad input never stops a node: each kind of problem is logged once, when it starts, and once
when it clears (:class:`Complaints`), and nothing derived from the bad message is published.
"""

from __future__ import annotations

import argparse
import threading
import time
from collections import deque
from collections.abc import Callable

import numpy as np

from mtrmap.errors import MtrmapError


def split_ros_args(argv: list[str]) -> tuple[list[str], list[str]]:
    """(mtrmap's arguments, rclpy's): everything from ``--ros-args`` to a lone ``--`` (or the
    end) is ROS's, as ``ros2 run`` passes it."""
    if "--ros-args" not in argv:
        return list(argv), []
    i = argv.index("--ros-args")
    rest = argv[i:]
    end = rest.index("--") if "--" in rest else len(rest)
    return argv[:i] + rest[end + 1 :], rest[:end]


def qos(args: argparse.Namespace, depth: int | None = None):
    """ROS's default QoS (reliable, volatile, keep last ``--qos-depth``) unless the flags say
    otherwise (``--qos-reliability best_effort`` for sensor streams)."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    reliability = getattr(args, "qos_reliability", "reliable")
    return QoSProfile(
        depth=depth or getattr(args, "qos_depth", 10),
        reliability=ReliabilityPolicy.BEST_EFFORT
        if reliability == "best_effort"
        else ReliabilityPolicy.RELIABLE,
    )


def add_qos_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("ROS 2")
    g.add_argument(
        "--qos-reliability",
        choices=("reliable", "best_effort"),
        default="reliable",
        help="QoS reliability of this node's subscriptions and publishers (default reliable, "
        "ROS's default; best_effort to match a sensor-data publisher)",
    )
    g.add_argument(
        "--qos-depth", type=int, default=10, help="QoS history depth, keep last (default 10)"
    )


def declare_options(node, args: argparse.Namespace, names: list[str]) -> None:
    """Declare each option in ``names`` as a parameter whose default is its flag's value, and
    read the parameters back into ``args`` (``-p name:=value`` wins over the flag). Options
    left unset (None) are declared as strings, empty meaning unset."""
    for name in names:
        value = getattr(args, name)
        param = node.declare_parameter(name, "" if value is None else value)
        got = param.value
        setattr(args, name, None if value is None and got == "" else got)


class Complaints:
    """Logs each kind of problem once when it starts and once when it clears, not once per
    message: a node fed a wrong map at 10 Hz writes two lines, not thousands."""

    def __init__(self, logger):
        self.logger = logger
        self.active: dict[str, str] = {}

    def warn(self, key: str, text: str, detail: str = "") -> None:
        """Log ``text`` + ``detail`` unless ``key`` is active with ``text`` already: a new
        kind of problem under a key is logged, a changing figure (``detail``) is not."""
        if self.active.get(key) != text:
            self.logger.warning(f"{text}{detail} (logged once until it clears)")
            self.active[key] = text

    def clear(self, key: str) -> None:
        if self.active.pop(key, None) is not None:
            self.logger.info(f"{key}: cleared")


class StampOrder:
    """Messages in stamp order: one older than the last accepted is dropped (and logged once),
    unless ``jump_after`` come older in a row, which is the clock going back (a bag played
    again, a simulator restarted): they are then accepted from there on, as tf2 does when
    time jumps back, instead of dropping everything for good."""

    def __init__(self, complaints: Complaints, what: str, jump_after: int = 5):
        self.complaints, self.what, self.jump_after = complaints, what, jump_after
        self.last = -1
        self.older = 0

    def accept(self, stamp_ns: int) -> bool:
        """Whether to handle a message stamped ``stamp_ns``; call :meth:`done` once it was
        handled (a message that then fails moves nothing)."""
        if stamp_ns >= self.last:
            return True
        self.older += 1
        if self.older < self.jump_after:
            self.complaints.warn("stamp", f"a {self.what} older than the last one: dropped",
                                 f" ({(self.last - stamp_ns) / 1e9:.3f} s older)")  # fmt: skip
            return False
        self.complaints.logger.info(
            f"{self.jump_after} {self.what}s in a row older than the last one: the clock went "
            "back, taking them from here"
        )
        return True

    def done(self, stamp_ns: int) -> None:
        """A message stamped ``stamp_ns`` was handled: the newest from now."""
        self.complaints.clear("stamp")
        self.last, self.older = stamp_ns, 0


RUN_STEPS = 20_000  # the steps /diagnostics' run-wide figures cover (33 min at 10 Hz)


class Timings:
    """A node's compute time per step and its input rate, on ``/diagnostics`` once a second.

    Published as ``diagnostic_msgs/DiagnosticArray`` (what ``rqt_robot_monitor`` and
    ``diagnostic_aggregator`` read) with one status named ``"<node>: <part>"`` whose values
    are the steps done, the inputs received, the median and p95 ms over the run (its last
    :data:`RUN_STEPS` steps) and over the last 100 steps, the input period (or a timer's,
    ``period_s``), and the median of each figure passed to :meth:`add` (the rolling mapper's
    recomputed share, for one). The level is WARN, and the log says so once, while the recent
    median exceeds the period: inputs are then dropped (the newest wins) and the output rate
    is the node's, not the sensor's.
    """

    def __init__(self, node, part: str, complaints: Complaints, fix: str = "",
                 period_s: float | None = None):  # fmt: skip
        from diagnostic_msgs.msg import DiagnosticArray

        self.node, self.part, self.complaints, self.fix = node, part, complaints, fix
        self.fixed_period = period_s  # a timer's period, in place of the inputs'
        # bounded: a node runs for days; "the run" is its last RUN_STEPS steps
        self.seconds: deque[float] = deque(maxlen=RUN_STEPS)
        self.figures: dict[str, deque[float]] = {}
        self.arrivals: deque[float] = deque(maxlen=20)
        self.received = 0
        self._lock = threading.Lock()
        self.publisher = node.create_publisher(DiagnosticArray, "/diagnostics", 10)
        node.create_timer(1.0, self.publish)

    def arrived(self) -> None:
        """An input came (call from the subscription, before latest-wins drops any)."""
        with self._lock:
            self.received += 1
            self.arrivals.append(time.monotonic())

    def add(self, seconds: float, **figures: float) -> None:
        """A step took ``seconds``; ``figures`` are reported as their medians."""
        with self._lock:
            self.seconds.append(seconds)
            for key, value in figures.items():
                self.figures.setdefault(key, deque(maxlen=1000)).append(value)
            recent = float(np.median(list(self.seconds)[-100:]))
        self._check(recent)

    def period_s(self) -> float | None:
        """The fixed period, or the median interval between the last 20 inputs (None before
        two came)."""
        if self.fixed_period is not None:
            return self.fixed_period
        with self._lock:
            t = np.array(self.arrivals)
        return float(np.median(np.diff(t))) if len(t) > 1 else None

    def _check(self, recent: float) -> None:
        period = self.period_s()
        if period is not None and recent > 1.1 * period:
            self.complaints.warn(
                "slow", f"{self.part} is slower than its input: the newest wins, the rest are "
                f"dropped{self.fix}", f" ({1000 * recent:.0f} ms a step, inputs every "
                f"{1000 * period:.0f} ms)",
            )  # fmt: skip
        elif period is not None and recent < 0.9 * period:
            self.complaints.clear("slow")

    def status(self):
        from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

        with self._lock:
            s = np.array(self.seconds) * 1000.0
            received = self.received
            arrays = {k: np.array(v) for k, v in self.figures.items()}
        figures = {k: float(np.median(v[np.isfinite(v)])) for k, v in arrays.items()
                   if np.isfinite(v).any()}  # fmt: skip
        period = self.period_s()
        values = {"steps": len(s), "received": received}
        values.update({k: round(v, 4) for k, v in figures.items()})
        for label, v in (("", s), ("recent_", s[-100:])):
            if len(v):
                values[f"{label}median_ms"] = round(float(np.median(v)), 2)
                values[f"{label}p95_ms"] = round(float(np.percentile(v, 95)), 2)
        if period is not None:
            values["input_period_ms"] = round(1000.0 * period, 1)
        slow = self.complaints.active.get("slow")  # one read: the worker may clear it
        return DiagnosticStatus(
            level=DiagnosticStatus.WARN if slow else DiagnosticStatus.OK,
            name=f"{self.node.get_name()}: {self.part}",
            message=slow or f"{len(s)} steps",
            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()],
        )

    def publish(self) -> None:
        from diagnostic_msgs.msg import DiagnosticArray

        msg = DiagnosticArray(status=[self.status()])
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self.publisher.publish(msg)


def die_unless_shutting_down(node, thread: str) -> None:
    """A worker thread's unexpected exception ends the whole process, with the traceback in
    the log and exit status 1, as an exception in an executor callback does: a node whose
    work thread died must not stay in the graph looking alive (``mtrmap ros2 navigate`` and
    launch files watch the processes). While the node shuts down (its context went before the
    thread's publisher), the thread just ends."""
    import os
    import traceback

    if node is not None and not node.context.ok():
        return

    text = f"{thread} failed, the node stops:\n{traceback.format_exc()}"
    if node is not None:
        node.get_logger().fatal(text)
    else:
        print(text, flush=True)
    os._exit(1)


class Latest:
    """The newest item, handled by a worker thread: a step slower than the input rate never
    builds a queue, it takes whatever is newest when it is free (latest wins)."""

    def __init__(self, handle: Callable[[object], None], name: str, node=None):
        self._handle = handle
        self._node = node
        self._item = None
        self._ready = threading.Condition()
        self._stopped = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def put(self, item) -> None:
        with self._ready:
            self._item = item
            self._ready.notify()

    def stop(self) -> None:
        with self._ready:
            self._stopped = True
            self._ready.notify()
        self._thread.join(timeout=2.0)

    def _run(self) -> None:
        while True:
            with self._ready:
                while self._item is None and not self._stopped:
                    self._ready.wait()
                if self._stopped:
                    return
                item, self._item = self._item, None
            try:
                self._handle(item)
            except Exception:
                die_unless_shutting_down(self._node, self._thread.name)
                return


class Periodic:
    """``step()`` every ``1 / hz`` s in a thread of its own, a tick missed while a step ran
    is skipped (not made up): a wall-clock timer whose work never holds up the executor that
    takes the node's messages."""

    def __init__(self, step: Callable[[], None], hz: float, name: str, node=None):
        self._step, self._period, self._node = step, 1.0 / hz, node
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        next_at = time.monotonic()
        while not self._stop.wait(max(0.0, next_at - time.monotonic())):
            try:
                self._step()
            except Exception:
                die_unless_shutting_down(self._node, self._thread.name)
                return
            next_at += self._period
            if next_at < time.monotonic():  # late: the next tick from now
                next_at = time.monotonic() + self._period

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)


def run(name: str, ros_args: list[str], build: Callable) -> None:
    """Start rclpy with ``ros_args``, create node ``name``, let ``build(node)`` wire it up
    (it may return an object with a ``close()``), and spin until SIGINT or SIGTERM.

    Raises:
        MtrmapError: the ROS 2 layer is missing, or ``build`` refused its options.
    """
    try:
        import rclpy
        from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions
    except ModuleNotFoundError as err:
        raise MtrmapError(
            f"the ROS 2 nodes need rclpy ({err.name} is missing): install  "
            "pip install 'mtrmap[ros2]'  or source a ROS 2 installation"
        ) from err
    from mtrmap.ros2 import interfaces

    interfaces.require()
    rclpy.init(args=["mtrmap", *ros_args], signal_handler_options=SignalHandlerOptions.ALL)
    node = rclpy.create_node(name)
    part = None
    try:
        part = build(node)
        # one thread: rclpy's MultiThreadedExecutor delayed a 9 MB GridMap by 0.3-2.7 s on
        # loopback where this one takes 70 ms (measured with an echo node); the heavy work
        # runs in each node's own threads (Latest, Periodic), the executor only hands messages
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if part is not None and hasattr(part, "close"):
            part.close()
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
