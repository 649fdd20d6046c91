"""What every node shares: QoS per topic, read-only parameters, the Jazzy ``main``."""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from boiler_ctrl.core.errors import BoilerCtrlError

# Frames, predictions, solutions and commands: reliable, a short queue (a late tick is useless).
TICK_QOS = QoSProfile(depth=20, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)
# State a late joiner needs (mode, the model's identity): reliable, transient local, last value only.
STATE_QOS = QoSProfile(
    depth=1,
    history=HistoryPolicy.KEEP_LAST,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
# DCS tags: reliable, last value per tag is all that matters.
TAG_QOS = QoSProfile(depth=5, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)
# /clock: best effort is the ROS convention for clock publishers and subscribers.
CLOCK_QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.BEST_EFFORT)


def declare(
    node: Node,
    name: str,
    default: Any,
    description: str,
    *,
    read_only: bool = True,
    low: float | None = None,
    high: float | None = None,
) -> Any:
    """Declare a parameter with its descriptor (range for numbers) and return its value."""
    descriptor = ParameterDescriptor(description=description, read_only=read_only)
    if low is not None and high is not None:
        if isinstance(default, bool):
            pass
        elif isinstance(default, int):
            descriptor.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=0)]
        elif isinstance(default, float):
            descriptor.floating_point_range = [
                FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)
            ]
    return node.declare_parameter(name, default, descriptor).value


EXIT_REFUSED = 2  # a node that cannot start on its configuration; launchers must not restart it


def now_ns(node: Node) -> int:
    return int(node.get_clock().now().nanoseconds)


def run(factory: Callable[[], Node], args: list[str] | None = None) -> int:
    """The Jazzy ``main``: init, spin, and on Ctrl-C / SIGTERM destroy the node and shut down."""
    rclpy.init(args=args if args is not None else sys.argv)
    node = None
    try:
        try:
            node = factory()
        except BoilerCtrlError as err:
            # a bad model, catalog or configuration: say so and stay down (exit 2: do not restart)
            print(f"boiler_ctrl: node refused to start: {err}", file=sys.stderr)
            return EXIT_REFUSED
        executor = EventsExecutor()
        executor.add_node(node)
        done = getattr(node, "done", lambda: False)
        while rclpy.ok() and not done():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
