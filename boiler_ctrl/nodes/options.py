"""What ``boiler-ctrl run`` is asked to start, checked before anything starts: pure Python, no ROS.

:class:`RunOptions` are the run's options; :meth:`RunOptions.prepare` checks them and loads every
file the nodes will use once (a bad one is named on the console, and nothing is created, before
any node starts) into a :class:`PreparedRun`: the controller's setup, the history a replay
plays, and each node's parameters (the params file with the options laid over it). The in-process
runner hands the loaded records to the nodes it makes; the supervisor passes the parameters to
one process per node.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from boiler_ctrl.core import topics
from boiler_ctrl.core.documents import load_yaml
from boiler_ctrl.core.errors import ConfigError, RecordingError
from boiler_ctrl.core.history import PlantHistory, iso_from_ns
from boiler_ctrl.core.paths import config_dir
from boiler_ctrl.core.setup import ControllerSetup, load_setup
from boiler_ctrl.core.tagmap import load_historian_columns, load_tag_map
from boiler_ctrl.core.topics import clean_namespace
from boiler_ctrl.io.historian_csv import CsvFormat
from boiler_ctrl.io.recording import COMPENSATOR_STATE, recording_files
from boiler_ctrl.io.signing import load_private_key
from boiler_ctrl.io.source import load_history
from boiler_ctrl.nodes.parameters import check_parameters, csv_parameters

SOURCES = ("sim", "bag", "csv", "dcs")
EXECUTORS = ("events", "single")
SOURCE_NODES = ("plant_sim", "sensor_replay", "dcs_bridge")
CONTROLLER_NODES = ("optimizer", "predictor", "setpoint")  # started in this order, before the source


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
    mode: str = "ADVISORY"  # as the command line: the controller starts without commanding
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

    def prepare(self) -> PreparedRun:
        """Check the options and load once everything the nodes will load. Raises BoilerCtrlError
        naming the option or file."""
        self._check_values()
        setup = load_setup(self.models, self.catalog, self.config)
        catalog = setup.catalog
        if self.tag_map is not None:
            load_tag_map(self.tag_map, catalog.names, catalog.controllables)
        history = None
        if self.source in ("bag", "csv"):  # read once here: a bad export is named before any node starts
            columns = load_historian_columns(self.tag_map or "", catalog.names)
            fmt = replace(self.csv_format, columns=columns)
            history = load_history(catalog, bag=self.bag, csv=self.csv, csv_format=fmt)
        if self.sign_key is not None:
            load_private_key(self.sign_key)
        if self.record is not None and recording_files(Path(self.record)):
            raise RecordingError(f"{self.record}: exists and is not empty; recordings are never overwritten")
        return PreparedRun(self, setup, history, node_parameters(self))

    def _check_values(self) -> None:
        if self.executor not in EXECUTORS:
            raise ConfigError(f"--executor must be events or single, not {self.executor!r}")
        if self.source not in SOURCES:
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


@dataclass(frozen=True)
class PreparedRun:
    """A run's options with everything loaded and checked: the controller's setup, the history a
    replay plays (None for other sources) and each node's parameters, by node name."""

    options: RunOptions
    setup: ControllerSetup
    history: PlantHistory | None
    parameters: dict[str, dict[str, Any]]

    @property
    def source_node(self) -> str:
        return next(name for name in SOURCE_NODES if name in self.parameters)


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
    common: dict[str, Any] = {
        "catalog": str(options.catalog or ""),
        "config": str(options.config or ""),
        "model": str(options.models),
    }
    sim_time = options.source in ("sim", "bag", "csv") or options.use_sim_time
    controller = {**common, "use_sim_time": sim_time}
    nodes: dict[str, dict[str, Any]] = {
        "predictor": {
            **controller,
            "state_file": str(options.state_file or default_state_file(options)),
            "run": run_name(options),
            "source": options.source,
        },
        "optimizer": {**controller, "solver_fault": options.solver_fault},
        "setpoint": {**controller, "mode": options.mode},
    }
    if options.record is not None:
        nodes["recorder"] = {**controller, "record_dir": str(options.record), "sign_key": str(options.sign_key or "")}
    source = {
        "catalog": common["catalog"],
        "model": common["model"],
        "speed": float(options.speed),
        # predictor, optimizer, setpoint, and the recorder when recording
        "wait_for_subscribers": len(CONTROLLER_NODES) + ("recorder" in nodes),
        "wait_for_recorder": "recorder" in nodes,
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
        nodes["dcs_bridge"] = {
            "catalog": common["catalog"],
            "model": common["model"],
            "tag_map": str(options.tag_map or ""),
            "use_sim_time": sim_time,
        }
    return nodes


def default_state_file(options: RunOptions) -> str:
    """In the recording's own folder, so a restarted predictor resumes its compensation and a
    state never outlives its run (a folder deleted takes it along; a new run under the same name
    cannot find it); none without a recording."""
    if options.record is None:
        return ""
    return str(Path(options.record) / COMPENSATOR_STATE)


def run_name(options: RunOptions) -> str:
    """What the compensator state names as its run: the recording and when the run was started
    (a name used again is another run)."""
    return f"{Path(options.record).name if options.record else 'unrecorded'} started {iso_from_ns(time.time_ns())}"


def namespace_args(namespace: str) -> list[str]:
    """ROS arguments that put a node under ``namespace``: ``__ns`` for its relative names, and the
    time source's absolute /clock onto the unit's own clock (two units' clocks must not mix)."""
    ns = clean_namespace(namespace)
    return ["--ros-args", "-r", f"__ns:={ns}", "-r", f"/clock:={ns}/{topics.CLOCK}"] if ns else []


def ros_args(params: dict[str, Any]) -> list[str]:
    """``--ros-args -p name:=value`` for each parameter; values are YAML, so strings are quoted
    (an unquoted ON or yes would arrive as a boolean)."""
    args = ["--ros-args"]
    for name, value in params.items():
        text = json.dumps(value) if isinstance(value, (str, bool)) else repr(value)
        args += ["-p", f"{name}:={text}"]
    return args


def rss_bytes(pid: int) -> int:
    """Resident memory of a process (Linux /proc), 0 when unknown."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0
