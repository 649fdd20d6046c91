"""Every node's ROS parameters, written once: name, default (which fixes the type), what it means,
and the range of a number. Each node declares its parameters from here (read-only, with their
descriptors) and reads them once; the launcher checks a params file against the same table before
any node starts, so an unknown node or parameter, a wrong type or a value out of range is refused
with the file, node and parameter named, not found by a node half-way up.

Pure Python: no rclpy here, so the table is also what ``boiler-ctrl run`` checks without ROS.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from boiler_ctrl.core.errors import ConfigError
from boiler_ctrl.core.gate import HOLD_TICKS
from boiler_ctrl.core.history import iso_from_ns
from boiler_ctrl.io.historian_csv import MAX_LINE_CHARS, Ambiguous, CsvFormat, bound_ns


@dataclass(frozen=True)
class Param:
    name: str
    default: Any  # bool, int, float or str: the parameter's type
    description: str
    low: float | None = None
    high: float | None = None

    def check(self, value: Any, where: str) -> Any:
        """``value`` as this parameter takes it (an int for a float is fine), else ConfigError."""
        kind = type(self.default)
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if type(value) is not kind:
            raise ConfigError(f"{where}: must be {kind.__name__} like {self.default!r}, found {value!r}")
        if kind in (int, float):
            if kind is float and not math.isfinite(value):
                raise ConfigError(f"{where}: must be a finite number, found {value!r}")
            if self.low is not None and self.high is not None and not self.low <= value <= self.high:
                raise ConfigError(f"{where}: must lie in [{self.low:g}, {self.high:g}], found {value!r}")
        return value


CATALOG = Param("catalog", "", "signal catalog YAML (empty: the catalog inside the model file)")
VERIFY_KEY = Param(
    "command_verify_key",
    "",
    "ed25519 public key (PEM, boiler-ctrl keygen --commands) that every command must be signed for (empty: none)",
)
COMMAND_KEY = Param(
    "command_key",
    "",
    "ed25519 private key (PEM, boiler-ctrl keygen --commands): the controller's own, which signs its predictions, "
    "solutions and commands and takes only signed ones (empty: none; links unsigned, no commands)",
)
HOLD = Param(
    "command_hold_ticks",
    HOLD_TICKS,
    "ticks the DCS keeps applying a command without a new one; each command is checked against the last that long",
    1,
    1000,
)
FRAMES_WAIT = Param(
    "frames_wait_s",
    10.0,
    "under sim time: wall seconds without a frame (and no plant clock) before 'no frames'",
    0.1,
    86400.0,
)
CONFIG = Param("config", "", "controller YAML (empty: config/controller.yaml)")
AUTOSTART = Param(
    "autostart",
    False,
    "the console script configures and activates the node at start (run does); "
    "false: a launch file or lifecycle manager drives its transitions (change_state service)",
)
MODEL_FOR_CATALOG = Param("model", "", "model file (only to find its catalog when 'catalog' is empty)")
SOURCE = (
    CATALOG,
    MODEL_FOR_CATALOG,
    Param("speed", 0.0, "plant time per wall time; 0 = lockstep, as fast as the graph answers", 0.0, 1e6),
    Param("publish_clock", True, "publish each frame's plant stamp on /clock first"),
    Param("decision_timeout_s", 10.0, "lockstep: wall seconds to wait for a decision", 0.001, 3600.0),
    Param(
        "wait_for_subscribers",
        1,
        "frame subscribers to wait for before the first frame (with any, also the setpoint node active: its mode announced)",
        0,
        100,
    ),
    Param("wait_for_recorder", False, "lockstep: the next frame only once the recorder has the last one on disk"),
    Param("exit_when_done", False, "leave the process after the last frame"),
    Param("fault", "", "inject bad input: KIND:SIGNAL:START_TICK:TICKS (tests, fault campaign)"),
    Param("stats_file", "", "write tick count, throughput and latencies here as JSON at the end"),
)
NODE_PARAMETERS: Mapping[str, tuple[Param, ...]] = {
    "predictor": (
        CATALOG,
        CONFIG,
        Param("model", "", "model file from 'boiler-ctrl train' (required)"),
        Param("source", "", "what feeds the graph (sim, bag, csv, dcs), for the record"),
        Param("state_file", "", "compensator state file, restored at start (empty: none)"),
        Param("run", "", "the run this predictor serves, named in its compensator state"),
        Param("state_every_ticks", 5, "save the compensator state every this many ticks", 1, 10_000),
        COMMAND_KEY,
    ),
    "optimizer": (
        CATALOG,
        CONFIG,
        Param("model", "", "model file (gives the constant gain and the validity region; required)"),
        Param("solver_fault", "", "make OSQP fail for a window of ticks: START:TICKS (fault campaign)"),
        COMMAND_KEY,
    ),
    "setpoint": (
        CATALOG,
        CONFIG,
        Param("model", "", "model file (gives the catalog and the controllables' limits; required)"),
        Param("mode", "OFF", "mode at activation: OFF, ADVISORY, ON or IDENTIFY"),
        AUTOSTART,
        Param(
            "watchdog_s",
            0.0,
            "no fresh solution for this long (ROS time): report it (0: two of the catalog's ticks)",
            0.0,
            86400.0,
        ),
        HOLD,
        Param("stats_file", "", "write the ticks served and commands here (JSON; a restart goes on counting)"),
        COMMAND_KEY,
        Param("expect_recorder", False, "the graph records: command only while the recorder says it records"),
        Param(
            "expect_bridge", False, "a DCS bridge carries the commands: command only on its word that the path is clean"
        ),
        FRAMES_WAIT,
    ),
    "recorder": (
        CATALOG,
        CONFIG,
        Param("model", "", "model file, attached to the recording for audits (required)"),
        Param("record_dir", "", "rosbag2 directory to record every topic into (required)"),
        Param("record_append", False, "continue an unfinished recording in a new file (restart)"),
        Param("sign_key", "", "ed25519 private key (PEM): sign the recording's chain of messages (empty: unsigned)"),
        AUTOSTART,
    ),
    "plant_sim": (
        *SOURCE,
        Param("days", 14.0, "plant days to run", 0.001, 3650.0),
        Param("seed", 1, "disturbance seed", 0, 2**31 - 1),
        Param("start_day", 0.0, "plant days after 2026-01-01T00:00Z at which the twin's clock starts", 0.0, 36500.0),
        Param("heartbeat_timeout_ticks", 2, "ticks without a command before base control", 1, 1000),
        VERIFY_KEY,
    ),
    "sensor_replay": (
        *SOURCE,
        Param("bag", "", "rosbag2 directory to replay"),
        Param("csv", "", "historian CSV to replay"),
        Param("csv_time_column", "timestamp", "the CSV's time column"),
        Param("csv_time_format", "iso8601", "iso8601, epoch_s, epoch_ms or a strftime pattern"),
        Param("csv_timezone", "UTC", "IANA zone of CSV times written without an offset"),
        Param("csv_delimiter", "", "the CSV's delimiter (empty: detected)"),
        Param("csv_decimal", "", "the CSV's decimal mark (empty: detected)"),
        Param(
            "csv_ambiguous",
            Ambiguous.REFUSE.value,
            "CSV local times at a clock change: refuse, earlier, later or infer (--ambiguous)",
        ),
        Param("csv_since", "", "read CSV rows from this ISO 8601 time on (empty: from the start)"),
        Param("csv_until", "", "read CSV rows before this ISO 8601 time (empty: to the end)"),
        Param("csv_max_rows", 0, "keep only the latest this many CSV rows (0: all)", 0, 2**53),
        Param("csv_max_line_chars", MAX_LINE_CHARS, "refuse a CSV line longer than this", 1, 2**31 - 1),
        Param("tag_map", "", "YAML tag map whose 'historian' section names the CSV's columns (empty: signal names)"),
    ),
    "dcs_bridge": (
        CATALOG,
        CONFIG,
        Param(
            "model", "", "model file (the controllables' limits, sums and validity region it checks commands against)"
        ),
        Param("tag_map", "", "YAML tag map renaming DCS topics (empty: defaults)"),
        Param(
            "frame_timeout_s",
            600.0,
            "plant seconds after the first message after which frames go out with never-received tags missing",
            0.0,
            86400.0,
        ),
        Param("settle_s", 2.0, "wall seconds after a scan's first tag to wait for the rest", 0.001, 3600.0),
        VERIFY_KEY,
        HOLD,
        FRAMES_WAIT,
        Param("stats_file", "", "write the commands forwarded and refused here (JSON) at the end"),
    ),
}
BUILT_IN = {"use_sim_time": Param("use_sim_time", False, "follow /clock (ROS)")}


def parameter_table(node: str) -> tuple[Param, ...]:
    """Every parameter ``node`` declares, ROS's own (use_sim_time) included."""
    return (*NODE_PARAMETERS[node], *BUILT_IN.values())


def check_parameters(node: str, values: Mapping[str, Any], source: str) -> dict[str, Any]:
    """``values`` checked against ``node``'s table. Raises ConfigError naming ``source``, the node
    and the parameter."""
    if node not in NODE_PARAMETERS:
        raise ConfigError(f"{source}: unknown node {node!r} (the graph's nodes are {sorted(NODE_PARAMETERS)})")
    table = {p.name: p for p in NODE_PARAMETERS[node]} | BUILT_IN
    checked = {}
    for name, value in values.items():
        if name not in table:
            raise ConfigError(f"{source}: {node}: unknown parameter {name!r} (it has {sorted(table)})")
        checked[name] = table[name].check(value, f"{source}: {node}.{name}")
    return checked


def csv_parameters(fmt: CsvFormat) -> dict[str, str | int]:
    """The sensor_replay node's parameters for a CSV written as ``fmt`` and the rows it selects
    (its columns come from the tag map)."""
    return {
        "csv_time_column": fmt.time_column,
        "csv_time_format": fmt.time_format,
        "csv_timezone": fmt.timezone,
        "csv_delimiter": fmt.delimiter or "",
        "csv_decimal": fmt.decimal or "",
        "csv_ambiguous": fmt.ambiguous.value,
        "csv_since": iso_from_ns(fmt.since_ns) if fmt.since_ns is not None else "",
        "csv_until": iso_from_ns(fmt.until_ns) if fmt.until_ns is not None else "",
        "csv_max_rows": fmt.max_rows,
        "csv_max_line_chars": fmt.max_line_chars,
    }


def csv_format_of(params: Mapping[str, Any], columns: Mapping[str, str]) -> CsvFormat:
    """How the CSV the sensor_replay node's parameters name is written, and which of its rows to
    read. Raises ConfigError for a bad value."""
    ambiguous, since, until = (str(params[k]) for k in ("csv_ambiguous", "csv_since", "csv_until"))
    if ambiguous not in {a.value for a in Ambiguous}:
        raise ConfigError(
            f"sensor_replay.csv_ambiguous: one of {', '.join(a.value for a in Ambiguous)}, not {ambiguous!r}"
        )
    zone = str(params["csv_timezone"])
    return CsvFormat(
        time_column=str(params["csv_time_column"]),
        time_format=str(params["csv_time_format"]),
        timezone=zone,
        delimiter=str(params["csv_delimiter"]) or None,
        decimal=str(params["csv_decimal"]) or None,
        columns=columns,
        ambiguous=Ambiguous(ambiguous),
        since_ns=bound_ns(since, zone, "sensor_replay.csv_since") if since else None,
        until_ns=bound_ns(until, zone, "sensor_replay.csv_until") if until else None,
        max_rows=int(params["csv_max_rows"]),
        max_line_chars=int(params["csv_max_line_chars"]),
    )
