"""What every node shares: QoS per topic, read-only parameters, the Jazzy ``main``."""

from __future__ import annotations

import ctypes
import signal
import sys
import time
from collections.abc import Callable, Mapping
from types import MappingProxyType
from typing import Any

import rclpy
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from rclpy.time_source import TimeSource
from rosgraph_msgs.msg import Clock as ClockMsg

from boiler_ctrl.core.catalog import Catalog
from boiler_ctrl.core.errors import BoilerCtrlError, ConfigError
from boiler_ctrl.core.link_auth import LinkSigner, LinkVerifier, RefusalWord
from boiler_ctrl.core.model import resolve_catalog
from boiler_ctrl.core.participants import full_name
from boiler_ctrl.core.plant_clock import ClockGuard, ClockRefusal
from boiler_ctrl.core.reasons import ReasonCode
from boiler_ctrl.core.setup import ControllerSetup, load_setup
from boiler_ctrl.io.signing import load_private_key
from boiler_ctrl.nodes.discovery import apply_discovery
from boiler_ctrl.nodes.parameters import NODE_PARAMETERS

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


OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR


def diagnostics(node: Node, level: bytes, message: str, stamp_ns: int, **values: object) -> DiagnosticArray:
    """The node's one status for /diagnostics (``diagnostic_msgs``), named by its full name
    (``/unit2/predictor``), so a diagnostic aggregator shows one line per node and unit."""
    status = DiagnosticStatus(
        level=level,
        name=node.get_fully_qualified_name(),
        message=message,
        hardware_id="boiler_ctrl",
        values=[KeyValue(key=k, value=str(v)) for k, v in values.items()],
    )
    seconds, nanos = divmod(int(stamp_ns), 1_000_000_000)
    array = DiagnosticArray(status=[status])
    array.header.stamp.sec, array.header.stamp.nanosec = seconds, nanos
    return array


def declare_parameters(node: Node, name: str) -> Mapping[str, Any]:
    """Declare every parameter of ``name``'s table (``nodes.parameters``), read-only with its
    description and range, and return their values, read once. Raises ConfigError for an
    override of the wrong type or out of range (the message names the node and parameter)."""
    values = {}
    for param in NODE_PARAMETERS[name]:
        descriptor = ParameterDescriptor(description=param.description, read_only=True)
        if param.low is not None and param.high is not None and not isinstance(param.default, bool):
            if isinstance(param.default, int):
                descriptor.integer_range = [IntegerRange(from_value=int(param.low), to_value=int(param.high), step=0)]
            elif isinstance(param.default, float):
                descriptor.floating_point_range = [
                    FloatingPointRange(from_value=float(param.low), to_value=float(param.high), step=0.0)
                ]
        try:
            values[param.name] = node.declare_parameter(param.name, param.default, descriptor).value
        except (InvalidParameterTypeException, InvalidParameterValueException) as err:
            raise ConfigError(f"{name}: parameter {param.name}: {err}") from err
    return MappingProxyType(values)


def catalog_of(params: Mapping[str, Any]) -> Catalog:
    """The catalog the ``catalog`` parameter names, else the one inside the model file, else
    config/signals.yaml."""
    return resolve_catalog(params["catalog"] or None, params["model"] or None)


def setup_of_params(node: Node, params: Mapping[str, Any]) -> ControllerSetup:
    """The controller's setup from a node's ``model``, ``catalog`` and ``config`` parameters
    (a console script started on its own). Raises BoilerCtrlError naming what is wrong."""
    if not params["model"]:
        raise ConfigError(f"{node.get_name()}: parameter 'model' is required")
    return load_setup(params["model"], params["catalog"] or None, params["config"] or None)


def guard(node: Node, diag_pub: Any, callback: Callable[..., None]) -> Callable[..., None]:
    """``callback`` for the executor: nothing a message holds may raise out of it (the executor
    would die with every node in it); an exception publishes nothing else, and is said."""

    def guarded(*args: Any) -> None:
        try:
            callback(*args)
        except Exception as err:
            text = f"{getattr(callback, '__name__', 'callback')} failed: {type(err).__name__}: {err}"
            node.get_logger().error(text)
            diag_pub.publish(diagnostics(node, ERROR, text, now_ns(node)))

    return guarded


def link_keys(node: Node, given: Ed25519PrivateKey | None, path: str) -> tuple[LinkSigner | None, LinkVerifier | None]:
    """The controller's key as a node's links use it (``core.link_auth``): the key object the
    launcher gives in one process, else the PEM file of the ``command_key`` parameter; none
    without either (links unsigned, and nothing checked). Raises BoilerCtrlError for a key file
    that cannot be read."""
    key = given or (load_private_key(path) if path else None)
    if key is None:
        return None, None
    namespace = node.get_namespace()
    return LinkSigner(key, namespace), LinkVerifier(key.public_key(), namespace)


def publishers_of(node: Node, topic: str) -> str:
    """Who publishes on ``topic`` now, by full node name (for a message naming a forger)."""
    full = node.resolve_topic_name(topic)
    names = sorted(full_name(i.node_namespace, i.node_name) for i in node.get_publishers_info_by_topic(full))
    return f"publishers of {full}: {', '.join(names) or 'none listed yet'}"


REFUSALS_SAID_EVERY_S = 1.0  # wall: refused links are said at once, then at most this often with their count


def say_refused(node: Node, diag_pub: Any, word: RefusalWord | None, topic: str) -> None:
    """Predictions or solutions refused as not signed by the controller's key (``word``, if one
    is due): said on the console and /diagnostics (ERROR, with the reason code, how many, the
    scans they claimed, naming who publishes on ``topic``), so the recording holds the refusal
    beside the forgeries (``audit.links``)."""
    if word is None:
        return
    many = f"{word.refused} refused since the last word, {word.total} in all; " if word.refused > 1 else ""
    text = f"{ReasonCode.LINK_FORGED.text}, refused: {many}{word.detail} ({publishers_of(node, topic)})"
    node.get_logger().error(text)
    first, last = word.span_ns
    scans: dict[str, object] = (
        {"scan_ns": word.scans_ns[0], "scans_ns": ",".join(map(str, word.scans_ns))}
        if word.scans_ns
        else {"scans_from_ns": first, "scans_to_ns": last}
    )
    code = int(ReasonCode.LINK_FORGED)
    diag_pub.publish(
        diagnostics(node, ERROR, text, now_ns(node), reason_code=code, refused=word.refused, forged=word.total, **scans)
    )


CLOCK_SAID_EVERY_S = 5.0  # wall: refused clock edges are said at most this often, with their count


class PlantClockSource(TimeSource):
    """The node's ROS time source under sim time, with ``core.plant_clock.ClockGuard`` between it
    and ``/clock``. A refused edge is said (WARN, reason code CLOCK_REFUSED, naming who publishes
    ``/clock``) once it is known not to be the plant's: when the next frame does not confirm it,
    or an edge near the frames is taken instead. One a frame confirms (a replay over a gap in its
    history) is a jump of the plant's time, said on the console only. ``frame`` is called by the
    node with each frame's stamp before it judges the frame."""

    def __init__(self, node: Node, guard: ClockGuard, diag_pub: Any) -> None:
        super().__init__()
        self.guard = guard
        self.node, self.diag_pub = node, diag_pub
        self.said_at = -CLOCK_SAID_EVERY_S
        self.held: ClockRefusal | None = None  # the newest refused edge, not yet known to be forged
        self.unsaid = 0  # refused edges known not to be the plant's, not yet said
        self.last_refused: ClockRefusal | None = None

    def clock_callback(self, msg: ClockMsg) -> None:
        # rclpy's own subscription calls this, outside the nodes' guarded callbacks
        try:
            refusal = self.guard.edge(Time.from_msg(msg.clock).nanoseconds, time.monotonic())
            if refusal is None:
                super().clock_callback(msg)
                self._settle(confirmed=self.guard.jumped)
            else:
                self._settle(confirmed=False)  # the one refused before it: not confirmed by a frame
                self.held = refusal
        except Exception as err:  # a callback never stops the executor
            self.node.get_logger().error(f"/clock message not taken: {type(err).__name__}: {err}")

    def frame(self, stamp_ns: int) -> None:
        taken = self.guard.frame(stamp_ns)
        if taken is not None:
            super().clock_callback(ClockMsg(clock=Time(nanoseconds=taken).to_msg()))
        self._settle(confirmed=taken is not None)

    def _settle(self, *, confirmed: bool) -> None:
        """What became of the refused edge held: a jump of the plant's time, or someone else's;
        those said at most every ``CLOCK_SAID_EVERY_S``, the rest with the next word."""
        held, self.held = self.held, None
        if held is not None and confirmed:
            jump_s = held.from_clock_ns / 1e9
            self.node.get_logger().info(f"the plant clock jumped {jump_s:+.0f} s, confirmed by the plant")
        elif held is not None:
            self.unsaid, self.last_refused = self.unsaid + 1, held
        if self.unsaid and self.last_refused and time.monotonic() - self.said_at >= CLOCK_SAID_EVERY_S:
            self._say(self.last_refused)

    def _say(self, refusal: ClockRefusal) -> None:
        count, self.unsaid, self.said_at = self.unsaid, 0, time.monotonic()
        text = (
            f"{ReasonCode.CLOCK_REFUSED.text}: {count} edge{'s' if count > 1 else ''} not the plant's, the last "
            f"{refusal.from_clock_ns / 1e9:+.0f} s from this node's clock (the next scan: not behind it, at most "
            f"{self.guard.max_step_ns / 1e9:g} s past it, within {self.guard.max_lead_ns / 1e9:g} s of the frames); "
            f"{publishers_of(self.node, '/clock')}"
        )
        self.node.get_logger().warning(text)
        code, now = int(ReasonCode.CLOCK_REFUSED), now_ns(self.node)
        self.diag_pub.publish(
            diagnostics(
                self.node, WARN, text, now, reason_code=code, edge_ns=refusal.edge_ns, refused=self.guard.refused
            )
        )


def follow_plant_clock(node: Node, setup: ControllerSetup, diag_pub: Any) -> PlantClockSource:
    """Put a guarded time source (``PlantClockSource``) in place of the one rclpy gave ``node``,
    keeping the time it has, saying refusals on ``diag_pub``; under wall time it does nothing but
    pass frames by. The guard is ``setup``'s (``ClockGuard.of``). Call once."""
    given: TimeSource = node._time_source  # rclpy keeps it private; Jazzy's is what this replaces
    source = PlantClockSource(node, ClockGuard.of(setup), diag_pub)
    source._last_time_set = given._last_time_set
    given.detach_node()
    node.remove_on_set_parameters_callback(given._on_parameter_event)
    source.attach_node(node)
    source.attach_clock(node.get_clock())
    node._time_source = source
    return source


EXIT_REFUSED = 2  # a node that cannot start on its configuration; launchers must not restart it


def now_ns(node: Node) -> int:
    return int(node.get_clock().now().nanoseconds)


def configure_and_activate(node: LifecycleNode) -> None:
    """Drive a lifecycle node to active from outside it, as a launch file or lifecycle manager
    would: what the in-process launcher does, and a console script's ``main`` when the node's
    ``autostart`` parameter asks for it. Raises ConfigError when a transition fails (the node's
    log says why)."""
    for transition in (node.trigger_configure, node.trigger_activate):
        if transition() != TransitionCallbackReturn.SUCCESS:
            raise ConfigError(f"{node.get_name()}: {transition.__name__.removeprefix('trigger_')} failed (see its log)")


def run(factory: Callable[[], Node], args: list[str] | None = None) -> int:
    """The Jazzy ``main``: init, make the node (and with ``autostart``, configure and activate a
    lifecycle node; without it, a launch file or lifecycle manager drives its transitions through
    its ``change_state`` service), spin, and on Ctrl-C / SIGTERM destroy the node and shut down.
    Discovery stays on this machine unless the environment says otherwise (``nodes.discovery``)."""
    print(apply_discovery(), file=sys.stderr)
    rclpy.init(args=args if args is not None else sys.argv)
    node = None
    try:
        try:
            node = factory()
            if isinstance(node, LifecycleNode) and getattr(node, "params", {}).get("autostart", False):
                configure_and_activate(node)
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


PR_SET_PDEATHSIG = 1  # linux/prctl.h
_PRCTL = ctypes.CDLL(None, use_errno=True).prctl if sys.platform.startswith("linux") else None


def die_with_parent() -> None:
    """In a child before exec (``preexec_fn``): SIGTERM it when its parent dies, however it dies.
    A node whose supervisor was SIGKILLed would otherwise go on publishing on the domain, recording
    to disk and (the DCS bridge) commanding, with no one to stop it. Safe as a ``preexec_fn`` in
    the single-threaded parents that use it (the supervisor, the DCS bench): one C call, resolved
    before the fork."""
    if _PRCTL is not None:
        _PRCTL(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
