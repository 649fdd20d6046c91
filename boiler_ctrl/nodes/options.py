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
import re
import sys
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
from boiler_ctrl.io.command_keys import HOW_TO_MAKE, CommandKeys, ephemeral_keys, load_command_keys
from boiler_ctrl.io.historian_csv import CsvFormat
from boiler_ctrl.io.recording import COMPENSATOR_STATE, recording_files
from boiler_ctrl.io.signing import load_private_key
from boiler_ctrl.io.source import load_history
from boiler_ctrl.nodes.parameters import NODE_PARAMETERS, check_parameters, csv_parameters, parameter_table

SOURCES = ("sim", "bag", "csv", "dcs")
EXECUTORS = ("events", "single")
SOURCE_NODES = ("plant_sim", "sensor_replay", "dcs_bridge")
CONTROLLER_NODES = ("optimizer", "predictor", "setpoint")  # started in this order, before the source
COMMANDING_MODES = ("ON", "IDENTIFY")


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
    command_key: Path | None = None  # the setpoint node signs every command with this ed25519 key (keygen --commands)
    namespace: str = ""  # every topic and service of the graph under this ROS namespace ('': none)
    # csv: how the file is written (its columns: the tag map's historian section)
    csv_format: CsvFormat = field(default_factory=CsvFormat)

    def prepare(self) -> PreparedRun:
        """Check the options and load once everything the nodes will load. Raises BoilerCtrlError
        naming the option or file."""
        self._check_values()
        entries = load_params_file(self.params_file)
        keys = self.command_keys()
        parameters = node_parameters(self, entries, keys)
        setup = load_setup(self.models, *_controller_files(parameters))
        catalog = setup.catalog
        tag_map = next((parameters[n].get("tag_map", "") for n in SOURCE_NODES if n in parameters), "")
        if tag_map:
            load_tag_map(tag_map, catalog.names, catalog.controllables)
        history = None
        if self.source in ("bag", "csv"):  # read once here: a bad export is named before any node starts
            columns = load_historian_columns(tag_map, catalog.names)
            fmt = replace(self.csv_format, columns=columns)
            history = load_history(catalog, bag=self.bag, csv=self.csv, csv_format=fmt)
        sign_key = parameters.get("recorder", {}).get("sign_key", "")
        if sign_key:
            load_private_key(sign_key)
        if self.record is not None and recording_files(Path(self.record)):
            raise RecordingError(f"{self.record}: exists and is not empty; recordings are never overwritten")
        for warning in unmatched_keys(entries, self.namespace, list(parameters)):  # said before anything starts
            print(
                f"boiler-ctrl run: warning: {self.params_file or 'config/graph.params.yaml'}: {warning}",
                file=sys.stderr,
            )
        return PreparedRun(self, setup, history, parameters, keys)

    def command_keys(self) -> CommandKeys | None:
        """The keys every command is signed and checked with: from ``command_key``, else made for
        this run in one process. A graph of several processes commands only with keys from files
        (its nodes cannot share one made here). Raises ConfigError saying how to make them."""
        if self.command_key is not None:
            return load_command_keys(self.command_key)
        if not self.processes:
            return ephemeral_keys()
        if self.mode.upper() in COMMANDING_MODES:
            raise ConfigError(
                f"--mode {self.mode.upper()} with --processes needs command keys: the setpoint node signs every "
                f"command and the {'DCS bridge' if self.source == 'dcs' else 'twin'} checks it; {HOW_TO_MAKE}"
            )
        return None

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
    command_keys: CommandKeys | None = None  # None: nothing can command (--processes without keys)

    @property
    def source_node(self) -> str:
        return next(name for name in SOURCE_NODES if name in self.parameters)

    @property
    def tick_wall_s(self) -> float:
        """Wall seconds between the frames of a paced twin or replay (0: lockstep, or the DCS's pace)."""
        speed = self.options.speed
        return self.setup.catalog.tick_s / speed if speed > 0 and self.options.source != "dcs" else 0.0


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
    tick_wall_s: float = 0.0  # a paced source's wall seconds between frames (0: lockstep or DCS)
    speed: float = 0.0
    bridge: dict[str, int] = field(default_factory=dict)  # the DCS bridge's forwarded, refused, late
    sign_s: list[float] = field(default_factory=list)  # per command, wall seconds to sign it (in process)
    verify_s: list[float] = field(default_factory=list)  # per command, wall seconds to verify it (in process)


NAME_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


@dataclass(frozen=True)
class ParamsEntry:
    """One node key of a ros2 params file and its parameters (nested names joined with '.')."""

    key: str  # as written: /**, /**/predictor, /unit2/predictor, predictor, ...
    pattern: re.Pattern[str]  # the fully qualified node names it applies to
    node: str  # the node name it names, or '' for a wildcard (*, **)
    parameters: dict[str, Any]

    def applies_to(self, fqn: str) -> bool:
        return self.pattern.fullmatch(fqn) is not None


def node_key_pattern(key: str, where: str) -> tuple[re.Pattern[str], str]:
    """The fully qualified node names a params-file key applies to, as rcl reads it: a key without
    a leading '/' is taken from the root (``predictor`` is ``/predictor``), ``*`` stands for one
    name token and ``**`` for any number; ``/unit*`` or a trailing '/' rcl refuses, and so does
    this. Also the node name the key ends in ('' for a wildcard). Raises ConfigError."""
    tokens = key.strip().lstrip("/").split("/")
    regex = ""
    for token in tokens:
        if token == "**":
            regex += "(?:/[^/]+)*"
        elif token == "*":
            regex += "/[^/]+"
        elif NAME_TOKEN.fullmatch(token):
            regex += "/" + re.escape(token)
        else:
            raise ConfigError(
                f"{where}: node key {key!r} is not a ROS node name: each part must be a name "
                "(letters, digits, '_'), '*' (one part) or '**' (any number of parts)"
            )
    last = tokens[-1]
    return re.compile(regex), "" if last in ("*", "**") else last


def _flatten(values: dict[Any, Any], prefix: str = "") -> dict[str, Any]:
    """Nested parameter maps as ROS names them (``a: {b: 1}`` is parameter ``a.b``)."""
    flat: dict[str, Any] = {}
    for name, value in values.items():
        if isinstance(value, dict):
            flat.update(_flatten(value, f"{prefix}{name}."))
        else:
            flat[f"{prefix}{name}"] = value
    return flat


def load_params_file(path: Path | None) -> tuple[ParamsEntry, ...]:
    """The node keys of a ros2 params file, in the file's order (the order rclpy applies them in),
    each checked: its key is a node name or a pattern rcl accepts; a key that names a node names
    one of the graph's; each parameter belongs to a node the key can apply to and has that node's
    type and range. Raises ConfigError naming the file, key and parameter."""
    default = path is None
    path = Path(path) if path is not None else config_dir() / "graph.params.yaml"
    if default and not path.is_file():
        return ()
    document = load_yaml(path, "ros2 params file", ConfigError) or {}
    where = f"{path}: not a ros2 params file ({{node: {{ros__parameters: {{name: value}}}}}})"
    if not isinstance(document, dict):
        raise ConfigError(where)
    entries = []
    for key, section in document.items():
        if (
            not isinstance(section, dict)
            or set(section) != {"ros__parameters"}
            or not isinstance(section["ros__parameters"], dict)
        ):
            raise ConfigError(f"{where}: see {key!r}")
        pattern, node = node_key_pattern(str(key), str(path))
        values = _flatten(section["ros__parameters"])
        if node:
            check_parameters(node, values, f"{path}: {key}")
        else:  # under a wildcard each node takes the parameters it has, as rclpy does
            tables = {name: {p.name for p in parameter_table(name)} for name in NODE_PARAMETERS}
            for name, known in tables.items():
                check_parameters(name, {k: v for k, v in values.items() if k in known}, f"{path}: {key}")
            unknown = sorted(set(values).difference(*tables.values()))
            if unknown:
                raise ConfigError(f"{path}: {key}: no node of the graph has parameter {unknown[0]!r}")
        entries.append(ParamsEntry(str(key), pattern, node, values))
    return tuple(entries)


def resolve_parameters(entries: tuple[ParamsEntry, ...], fqn: str) -> dict[str, Any]:
    """What rclpy applies to the node whose fully qualified name is ``fqn`` (``/unit2/predictor``):
    every entry whose key matches it, in the file's order, a later one overriding an earlier one
    (no key is more specific than another: ``/**`` after ``/unit2/predictor`` wins)."""
    resolved: dict[str, Any] = {}
    for entry in entries:
        if entry.applies_to(fqn):
            resolved.update(entry.parameters)
    return resolved


def _controller_files(parameters: dict[str, dict[str, Any]]) -> tuple[str | None, str | None]:
    """The catalog and configuration the controller's nodes are given (the options, else the
    params file): one setup is loaded for all of them, so they must agree."""
    controller = [name for name in (*CONTROLLER_NODES, "recorder") if name in parameters]
    files = []
    for what in ("catalog", "config"):
        given = {name: parameters[name].get(what, "") for name in controller}
        if len(set(given.values())) > 1:
            raise ConfigError(f"the controller's nodes are given different {what} files: {given}")
        files.append(next(iter(given.values())) or None)
    return files[0], files[1]


def node_fqn(namespace: str, node: str) -> str:
    return f"{clean_namespace(namespace)}/{node}"


def parameters_from_file(entries: tuple[ParamsEntry, ...], namespace: str, node: str) -> dict[str, Any]:
    """The params file's values for one node of the graph under ``namespace``: those it declares."""
    known = {p.name for p in parameter_table(node)}
    return {k: v for k, v in resolve_parameters(entries, node_fqn(namespace, node)).items() if k in known}


def unmatched_keys(entries: tuple[ParamsEntry, ...], namespace: str, nodes: list[str]) -> list[str]:
    """Warnings for keys that would apply to a node of the graph without the namespace but do not
    under it: rclpy ignores them there (a bare ``predictor:`` is ``/predictor`` only)."""
    warnings = []
    for entry in entries:
        if not clean_namespace(namespace) or any(entry.applies_to(node_fqn(namespace, n)) for n in nodes):
            continue
        if any(entry.applies_to(f"/{n}") for n in nodes):
            warnings.append(
                f"params file key {entry.key!r} applies to no node under {clean_namespace(namespace)} "
                f"(rclpy matches fully qualified names): write '/**/{entry.node or '*'}' or "
                f"'{clean_namespace(namespace)}/{entry.node or '*'}'; its parameters are not used"
            )
    return warnings


def node_parameters(
    options: RunOptions, entries: tuple[ParamsEntry, ...] | None = None, keys: CommandKeys | None = None
) -> dict[str, dict[str, Any]]:
    """Parameters of every node of the graph, by node name: the params file (``entries``, else
    the one the options name) resolved for each node's fully qualified name as rclpy resolves
    it, then the options."""
    nodes = _option_parameters(options, keys)
    if entries is None:
        entries = load_params_file(options.params_file)
    merged = {
        name: {**parameters_from_file(entries, options.namespace, name), **params} for name, params in nodes.items()
    }
    if "state_file" not in merged["predictor"] or not merged["predictor"]["state_file"]:
        merged["predictor"]["state_file"] = default_state_file(options)
    hold = merged["setpoint"].get("command_hold_ticks")
    if "dcs_bridge" in merged and hold is not None:  # the bridge checks against the last command as long
        merged["dcs_bridge"].setdefault("command_hold_ticks", hold)
    return merged


def _given(**values: Any) -> dict[str, str]:
    """The path and text options that were given (a params file's value stands where one was not)."""
    return {name: str(value) for name, value in values.items() if value not in (None, "")}


def _option_parameters(options: RunOptions, keys: CommandKeys | None) -> dict[str, dict[str, Any]]:
    """What the command line sets, by node. Its numbers and the mode always (their defaults too:
    ``--mode ADVISORY``, ``--speed 0``, ``--days 14``); files and texts only when given."""
    files: dict[str, Any] = {"model": str(options.models), **_given(catalog=options.catalog)}  # every node's
    # key files go to the nodes as paths; in one process the nodes get the key objects instead
    key_files = keys is not None and not keys.ephemeral
    private = _given(command_key=keys.private_path if key_files and keys is not None else None)
    public = _given(command_verify_key=keys.public_path if key_files and keys is not None else None)
    sim_time = options.source in ("sim", "bag", "csv") or options.use_sim_time
    controller = {**files, **_given(config=options.config), "use_sim_time": sim_time}
    nodes: dict[str, dict[str, Any]] = {
        "predictor": {
            **controller,
            **_given(state_file=options.state_file),
            "run": run_name(options),
            "source": options.source,
            **private,
        },
        "optimizer": {**controller, **_given(solver_fault=options.solver_fault), **private},
        "setpoint": {
            **controller,
            "mode": options.mode,
            **private,
            "expect_recorder": options.record is not None,
            "expect_bridge": options.source == "dcs",
        },
    }
    if options.record is not None:
        nodes["recorder"] = {**controller, "record_dir": str(options.record), **_given(sign_key=options.sign_key)}
    source = {
        **files,
        "speed": float(options.speed),
        **source_wiring("recorder" in nodes),
        **_given(stats_file=options.stats_file, fault=options.fault),
    }
    if options.source == "sim":
        nodes["plant_sim"] = {
            **source,
            "days": float(options.days),
            "seed": int(options.seed),
            "start_day": float(options.start_day),
            **public,
        }
    elif options.source in ("bag", "csv"):
        nodes["sensor_replay"] = {
            **source,
            **_given(bag=options.bag, csv=options.csv, tag_map=options.tag_map),
            **csv_parameters(options.csv_format),
        }
    else:
        nodes["dcs_bridge"] = {
            **files,
            **_given(tag_map=options.tag_map),
            "use_sim_time": sim_time,
            **public,
        }
    return nodes


def source_wiring(recording: bool) -> dict[str, Any]:
    """A replay or twin source's view of the graph: the frame subscribers to wait for before the
    first frame (predictor, optimizer, setpoint, and the recorder when recording), and whether
    lockstep waits for the recorder too. The launch file sets the same."""
    return {"wait_for_subscribers": len(CONTROLLER_NODES) + recording, "wait_for_recorder": recording}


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


LIFECYCLE_NODES = ("recorder", "setpoint")


@dataclass(frozen=True)
class LaunchedNode:
    """A node the launch file starts: its name (also its console script) and the parameters the
    launch file lays over the params file."""

    name: str
    parameters: dict[str, Any]

    @property
    def lifecycle(self) -> bool:
        return self.name in LIFECYCLE_NODES


def launch_plan(
    namespace: str, params_file: str, model: str, source: str, record_dir: str = "", sim_time: bool = False
) -> tuple[tuple[LaunchedNode, ...], tuple[str, ...]]:
    """What ``launch/boiler_ctrl.launch.py`` starts under ``namespace``: the controller's nodes,
    the recorder when ``record_dir`` is given, and ``source``; each with the parameters the launch
    arguments set (laid over ``params_file``, whose keys rclpy resolves against each node's fully
    qualified name, as :func:`resolve_parameters` does). Checked before anything starts, as run
    checks: the params file, a model for the controller (``model``, else the params file's), and
    the model, catalog and configuration together. Also the warnings for the console. Raises
    ConfigError naming what is missing or wrong."""
    if source not in SOURCE_NODES:
        raise ConfigError(f"source:={source!r}: must be one of {', '.join(SOURCE_NODES)}")
    try:
        clean_namespace(namespace)
    except ValueError as err:
        raise ConfigError(f"namespace:={namespace!r}: {err}") from err
    entries = load_params_file(Path(params_file))
    recording = bool(record_dir)
    controller = [*CONTROLLER_NODES, *(["recorder"] if recording else [])]  # one setup for all of them
    nodes, resolved = [], {}
    for name in (*controller, source):
        given: dict[str, Any] = _given(model=model)
        if name in ("plant_sim", "sensor_replay"):  # they publish the plant's clock
            given.update(source_wiring(recording))
        else:  # the rest follow it, or the DCS side's
            given["use_sim_time"] = source != "dcs_bridge" or sim_time
        if name in LIFECYCLE_NODES:
            given["autostart"] = False  # the launch file (or a lifecycle manager) drives the transitions
        if name == "recorder":
            given["record_dir"] = record_dir
        check_parameters(name, given, "launch arguments")
        resolved[name] = {**parameters_from_file(entries, namespace, name), **given}
        nodes.append(LaunchedNode(name, given))
    for name in controller:
        if not resolved[name].get("model"):
            raise ConfigError(
                f"no model for {node_fqn(namespace, name)}: give model:=/path/to/model.json, or 'model' "
                f"for it in {params_file} (under '/**' for every node)"
            )
    models = {resolved[name]["model"] for name in controller}
    if len(models) > 1:
        raise ConfigError(f"{params_file}: the controller's nodes are given different models: {sorted(models)}")
    load_setup(models.pop(), *_controller_files(resolved))  # a bad file is named now, not by a node half-way up
    if source == "sensor_replay" and not (resolved[source].get("bag") or resolved[source].get("csv")):
        raise ConfigError(
            f"source:=sensor_replay needs 'bag' or 'csv' for {node_fqn(namespace, source)} in {params_file}"
        )
    return tuple(nodes), tuple(unmatched_keys(entries, namespace, [*controller, source]))
