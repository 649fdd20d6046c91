"""The DCS tag map: which topic carries each catalog signal in, each command out, the heartbeat and
the echo of the scan each command answers.

A YAML file renames any of them: ``{in: {signal: topic}, out: {signal: topic}, heartbeat: topic,
answers: topic}``; what it does not name keeps the default (``/dcs/in/<signal>``,
``/dcs/out/<signal>``, ``/dcs/out/heartbeat``, ``/dcs/out/answers_scan_s``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from boiler_ctrl.core.documents import load_yaml
from boiler_ctrl.core.errors import ConfigError
from boiler_ctrl.core.names import name_list

DEFAULT_IN, DEFAULT_OUT = "/dcs/in/", "/dcs/out/"
TAG_MAP_KEYS = ("in", "out", "heartbeat", "answers")


@dataclass(frozen=True)
class TagMap:
    inputs: Mapping[str, str]  # catalog signal -> topic
    outputs: Mapping[str, str]  # controllable -> topic
    heartbeat: str  # the command counter (Float64), one per command
    answers: str  # the plant stamp (s since the epoch, Float64) of the scan each command answers


def load_tag_map(path: str | Path, signals: Sequence[str], controllables: Sequence[str]) -> TagMap:
    """The tag map of ``path`` (empty: every default). Raises ConfigError naming the file and key."""
    mapping: Any = {}
    if path:
        mapping = load_yaml(path, "tag map", ConfigError) or {}
        if not isinstance(mapping, dict):
            raise ConfigError(f"{path}: a tag map is a mapping with 'in', 'out', 'heartbeat' and 'answers'")
        unknown = sorted(set(mapping) - set(TAG_MAP_KEYS))
        if unknown:
            raise ConfigError(f"{path}: unknown keys {unknown} (a tag map has {list(TAG_MAP_KEYS)})")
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
    )
