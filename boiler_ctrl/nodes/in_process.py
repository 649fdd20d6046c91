"""The graph in this process: every node on one executor (rclpy's EventsExecutor by default).

The nodes are made from the run's prepared records (the setup and history loaded once), the
lifecycle nodes (recorder, setpoint) configured and activated from here. A run ends when the
source is done, ``ticks`` were served, the wall limit passed, or on Ctrl-C / SIGTERM; it then
stops in order: no frame goes in any more, the frames in flight are decided and recorded, the
lifecycle nodes are deactivated and cleaned up (the recording closes), and the rest destroyed.
"""

from __future__ import annotations

import gc
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions

from boiler_ctrl.core import topics
from boiler_ctrl.core.pace import pace_of
from boiler_ctrl.io.recording import discard_unused_recording
from boiler_ctrl.nodes.common import configure_and_activate
from boiler_ctrl.nodes.occupancy import refuse_if_occupied
from boiler_ctrl.nodes.optimizer import OptimizerNode
from boiler_ctrl.nodes.options import PreparedRun, RunOptions, RunReport, namespace_args, rss_bytes
from boiler_ctrl.nodes.predictor import PredictorNode
from boiler_ctrl.nodes.recorder import RecorderNode
from boiler_ctrl.nodes.setpoint import SetpointNode
from boiler_ctrl.nodes.source import FrameSource

SETTLE_TIMEOUT_S = 5.0  # a clean stop waits this long (wall) at most for the frames in flight


class Graph:
    """The nodes of one run in this process, in the order they were made."""

    def __init__(self) -> None:
        self.nodes: list[Node] = []
        self.source: FrameSource | None = None
        self.setpoint: SetpointNode | None = None
        self.recorder: RecorderNode | None = None
        self.bridge: Any = None  # the DCS bridge, when the source is a DCS

    def add(self, node: Node) -> None:
        self.nodes.append(node)

    def settled(self) -> bool:
        """The latest frame decided, and everything the setpoint node sent recorded."""
        setpoint, recorder = self.setpoint, self.recorder
        if setpoint is None:
            return True
        if not setpoint.settled():
            return False
        return (
            recorder is None
            or bool(recorder.failure)
            or (
                recorder.settled()
                and recorder.recorded[topics.DECISION] >= setpoint.decisions
                and recorder.latest_decided_ns >= setpoint.latest_decided_ns
            )
        )


def _overrides(params: dict[str, Any]) -> list[Parameter]:
    return [Parameter(name, value=value) for name, value in params.items()]


def build_graph(prepared: PreparedRun, graph: Graph) -> None:
    """Create every node in this process (rclpy must be initialised), adding each to ``graph`` as
    soon as it exists so that an interrupted start still shuts down what it made. The lifecycle
    nodes come after the nodes that may refuse their configuration, and the recorder before the
    setpoint node, so that the first mode announcement is recorded. The command keys go to the
    controller's nodes (private: they sign their links and commands) and to what checks its
    commands (public) as objects."""
    params, setup, keys = prepared.parameters, prepared.setup, prepared.command_keys
    private, public = (keys.private, keys.public) if keys is not None else (None, None)
    graph.add(OptimizerNode(setup, private, parameter_overrides=_overrides(params["optimizer"])))
    graph.add(PredictorNode(setup, private, parameter_overrides=_overrides(params["predictor"])))
    if "recorder" in params:
        graph.recorder = RecorderNode(setup, parameter_overrides=_overrides(params["recorder"]))
        graph.add(graph.recorder)
        configure_and_activate(graph.recorder)
    graph.setpoint = SetpointNode(setup, private, parameter_overrides=_overrides(params["setpoint"]))
    graph.add(graph.setpoint)
    configure_and_activate(graph.setpoint)
    if "plant_sim" in params:
        from boiler_ctrl.nodes.plant_sim import PlantSimNode

        graph.source = PlantSimNode(public, parameter_overrides=_overrides(params["plant_sim"]))
    elif "sensor_replay" in params:
        from boiler_ctrl.nodes.sensor_replay import SensorReplayNode

        graph.source = SensorReplayNode(prepared.history, parameter_overrides=_overrides(params["sensor_replay"]))
    else:
        from boiler_ctrl.nodes.dcs_bridge import DcsBridgeNode

        graph.bridge = DcsBridgeNode(setup, public, parameter_overrides=_overrides(params["dcs_bridge"]))
        graph.add(graph.bridge)
    if graph.source is not None:
        graph.add(graph.source)


def shutdown_graph(graph: Graph) -> None:
    """Deactivate and clean up the lifecycle nodes (the setpoint node first, then the recorder,
    closing the recording), then destroy all."""
    for node in (graph.setpoint, graph.recorder):
        if node is None:
            continue
        try:
            node.trigger_deactivate()
            node.trigger_cleanup()
        except Exception as err:  # a half-configured node must still close its recording
            node.get_logger().warning(f"lifecycle shutdown: {err}")
    for node in graph.nodes:
        node.destroy_node()
    graph.nodes.clear()
    graph.setpoint = graph.recorder = graph.source = graph.bridge = None


@contextmanager
def _interruptible() -> Iterator[threading.Event]:
    """SIGINT and SIGTERM set the event this yields, instead of rclpy shutting its context down:
    the spin loop sees it and the graph shuts down in order while its context is still valid (no
    lifecycle or rosout warnings). Not an exception: raised while the executor is inside C++ it
    would surface as pybind11's RuntimeError."""
    stop = threading.Event()
    previous = {s: signal.signal(s, lambda _signum, _frame: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stop
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def run_in_process(options: RunOptions) -> RunReport:
    """Run the graph in this process until the source is done, ``ticks`` were served, the wall
    limit passed, or Ctrl-C. Raises BoilerCtrlError when it cannot start (nothing left behind)."""
    prepared = options.prepare()
    report = RunReport(tick_wall_s=prepared.tick_wall_s, speed=options.speed)
    started = time.monotonic()
    new_recording = options.record is not None and not Path(options.record).exists()
    graph = Graph()
    with _interruptible() as stop:
        rclpy.init(args=namespace_args(options.namespace), signal_handler_options=SignalHandlerOptions.NO)
        try:
            if options.source == "dcs":  # a plant's graph: never beside another controller
                refuse_if_occupied(options.namespace)
            if prepared.command_keys is not None and prepared.command_keys.ephemeral and options.source == "dcs":
                print(
                    "boiler-ctrl run: the command keys were made for this run; a DCS side cannot check the "
                    "signed command (dcs/out/command) without the public key: pass --command-key",
                    file=sys.stderr,
                )
            build_graph(prepared, graph)
            _spin(options, graph, started, stop, prepared.tick_wall_s)
        except BaseException:
            if new_recording and options.record is not None:
                shutdown_graph(graph)
                discard_unused_recording(Path(options.record))
            raise
        finally:
            report.rss_bytes = rss_bytes(os.getpid())
            _collect(report, graph)
            shutdown_graph(graph)
            # a destroyed lifecycle node lives on in reference cycles, and its participant goes on
            # listing it: the next graph in this process would see a second node of its name
            gc.collect()
            rclpy.try_shutdown()
            report.wall_s = time.monotonic() - started
    return report


class PaceWatch:
    """Says once, on the console, when a paced source sends frames faster than the graph decides
    them (``core.pace``): as soon as a frame after the warm-up is decided later than a tick's wall
    time."""

    def __init__(self, tick_wall_s: float, speed: float) -> None:
        self.tick_wall_s, self.speed = tick_wall_s, speed
        self.seen = 0
        self.said = tick_wall_s <= 0  # lockstep: nothing to say

    def check(self, latencies_s: list[float]) -> None:
        if self.said or len(latencies_s) == self.seen:
            return
        self.seen = len(latencies_s)
        pace = pace_of(self.tick_wall_s, self.speed, latencies_s)
        if pace.too_fast:
            print(f"boiler-ctrl run: warning: frames are decided late: {pace.describe()}", file=sys.stderr)
            self.said = True


def _spin(options: RunOptions, graph: Graph, started: float, stop: threading.Event, tick_wall_s: float) -> None:
    # rclpy's EventsExecutor (experimental in Jazzy) halves the per-message cost of the
    # wait-set executor; --executor single keeps the classic one.
    executor = EventsExecutor() if options.executor == "events" else SingleThreadedExecutor()
    for node in graph.nodes:
        executor.add_node(node)
    setpoint = graph.setpoint
    assert setpoint is not None  # build_graph made it
    pace = PaceWatch(tick_wall_s, options.speed)
    while rclpy.ok() and not stop.is_set():
        if graph.source is not None and graph.source.finished:
            break
        if graph.source is not None:
            pace.check(graph.source.latencies_s)
        if options.wall_limit_s and time.monotonic() - started > options.wall_limit_s:
            break
        if options.ticks and setpoint.ticks >= options.ticks:
            break
        executor.spin_once(timeout_sec=0.1)
    _stop_cleanly(executor, graph)
    executor.shutdown()


def _stop_cleanly(executor: Any, graph: Graph) -> None:
    """No frame goes in any more; the frames in flight are decided and every message is recorded
    (or ``SETTLE_TIMEOUT_S`` passed, said in the log) before the graph is shut down."""
    for node in graph.nodes:
        if hasattr(node, "stop_frames"):
            node.stop_frames()
    deadline = time.monotonic() + SETTLE_TIMEOUT_S
    while rclpy.ok() and not graph.settled():
        if time.monotonic() > deadline:
            assert graph.setpoint is not None
            graph.setpoint.get_logger().warning(
                f"stopping after {SETTLE_TIMEOUT_S:.0f} s with the latest frame undecided or messages unrecorded"
            )
            break
        executor.spin_once(timeout_sec=0.02)
    executor.spin_once(timeout_sec=0.02)  # the last diagnostics


def _collect(report: RunReport, graph: Graph) -> None:
    """Ticks served and commands from the setpoint node; pacing and latency from the source; what
    the bridge forwarded and refused; the cost of signing and checking each command."""
    if graph.setpoint is not None:
        report.ticks, report.commands = int(graph.setpoint.ticks), int(graph.setpoint.commands)
        report.sign_s = list(graph.setpoint.sign_s)
    checker = graph.bridge if graph.bridge is not None else graph.source
    report.verify_s = list(getattr(checker, "verify_s", []))
    if graph.bridge is not None:
        report.bridge = dict(graph.bridge.stats())
    if graph.source is not None:
        stats = graph.source.stats()
        report.ticks_per_s, report.timeouts = float(stats["ticks_per_s"]), int(stats["timeouts"])
        report.latencies_s = list(stats["latencies_s"])
        report.commands_applied = int(getattr(graph.source, "applied_commands", 0))
