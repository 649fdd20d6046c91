"""``boiler-ctrl run``: compose the graph (ros2 launch is not available from PyPI wheels).

One process by default (every node on one single-threaded executor: deterministic, fastest), or
one process per node with ``--processes`` (each node's console script; a node that dies is
restarted). Ctrl-C or SIGTERM shuts every node down and closes the recording.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import rclpy
import yaml
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from boiler_ctrl.core.errors import ConfigError
from boiler_ctrl.core.paths import config_dir
from boiler_ctrl.nodes.common import EXIT_REFUSED
from boiler_ctrl.nodes.source import FrameSource


@dataclass(frozen=True)
class RunOptions:
    source: str  # sim | bag | csv | dcs
    models: Path
    bag: Path | None = None
    csv: Path | None = None
    days: float = 14.0
    seed: int = 1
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

    def check(self) -> None:
        if self.executor not in ("events", "single"):
            raise ConfigError(f"--executor must be events or single, not {self.executor!r}")
        if self.source not in ("sim", "bag", "csv", "dcs"):
            raise ConfigError(f"--source must be sim, bag, csv or dcs, not {self.source!r}")
        if self.source == "bag" and self.bag is None:
            raise ConfigError("--source bag needs --bag DIR")
        if self.source == "csv" and self.csv is None:
            raise ConfigError("--source csv needs --csv FILE")
        if not Path(self.models).is_file():
            raise ConfigError(f"{self.models}: no such model file (make one with 'boiler-ctrl train')")


@dataclass
class RunReport:
    ticks: int = 0
    ticks_per_s: float = 0.0
    rss_bytes: int = 0
    latencies_s: list[float] = field(default_factory=list)
    timeouts: int = 0
    wall_s: float = 0.0
    commands_applied: int = 0
    restarts: dict[str, int] = field(default_factory=dict)


def _common(options: RunOptions) -> dict[str, Any]:
    params: dict[str, Any] = {"catalog": str(options.catalog or ""), "config": str(options.config or "")}
    return params


def load_params_file(path: Path | None) -> dict[str, dict[str, Any]]:
    """``{node: {parameter: value}}`` from a ros2 params file. Raises ConfigError naming the file."""
    path = Path(path) if path is not None else config_dir() / "graph.params.yaml"
    if not path.is_file():
        return {}
    try:
        document = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
        return {str(node): dict(section.get("ros__parameters") or {}) for node, section in document.items()}
    except (yaml.YAMLError, AttributeError) as err:
        raise ConfigError(f"{path}: not a ros2 params file ({err})") from err


def node_parameters(options: RunOptions) -> dict[str, dict[str, Any]]:
    """Parameters of every node of the graph, by node name: the params file, then the options."""
    nodes = _option_parameters(options)
    from_file = load_params_file(options.params_file)
    return {name: {**from_file.get(name, {}), **params} for name, params in nodes.items()}


def _option_parameters(options: RunOptions) -> dict[str, dict[str, Any]]:
    common = _common(options)
    sim_time = options.source in ("sim", "bag", "csv") or options.use_sim_time
    controller = {**common, "model": str(options.models), "use_sim_time": sim_time}
    nodes: dict[str, dict[str, Any]] = {
        "predictor": {**controller, "state_file": str(options.state_file or default_state_file(options))},
        "optimizer": {**controller, "solver_fault": options.solver_fault},
        "setpoint": {**controller, "record_dir": str(options.record or ""), "mode": options.mode},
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
        nodes["plant_sim"] = {**source, "days": float(options.days), "seed": int(options.seed)}
    elif options.source in ("bag", "csv"):
        nodes["sensor_replay"] = {**source, "bag": str(options.bag or ""), "csv": str(options.csv or "")}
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
    node is left configured and active."""
    from rclpy.lifecycle import TransitionCallbackReturn

    from boiler_ctrl.nodes.optimizer import OptimizerNode
    from boiler_ctrl.nodes.predictor import PredictorNode
    from boiler_ctrl.nodes.setpoint import SetpointNode

    params = node_parameters(options)
    setpoint = SetpointNode(parameter_overrides=_overrides(params["setpoint"]))
    nodes.append(setpoint)
    if setpoint.trigger_configure() != TransitionCallbackReturn.SUCCESS:
        raise ConfigError("setpoint node failed to configure (see its log)")
    setpoint.trigger_activate()
    nodes.append(OptimizerNode(parameter_overrides=_overrides(params["optimizer"])))
    nodes.append(PredictorNode(parameter_overrides=_overrides(params["predictor"])))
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


def run_in_process(options: RunOptions) -> RunReport:
    options.check()
    report = RunReport()
    started = time.monotonic()
    rclpy.init(args=[])
    nodes: list[Node] = []
    source: FrameSource | None = None
    try:
        source = build_graph(options, nodes)
        # rclpy's EventsExecutor (experimental in Jazzy) halves the per-message cost of the
        # wait-set executor; --executor single keeps the classic one.
        executor = EventsExecutor() if options.executor == "events" else SingleThreadedExecutor()
        for node in nodes:
            executor.add_node(node)
        while rclpy.ok():
            if source is not None and source.finished:
                break
            if options.wall_limit_s and time.monotonic() - started > options.wall_limit_s:
                break
            executor.spin_once(timeout_sec=0.1)
        drain_until = time.monotonic() + 0.3  # let the last tick's messages reach the recorder
        while rclpy.ok() and time.monotonic() < drain_until:
            executor.spin_once(timeout_sec=0.02)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        report.rss_bytes = rss_bytes(os.getpid())
        if source is not None:
            stats = source.stats()
            report.ticks, report.ticks_per_s, report.timeouts = (
                int(stats["ticks"]),
                float(stats["ticks_per_s"]),
                int(stats["timeouts"]),
            )
            report.latencies_s = list(stats["latencies_s"])
            report.commands_applied = int(getattr(source, "applied_commands", 0))
        shutdown_graph(nodes)
        rclpy.try_shutdown()
        report.wall_s = time.monotonic() - started
    return report


def _source_ticks(stats_file: Path | None) -> int:
    """How far the source got, from the progress it writes every 10 ticks (0 when unknown)."""
    try:
        return int(json.loads(Path(stats_file).read_text())["ticks"]) if stats_file else 0
    except (OSError, ValueError, KeyError):
        return 0


def rss_bytes(pid: int) -> int:
    """Resident memory of a process (Linux /proc), 0 when unknown."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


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
    params = node_parameters(options)
    params["setpoint"]["autostart"] = True
    params["setpoint"]["record_append"] = True  # a restarted recorder continues the run in a new file
    for name in ("plant_sim", "sensor_replay"):
        if name in params:
            params[name]["exit_when_done"] = True
    scripts = {name: [sys.executable, "-m", f"boiler_ctrl.nodes.{name}"] for name in params}
    started = time.monotonic()
    procs: dict[str, subprocess.Popen[bytes]] = {}

    def spawn(name: str) -> None:
        procs[name] = subprocess.Popen([*scripts[name], *_ros_args(params[name])], env=os.environ.copy())

    stop = False

    def on_signal(signum: int, _frame: Any) -> None:
        nonlocal stop
        stop = True

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    source_name = next((n for n in ("plant_sim", "sensor_replay") if n in params), None)
    try:
        for name in ("setpoint", "optimizer", "predictor"):
            spawn(name)
        time.sleep(1.0)  # launcher only: let the controller's nodes come up before the source
        for name in params:
            if name not in procs:
                spawn(name)
        killed = False
        while not stop:
            if options.wall_limit_s and time.monotonic() - started > options.wall_limit_s:
                break
            if options.kill and not killed and _source_ticks(options.stats_file) >= options.kill[1]:
                procs[options.kill[0]].send_signal(signal.SIGKILL)  # fault campaign: an abrupt crash
                killed = True
            report.rss_bytes = max(report.rss_bytes, sum(rss_bytes(p.pid) for p in procs.values() if p.poll() is None))
            for name, proc in list(procs.items()):
                code = proc.poll()
                if code is None:
                    continue
                if name == source_name and code == 0:
                    stop = True
                    break
                if code == EXIT_REFUSED:
                    raise ConfigError(
                        f"node {name} refused to start on its configuration (see its message); not restarted"
                    )
                if report.restarts.get(name, 0) >= max_restarts:
                    raise ConfigError(f"node {name} keeps dying (exit {code}); gave up after {max_restarts} restarts")
                report.restarts[name] = report.restarts.get(name, 0) + 1
                print(f"boiler-ctrl run: node {name} exited with {code}; restarting", file=sys.stderr)
                spawn(name)
            time.sleep(0.1)
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        for proc in procs.values():
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
        for s, handler in previous.items():
            signal.signal(s, handler)
        report.wall_s = time.monotonic() - started
        if options.stats_file and Path(options.stats_file).is_file():
            stats = json.loads(Path(options.stats_file).read_text())
            if not stats.get("running"):
                report.ticks, report.ticks_per_s = int(stats["ticks"]), float(stats["ticks_per_s"])
                report.latencies_s, report.timeouts = list(stats["latencies_s"]), int(stats["timeouts"])
    return report
