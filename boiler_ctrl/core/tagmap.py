"""The tag map: which DCS topic carries each catalog signal in, each command out, the heartbeat, the
echo of the scan each command answers and the whole signed command; and which historian column
holds each signal.

A YAML file renames any of them: ``{in: {signal: topic}, out: {signal: topic}, heartbeat: topic,
answers: topic, command: topic, historian: {signal: column}}``; what it does not name keeps the
default (``dcs/in/<signal>``, ``dcs/out/<signal>``, ``dcs/out/heartbeat``, ``dcs/out/answers_scan_s``,
``dcs/out/command``, relative to the graph's namespace; a name starting with ``/`` is taken as it
is, and the column named as the signal).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from boiler_ctrl.core.documents import load_yaml
from boiler_ctrl.core.errors import ConfigError
from boiler_ctrl.core.names import name_list

DEFAULT_IN, DEFAULT_OUT = "dcs/in/", "dcs/out/"  # relative: under the graph's namespace
TAG_MAP_KEYS = ("in", "out", "heartbeat", "answers", "command", "historian")


@dataclass(frozen=True)
class TagMap:
    inputs: Mapping[str, str]  # catalog signal -> topic
    outputs: Mapping[str, str]  # controllable -> topic
    heartbeat: str  # the command counter (Float64), one per command
    answers: str  # the plant stamp (s since the epoch, Float64) of the scan each command answers
    command: str = DEFAULT_OUT + "command"  # each command once, whole and signed (SetpointCommand)

    def written(self) -> tuple[str, ...]:
        """Every topic the bridge writes towards the DCS."""
        return (*self.outputs.values(), self.heartbeat, self.answers, self.command)


def _document(path: str | Path) -> dict[str, Any]:
    if not path:
        return {}
    mapping = load_yaml(path, "tag map", ConfigError) or {}
    if not isinstance(mapping, dict):
        raise ConfigError(f"{path}: a tag map is a mapping with keys among {list(TAG_MAP_KEYS)}")
    unknown = sorted(set(mapping) - set(TAG_MAP_KEYS))
    if unknown:
        raise ConfigError(f"{path}: unknown keys {unknown} (a tag map has {list(TAG_MAP_KEYS)})")
    return mapping


def load_tag_map(path: str | Path, signals: Sequence[str], controllables: Sequence[str]) -> TagMap:
    """The tag map of ``path`` (empty: every default). Raises ConfigError naming the file and key."""
    mapping = _document(path)
    incoming, outgoing = mapping.get("in") or {}, mapping.get("out") or {}
    for key, names, table in (("in", signals, incoming), ("out", controllables, outgoing)):
        if not isinstance(table, dict):
            raise ConfigError(f"{path}: '{key}' must map signal names to topics")
        unknown = sorted(set(table) - set(names))
        if unknown:
            what = "catalog signals" if key == "in" else "controllables"
            raise ConfigError(f"{path}: '{key}' names signals that are not {what}: {name_list(unknown)}")
    return TagMap(
        inputs={n: str(incoming.get(n, DEFAULT_IN + n)) for n in signals},
        outputs={n: str(outgoing.get(n, DEFAULT_OUT + n)) for n in controllables},
        heartbeat=str(mapping.get("heartbeat", DEFAULT_OUT + "heartbeat")),
        answers=str(mapping.get("answers", DEFAULT_OUT + "answers_scan_s")),
        command=str(mapping.get("command", DEFAULT_OUT + "command")),
    )


def load_historian_columns(path: str | Path, signals: Sequence[str]) -> dict[str, str]:
    """The tag map's ``historian`` section: catalog signal -> the export's column name (only the
    signals it renames). Raises ConfigError naming the file and the signal or column."""
    table = _document(path).get("historian") or {}
    if not isinstance(table, dict) or not all(isinstance(v, str) and v.strip() for v in table.values()):
        raise ConfigError(f"{path}: 'historian' must map catalog signals to column names (non-empty text)")
    unknown = sorted(set(table) - set(signals))
    if unknown:
        raise ConfigError(f"{path}: 'historian' names signals that are not catalog signals: {name_list(unknown)}")
    columns = {str(k): str(v).strip() for k, v in table.items()}
    shared = sorted({c for c in columns.values() if list(columns.values()).count(c) > 1})
    if shared:
        raise ConfigError(f"{path}: 'historian' maps several signals to the same column: {name_list(shared)}")
    return columns
