"""A Foxglove Studio layout for the recordings, made from the catalog (so no signal index is
written twice): zone temperatures, the O2 sides, the commands, and every tick's decision."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from boiler_ctrl.core import topics
from boiler_ctrl.core.catalog import Catalog, Role
from boiler_ctrl.core.topics import clean_namespace


def _topic(namespace: str, name: str) -> str:
    """The full name a recording holds: ``unit2`` and ``/unit2`` alike give ``/unit2/<name>``."""
    return f"{clean_namespace(namespace)}/{name}"


def _plot(title: str, paths: list[tuple[str, str]]) -> dict[str, Any]:
    return {
        "title": title,
        "paths": [
            {"value": value, "label": label, "enabled": True, "timestampMethod": "receiveTime"}
            for value, label in paths
        ],
        "showLegend": True,
        "legendDisplay": "floating",
        "showXAxisLabels": True,
        "showYAxisLabels": True,
        "xAxisVal": "timestamp",
    }


def layout(catalog: Catalog, namespace: str = "") -> dict[str, Any]:
    """The layout document (Foxglove's "import layout" JSON) for a recording of ``catalog``'s graph."""
    frame, command = _topic(namespace, topics.PLANT_FRAME), _topic(namespace, topics.SETPOINT)
    groups = {
        kind: [g for g in catalog.groups.values() if g.role is role]
        for kind, role in (("targets", Role.TARGET), ("controls", Role.CONTROLLABLE))
    }
    panels: dict[str, dict[str, Any]] = {}
    for group in groups["targets"]:
        panels[f"Plot!{group.name}"] = _plot(
            group.name, [(f"{frame}.values[{catalog.index[m]}]", m) for m in group.members]
        )
    for group in groups["controls"]:
        panels[f"Plot!{group.name}"] = _plot(
            f"{group.name} (commanded)",
            [(f"{command}.values[{catalog.controllables.index(m)}]", m) for m in group.members],
        )
    panels["RawMessages!decision"] = {"topicPath": _topic(namespace, topics.DECISION), "expansion": "all"}
    panels["RawMessages!mode"] = {"topicPath": _topic(namespace, topics.MODE), "expansion": "all"}
    ids = list(panels)

    def mosaic(items: list[str], direction: str) -> Any:
        if len(items) == 1:
            return items[0]
        half = len(items) // 2
        return {
            "first": mosaic(items[:half], "column" if direction == "row" else "row"),
            "second": mosaic(items[half:], "column" if direction == "row" else "row"),
            "direction": direction,
            "splitPercentage": 100.0 * half / len(items),
        }

    return {"configById": panels, "globalVariables": {}, "userNodes": {}, "layout": mosaic(ids, "row")}


def write_layout(catalog: Catalog, out: Path, namespace: str = "") -> Path:
    Path(out).write_text(json.dumps(layout(catalog, namespace), indent=2) + "\n")
    return Path(out)
