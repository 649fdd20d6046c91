"""``boiler-ctrl run``: compose the graph (ros2 launch is not available from PyPI wheels).

One process by default (every node on one single-threaded executor: deterministic, fastest), or
one process per node with ``--processes`` (each node's console script; a node that dies is
restarted). Ctrl-C or SIGTERM shuts every node down and closes the recording.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions

from boiler_ctrl.core import topics
from boiler_ctrl.core.config import load_config
from boiler_ctrl.core.documents import load_yaml
from boiler_ctrl.core.errors import ConfigError, RecordingError
from boiler_ctrl.core.model import load_model, resolve_catalog
from boiler_ctrl.core.paths import config_dir
from boiler_ctrl.core.tagmap import load_historian_columns, load_tag_map
from boiler_ctrl.core.topics import clean_namespace
from boiler_ctrl.io.historian_csv import CsvFormat
from boiler_ctrl.io.recording import discard_unused_recording, recording_files
from boiler_ctrl.io.signing import load_private_key
from boiler_ctrl.io.source import load_history
from boiler_ctrl.nodes.common import EXIT_REFUSED
from boiler_ctrl.nodes.parameters import check_parameters
from boiler_ctrl.nodes.sensor_replay import csv_parameters
from boiler_ctrl.nodes.source import FrameSource

SETTLE_TIMEOUT_S = 5.0  # a clean stop waits this long (wall) at most for the frames in flight
PROCESS_SETTLE_S = 1.0  # --processes: between stopping the frames' source and the controller
SOURCE_NODES = ("plant_sim", "sensor_replay", "dcs_bridge")


@dataclass(frozen=True)
class RunOptions:
    source: str  # sim | bag | csv | dcs
    models: Path
    bag: Path | None = None
    csv: Path | None = None
    days: float = 14.0
    seed: int = 1
    start_day: float = 0.0  # sim: the twin's clock starts this many days after 2026-01-01
    speed: float = 0.0
    record: Path | None = None
    mode: str = "ON"
    catalog: Path | None = None
    config: Path | None = None
    state_file: Path | None = None
    processes: bool = False
    tag_map: Path | None = None
    use_sim_time: bool = False  # dcs: the DCS side publishes /clock (running faster than real time)
    executor: str = "events"  # events | single
    stats_file: Path | None = None  # the source writes its tick statistics here
    fault: str = ""  # source: inject bad input KIND:SIGNAL:START:TICKS
    solver_fault: str = ""  # optimizer: make OSQP fail START:TICKS
    params_file: Path | None = None  # ros2 params file (default: config/graph.params.yaml)
    kill: tuple[str, int] | None = None  # --processes: SIGKILL this node once the source passed this tick
    wall_limit_s: float = 0.0  # stop after this long (0: when the source is done; dcs: until Ctrl-C)
    ticks: int = 0  # stop once this many ticks were served (decided), 0: no limit
    sign_key: Path | None = None  # the recorder signs the chain of messages with this ed25519 key
    namespace: str = ""  # every topic and service of the graph under this ROS namespace ('': none)
    # csv: how the file is written (its columns: the tag map's historian section)
    csv_format: CsvFormat = field(default_factory=CsvFormat)

    def check(self) -> None:
        """Load once here everything the nodes will load, so that a bad file is named on the
        console, and nothing is created, before any node starts. Raises BoilerCtrlError."""
        if self.executor not in ("events", "single"):
            raise ConfigError(f"--executor must be events or single, not {self.executor!r}")
        if self.source not in ("sim", "bag", "csv", "dcs"):
            raise ConfigError(f"--source must be sim, bag, csv or dcs, not {self.source!r}")
        if self.source == "bag" and self.bag is None:
            raise ConfigError("--source bag needs --bag DIR")
        if self.source == "csv" and self.csv is None:
            raise ConfigError("--source csv needs --csv FILE")
        try:
            clean_namespace(self.namespace)
        except ValueError as err:
            raise ConfigError(f"--namespace: {err}") from err
        if self.ticks < 0 or self.wall_limit_s < 0 or self.start_day < 0:
            raise ConfigError("--ticks, --wall-limit-s and --start-day must not be negative")
        if not Path(self.models).is_file():
            raise ConfigError(f"{self.models}: no such model file (make one with 'boiler-ctrl train')")
        model = load_model(Path(self.models))
        catalog = resolve_catalog(self.catalog, self.models)
        model.check_catalog(catalog, str(self.models))
        try:
            load_config(catalog, self.config)
        except ConfigError as err:
            if self.config is not None:
                raise
            raise ConfigError(
                f"{err}\n  the default configuration does not fit the catalog {catalog.source} (plant "
                f"{catalog.plant!r}): pass --config with the controller configuration written for that plant"
            ) from err
        if self.tag_map is not None:
            load_tag_map(self.tag_map, catalog.names, catalog.controllables)
        if self.source == "csv":  # read once here: a bad export is named before any node starts
            columns = load_historian_columns(self.tag_map or "", catalog.names)
            load_history(catalog, csv=self.csv, csv_format=replace(self.csv_format, columns=columns))
        load_params_file(self.params_file)
        if self.sign_key is not None:
            load_private_key(self.sign_key)
        if self.record is not None and recording_files(Path(self.record)):
            raise RecordingError(f"{self.record}: exists and is not empty; recordings are never overwritten")


@dataclass
class RunReport:
    ticks: int = 0
    ticks_per_s: float = 0.0
    rss_bytes: int = 0
    latencies_s: list[float] = field(default_factory=list)
    timeouts: int = 0
    wall_s: float = 0.0
    commands_applied: int = 0
    commands: int = 0  # published by the setpoint node
    restarts: dict[str, int] = field(default_factory=dict)


def _common(options: RunOptions) -> dict[str, Any]:
    params: dict[str, Any] = {"catalog": str(options.catalog or ""), "config": str(options.config or "")}
    return params


def load_params_file(path: Path | None) -> dict[str, dict[str, Any]]:
    """``{node: {parameter: value}}`` from a ros2 params file, every node and parameter checked
    against ``nodes.parameters``. Raises ConfigError naming the file, node and parameter."""
    default = path is None
    path = Path(path) if path is not None else config_dir() / "graph.params.yaml"
    if default and not path.is_file():
        return {}
    document = load_yaml(path, "ros2 params file", ConfigError) or {}
    where = f"{path}: not a ros2 params file ({{node: {{ros__parameters: {{name: value}}}}}})"
    if not isinstance(document, dict):
        raise ConfigError(where)
    params = {}
    for node, section in document.items():
        if (
            not isinstance(section, dict)
            or set(section) != {"ros__parameters"}
            or not isinstance(section["ros__parameters"], dict)
        ):
            raise ConfigError(f"{where}: see {node!r}")
        params[str(node)] = check_parameters(str(node), section["ros__parameters"], str(path))
    return params


def node_parameters(options: RunOptions) -> dict[str, dict[str, Any]]:
    """Parameters of every node of the graph, by node name: the params file, then the options."""
    nodes = _option_parameters(options)
    from_file = load_params_file(options.params_file)
    return {name: {**from_file.get(name, {}), **params} for name, params in nodes.items()}


def _option_parameters(options: RunOptions) -> dict[str, dict[str, Any]]:
    common = {**_common(options), "model": str(options.models)}
    sim_time = options.source in ("sim", "bag", "csv") or options.use_sim_time
    controller = {**common, "use_sim_time": sim_time}
    nodes: dict[str, dict[str, Any]] = {
        "predictor": {
            **controller,
            "state_file": str(options.state_file or default_state_file(options)),
            "source": options.source,
        },
        "optimizer": {**controller, "solver_fault": options.solver_fault},
        "setpoint": {
            **controller,
            "record_dir": str(options.record or ""),
            "mode": options.mode,
            "sign_key": str(options.sign_key or ""),
        },
    }
    source = {
        **common,
        "speed": float(options.speed),
        # predictor, optimizer, setpoint, and the recorder's own subscription when recording
        "wait_for_subscribers": 4 if options.record else 3,
        "stats_file": str(options.stats_file or ""),
        "fault": options.fault,
    }
    if options.source == "sim":
        nodes["plant_sim"] = {
            **source,
            "days": float(options.days),
            "seed": int(options.seed),
            "start_day": float(options.start_day),
        }
    elif options.source in ("bag", "csv"):
        nodes["sensor_replay"] = {
            **source,
            "bag": str(options.bag or ""),
            "csv": str(options.csv or ""),
            **csv_parameters(options.csv_format),
            "tag_map": str(options.tag_map or ""),
        }
    else:
        nodes["dcs_bridge"] = {**common, "tag_map": str(options.tag_map or ""), "use_sim_time": sim_time}
    return nodes


def default_state_file(options: RunOptions) -> str:
    """Beside the recording, so a restarted predictor resumes its compensation; none without one."""
    if options.record is None:
        return ""
    return str(Path(options.record).parent / f".{Path(options.record).name}.compensator.json")


def _overrides(params: dict[str, Any]) -> list[Parameter]:
    return [Parameter(name, value=value) for name, value in params.items()]


def build_graph(options: RunOptions, nodes: list[Node]) -> FrameSource | None:
    """Create every node in this process (rclpy must be initialised), appending each to ``nodes``
    as soon as it exists so that an interrupted start still shuts down what it made. The setpoint
    node (which opens the recording) comes after the nodes that may refuse their configuration,
    and is left configured and active."""
    from rclpy.lifecycle import TransitionCallbackReturn

    from boiler_ctrl.nodes.optimizer import OptimizerNode
    from boiler_ctrl.nodes.predictor import PredictorNode
    from boiler_ctrl.nodes.setpoint import SetpointNode

    params = node_parameters(options)
    nodes.append(OptimizerNode(parameter_overrides=_overrides(params["optimizer"])))
    nodes.append(PredictorNode(parameter_overrides=_overrides(params["predictor"])))
    setpoint = SetpointNode(parameter_overrides=_overrides(params["setpoint"]))
    nodes.append(setpoint)
    if setpoint.trigger_configure() != TransitionCallbackReturn.SUCCESS:
        raise ConfigError("setpoint node failed to configure (see its log)")
    setpoint.trigger_activate()
    source: FrameSource | None = None
    if "plant_sim" in params:
        from boiler_ctrl.nodes.plant_sim import PlantSimNode

        source = PlantSimNode(parameter_overrides=_overrides(params["plant_sim"]))
    elif "sensor_replay" in params:
        from boiler_ctrl.nodes.sensor_replay import SensorReplayNode

        source = SensorReplayNode(parameter_overrides=_overrides(params["sensor_replay"]))
    else:
        from boiler_ctrl.nodes.dcs_bridge import DcsBridgeNode

        nodes.append(DcsBridgeNode(parameter_overrides=_overrides(params["dcs_bridge"])))
    if source is not None:
        nodes.append(source)
    return source


def shutdown_graph(nodes: list[Node]) -> None:
    """Deactivate and clean up the setpoint node (closing the recording), then destroy all."""
    from boiler_ctrl.nodes.setpoint import SetpointNode

    for node in nodes:
        if isinstance(node, SetpointNode):
            try:
                node.trigger_deactivate()
                node.trigger_cleanup()
            except Exception as err:  # a half-configured node must still close its recording
                node.get_logger().warning(f"lifecycle shutdown: {err}")
        node.destroy_node()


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
    options.check()
    report = RunReport()
    started = time.monotonic()
    new_recording = options.record is not None and not Path(options.record).exists()
    nodes: list[Node] = []
    source: FrameSource | None = None
    with _interruptible() as stop:
        rclpy.init(args=namespace_args(options.namespace), signal_handler_options=SignalHandlerOptions.NO)
        try:
            source = build_graph(options, nodes)
            _spin(options, nodes, source, started, stop)
        except BaseException:
            if new_recording and options.record is not None:
                shutdown_graph(nodes)
                nodes.clear()
                discard_unused_recording(Path(options.record))
            raise
        finally:
            report.rss_bytes = rss_bytes(os.getpid())
            _collect(report, nodes, source)
            shutdown_graph(nodes)
            rclpy.try_shutdown()
            report.wall_s = time.monotonic() - started
    return report


def _spin(
    options: RunOptions, nodes: list[Node], source: FrameSource | None, started: float, stop: threading.Event
) -> None:
    # rclpy's EventsExecutor (experimental in Jazzy) halves the per-message cost of the
    # wait-set executor; --executor single keeps the classic one.
    executor = EventsExecutor() if options.executor == "events" else SingleThreadedExecutor()
    for node in nodes:
        executor.add_node(node)
    setpoint = _setpoint_of(nodes)
    assert setpoint is not None  # build_graph made it
    while rclpy.ok() and not stop.is_set():
        if source is not None and source.finished:
            break
        if options.wall_limit_s and time.monotonic() - started > options.wall_limit_s:
            break
        if options.ticks and setpoint.ticks >= options.ticks:
            break
        executor.spin_once(timeout_sec=0.1)
    _stop_cleanly(executor, nodes, setpoint)


def _stop_cleanly(executor: Any, nodes: list[Node], setpoint: Any) -> None:
    """No frame goes in any more; the frames in flight are decided and every message is recorded
    (or ``SETTLE_TIMEOUT_S`` passed, said in the log) before the graph is shut down."""
    for node in nodes:
        if hasattr(node, "stop_frames"):
            node.stop_frames()
    deadline = time.monotonic() + SETTLE_TIMEOUT_S
    while rclpy.ok() and not setpoint.settled():
        if time.monotonic() > deadline:
            setpoint.get_logger().warning(
                f"stopping after {SETTLE_TIMEOUT_S:.0f} s with the latest frame undecided or messages unrecorded"
            )
            break
        executor.spin_once(timeout_sec=0.02)
    executor.spin_once(timeout_sec=0.02)  # the last diagnostics


def _setpoint_of(nodes: list[Node]) -> Any:
    from boiler_ctrl.nodes.setpoint import SetpointNode

    return next((n for n in nodes if isinstance(n, SetpointNode)), None)


def _collect(report: RunReport, nodes: list[Node], source: FrameSource | None) -> None:
    """Ticks served and commands from the setpoint node; pacing and latency from the source."""
    setpoint = _setpoint_of(nodes)
    if setpoint is not None:
        report.ticks, report.commands = int(setpoint.ticks), int(setpoint.commands)
    if source is not None:
        stats = source.stats()
        report.ticks_per_s, report.timeouts = float(stats["ticks_per_s"]), int(stats["timeouts"])
        report.latencies_s = list(stats["latencies_s"])
        report.commands_applied = int(getattr(source, "applied_commands", 0))


def rss_bytes(pid: int) -> int:
    """Resident memory of a process (Linux /proc), 0 when unknown."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


def namespace_args(namespace: str) -> list[str]:
    """ROS arguments that put a node under ``namespace``: ``__ns`` for its relative names, and the
    time source's absolute /clock onto the unit's own clock (two units' clocks must not mix)."""
    ns = clean_namespace(namespace)
    return ["--ros-args", "-r", f"__ns:={ns}", "-r", f"/clock:={ns}/{topics.CLOCK}"] if ns else []


def _ros_args(params: dict[str, Any]) -> list[str]:
    """``--ros-args -p name:=value`` for each parameter; values are YAML, so strings are quoted
    (an unquoted ON or yes would arrive as a boolean)."""
    args = ["--ros-args"]
    for name, value in params.items():
        text = json.dumps(value) if isinstance(value, (str, bool)) else repr(value)
        args += ["-p", f"{name}:={text}"]
    return args


def run_processes(options: RunOptions, max_restarts: int = 5) -> RunReport:
    """One process per node; a node that dies is restarted (its state restored from files)."""
    options.check()
    report = RunReport()
    new_recording = options.record is not None and not Path(options.record).exists()
    params = node_parameters(options)
    scratch = Path(tempfile.mkdtemp(prefix="boiler_ctrl_run_"))
    served = scratch / "setpoint.json"
    params["setpoint"].update(autostart=True, stats_file=str(served))
    params["setpoint"]["record_append"] = True  # a restarted recorder continues the run in a new file
    for name in ("plant_sim", "sensor_replay"):
        if name in params:
            params[name]["exit_when_done"] = True
    scripts = {name: [sys.executable, "-m", f"boiler_ctrl.nodes.{name}"] for name in params}
    started = time.monotonic()
    procs: dict[str, subprocess.Popen[bytes]] = {}

    def spawn(name: str) -> None:
        procs[name] = subprocess.Popen(
            [*scripts[name], *_ros_args(params[name]), *namespace_args(options.namespace)], env=os.environ.copy()
        )

    stop = False

    def on_signal(signum: int, _frame: Any) -> None:
        nonlocal stop
        stop = True

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    source_name = next((n for n in ("plant_sim", "sensor_replay") if n in params), None)
    failed = True
    try:
        for name in ("optimizer", "predictor", "setpoint"):
            spawn(name)
        time.sleep(1.0)  # launcher only: let the controller's nodes come up before the source
        for name in params:
            if name not in procs:
                spawn(name)
        killed = False
        while not stop:
            if options.wall_limit_s and time.monotonic() - started > options.wall_limit_s:
                break
            if options.ticks and _read_json(served).get("ticks", 0) >= options.ticks:
                break
            if options.kill and not killed and _read_json(options.stats_file).get("ticks", 0) >= options.kill[1]:
                procs[options.kill[0]].send_signal(signal.SIGKILL)  # fault campaign: an abrupt crash
                killed = True
            report.rss_bytes = max(report.rss_bytes, sum(rss_bytes(p.pid) for p in procs.values() if p.poll() is None))
            stop = _watch(procs, spawn, source_name, report, max_restarts)
            time.sleep(0.1)
        failed = False
    finally:
        # the frames' side first, so the controller can decide and record what is in flight
        sources = [p for name, p in procs.items() if name in SOURCE_NODES]
        if _interrupt(sources):
            time.sleep(PROCESS_SETTLE_S)
        _interrupt([p for name, p in procs.items() if name not in SOURCE_NODES])
        for s, handler in previous.items():
            signal.signal(s, handler)
        report.wall_s = time.monotonic() - started
        report.ticks, report.commands = (int(_read_json(served).get(k, 0)) for k in ("ticks", "commands"))
        stats = _read_json(options.stats_file)
        if stats and not stats.get("running"):
            report.ticks_per_s, report.timeouts = float(stats["ticks_per_s"]), int(stats["timeouts"])
            report.latencies_s = list(stats["latencies_s"])
        shutil.rmtree(scratch, ignore_errors=True)
        if failed and new_recording and options.record is not None:
            discard_unused_recording(Path(options.record))
    return report


def _interrupt(procs: list[subprocess.Popen[bytes]]) -> bool:
    """SIGINT each running process and wait for it (killed after 10 s); True if any was running."""
    running = [p for p in procs if p.poll() is None]
    for proc in running:
        proc.send_signal(signal.SIGINT)
    for proc in procs:
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
    return bool(running)


def _watch(
    procs: dict[str, subprocess.Popen[bytes]],
    spawn: Any,
    source_name: str | None,
    report: RunReport,
    max_restarts: int,
) -> bool:
    """Restart what died; True when the source finished. Raises ConfigError for a node that
    refused its configuration (exit 2) or keeps dying."""
    for name, proc in list(procs.items()):
        code = proc.poll()
        if code is None:
            continue
        if name == source_name and code == 0:
            return True
        if code == EXIT_REFUSED:
            raise ConfigError(f"node {name} refused to start on its configuration (see its message); not restarted")
        if report.restarts.get(name, 0) >= max_restarts:
            raise ConfigError(f"node {name} keeps dying (exit {code}); gave up after {max_restarts} restarts")
        report.restarts[name] = report.restarts.get(name, 0) + 1
        print(f"boiler-ctrl run: node {name} exited with {code}; restarting", file=sys.stderr)
        spawn(name)
    return False


def _read_json(path: Path | str | None) -> dict[str, Any]:
    """A small JSON file another process writes now and then ({} when absent or half-written)."""
    try:
        return dict(json.loads(Path(path).read_text())) if path else {}
    except (OSError, ValueError):
        return {}
