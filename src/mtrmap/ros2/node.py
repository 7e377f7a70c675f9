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
from collections.abc import Callable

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

    def warn(self, key: str, text: str) -> None:
        if self.active.get(key) != text:
            self.logger.warning(f"{text} (logged once until it clears)")
            self.active[key] = text

    def clear(self, key: str) -> None:
        if self.active.pop(key, None) is not None:
            self.logger.info(f"{key}: cleared")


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
                if self._node is not None and not self._node.context.ok():
                    return  # shutting down: the publisher's context went first
                raise


def run(name: str, ros_args: list[str], build: Callable) -> None:
    """Start rclpy with ``ros_args``, create node ``name``, let ``build(node)`` wire it up
    (it may return an object with a ``close()``), and spin until SIGINT or SIGTERM.

    Raises:
        MtrmapError: the ROS 2 layer is missing, or ``build`` refused its options.
    """
    try:
        import rclpy
        from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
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
        executor = MultiThreadedExecutor(num_threads=2)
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
