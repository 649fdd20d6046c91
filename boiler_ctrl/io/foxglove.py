"""A Foxglove layout for the controller's recordings and live graph, made from the catalog (so no
signal index or tick is written twice). It works in every mode, ADVISORY (the mode a plant starts
in, where nothing is commanded) included:

- per target group, the measured values beside what the controller predicted for that frame one
  tick before (a user script moves each prediction to the frame it predicts);
- per group of controllables, what the controller advises (controller/solution, every tick, every
  mode), and beside it what it commanded (controller/setpoint, modes ON and IDENTIFY) and what
  the plant has (plant/frame);
- the mode with its reason and every tick's decision with its reason code;
- the nodes' diagnostics (one status per node, named by its full name).

The messages carry parallel ``names``/``values`` arrays in the catalog's order, so a series is an
index into them (``/plant/frame.values[3]``), the index taken from the catalog here. Every
series is timed by the message's header stamp: the plant's time for frames, the decision's for
the controller's messages, and the predicted frame's for the moved predictions.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from boiler_ctrl.core import topics
from boiler_ctrl.core.catalog import Catalog, Group, Role
from boiler_ctrl.core.topics import clean_namespace

SCRIPT_TOPIC = "/studio_script{namespace}/prediction_next"  # user scripts publish under /studio_script
PREDICTION_SCRIPT = """\
// boiler_ctrl (made by boiler-ctrl layout): each valid prediction moved to the frame it predicts,
// one tick ({tick_s:g} s) after the frame it answers, so a Plot timed by header stamp draws it over
// the value that came. Invalid predictions (no prediction formed) are left out.
export const inputs = ["{prediction}"];
export const output = "{output}";

const TICK_SEC = {tick_sec};
const TICK_NSEC = {tick_nsec};

type Time = {{ sec: number; nsec: number }};
type Prediction = {{
  source_stamp: Time;
  target_names: string[];
  predicted: ArrayLike<number>;
  valid: boolean;
}};
type Output = {{
  header: {{ stamp: Time; frame_id: string }};
  names: string[];
  predicted: number[];
}};

export default function script(event: {{ message: Prediction }}): Output | undefined {{
  const prediction = event.message;
  if (!prediction.valid) {{
    return undefined;
  }}
  let sec = prediction.source_stamp.sec + TICK_SEC;
  let nsec = prediction.source_stamp.nsec + TICK_NSEC;
  if (nsec >= 1e9) {{
    sec += 1;
    nsec -= 1e9;
  }}
  return {{
    header: {{ stamp: {{ sec, nsec }}, frame_id: "" }},
    names: Array.from(prediction.target_names),
    predicted: Array.from(prediction.predicted),
  }};
}}
"""


def _topic(namespace: str, name: str) -> str:
    """The full name a recording holds: ``unit2`` and ``/unit2`` alike give ``/unit2/<name>``."""
    return f"{clean_namespace(namespace)}/{name}"


def _series(value: str, label: str) -> dict[str, Any]:
    return {"value": value, "label": label, "enabled": True, "timestampMethod": "headerStamp"}


def _plot(title: str, series: list[dict[str, Any]]) -> dict[str, Any]:
    return {
        "foxglovePanelTitle": title,
        "paths": series,
        "showLegend": True,
        "legendDisplay": "floating",
        "showXAxisLabels": True,
        "showYAxisLabels": True,
        "isSynced": True,
        "xAxisVal": "timestamp",
    }


def prediction_script(catalog: Catalog, namespace: str = "") -> dict[str, str]:
    """The user script (Foxglove's ``userNodes`` entry) that re-times predictions."""
    tick_sec = int(catalog.tick_s)
    tick_nsec = round((catalog.tick_s - tick_sec) * 1e9)
    source = PREDICTION_SCRIPT.format(
        tick_s=catalog.tick_s,
        tick_sec=tick_sec,
        tick_nsec=tick_nsec,
        prediction=_topic(namespace, topics.PREDICTION),
        output=SCRIPT_TOPIC.format(namespace=clean_namespace(namespace)),
    )
    return {"name": "boiler_ctrl prediction_next", "sourceCode": source}


def _target_panel(catalog: Catalog, group: Group, namespace: str) -> dict[str, Any]:
    frame, moved = _topic(namespace, topics.PLANT_FRAME), SCRIPT_TOPIC.format(namespace=clean_namespace(namespace))
    series = []
    for member in group.members:
        series.append(_series(f"{frame}.values[{catalog.index[member]}]", member))
        series.append(_series(f"{moved}.predicted[{catalog.targets.index(member)}]", f"{member} predicted"))
    return _plot(f"{group.name}: measured, and predicted a tick before", series)


def _control_panels(catalog: Catalog, group: Group, namespace: str) -> dict[str, dict[str, Any]]:
    frame = _topic(namespace, topics.PLANT_FRAME)
    solution, command = _topic(namespace, topics.SOLUTION), _topic(namespace, topics.SETPOINT)
    k = {m: catalog.controllables.index(m) for m in group.members}
    advised = [_series(f"{solution}.values[{k[m]}]", f"{m} advised") for m in group.members]
    applied = []
    for member in group.members:
        applied.append(_series(f"{command}.values[{k[member]}]", f"{member} commanded"))
        applied.append(_series(f"{frame}.values[{catalog.index[member]}]", f"{member} at the plant"))
    return {
        f"Plot!{group.name}_advised": _plot(f"{group.name}: advised (controller/solution, every mode)", advised),
        f"Plot!{group.name}_applied": _plot(f"{group.name}: commanded (modes ON, IDENTIFY) and at the plant", applied),
    }


def _split(items: list[Any], direction: str) -> Any:
    """Foxglove's mosaic: the items side by side (``row``) or stacked (``column``), evenly."""
    if len(items) == 1:
        return items[0]
    half = len(items) // 2
    return {
        "first": _split(items[:half], direction),
        "second": _split(items[half:], direction),
        "direction": direction,
        "splitPercentage": 100.0 * half / len(items),
    }


def layout(catalog: Catalog, namespace: str = "") -> dict[str, Any]:
    """The layout document (Foxglove's "import layout" JSON) for ``catalog``'s graph under ``namespace``."""
    mode, decision = _topic(namespace, topics.MODE), _topic(namespace, topics.DECISION)
    diagnostics = _topic(namespace, topics.DIAGNOSTICS)
    panels: dict[str, dict[str, Any]] = {}
    rows: list[Any] = []
    for group in catalog.groups.values():
        if group.role is Role.TARGET:
            panels[f"Plot!{group.name}"] = _target_panel(catalog, group, namespace)
            rows.append(f"Plot!{group.name}")
        elif group.role is Role.CONTROLLABLE:
            pair = _control_panels(catalog, group, namespace)
            panels.update(pair)
            rows.append(_split(list(pair), "row"))
    panels["StateTransitions!mode"] = {
        "foxglovePanelTitle": "mode and its reason; each decision's reason code",
        "paths": [
            {"value": f"{mode}.name", "label": "mode", "timestampMethod": "headerStamp"},
            {"value": f"{mode}.reason", "label": "why", "timestampMethod": "headerStamp"},
            {"value": f"{decision}.reason_code", "label": "decision reason code", "timestampMethod": "headerStamp"},
        ],
        "isSynced": True,
    }
    panels["RawMessages!decision"] = {"topicPath": decision, "expansion": "all"}
    panels["DiagnosticSummary!nodes"] = {
        "topicToRender": diagnostics,
        "minLevel": 0,
        "pinnedIds": [],
        "hardwareIdFilter": "boiler_ctrl",
        "sortByLevel": True,
    }
    panels["DiagnosticStatusPanel!setpoint"] = {
        "topicToRender": diagnostics,
        "selectedHardwareId": "boiler_ctrl",
        "selectedName": _topic(namespace, "setpoint"),
        "collapsedSections": [],
        "splitFraction": 0.5,
    }
    side = [
        "StateTransitions!mode",
        "RawMessages!decision",
        "DiagnosticSummary!nodes",
        "DiagnosticStatusPanel!setpoint",
    ]
    return {
        "configById": panels,
        "globalVariables": {},
        "userNodes": {"prediction_next": prediction_script(catalog, namespace)},
        "layout": {
            "first": _split(rows, "column"),
            "second": _split(side, "column"),
            "direction": "row",
            "splitPercentage": 70.0,
        },
    }


def write_layout(catalog: Catalog, out: Path, namespace: str = "") -> Path:
    Path(out).write_text(json.dumps(layout(catalog, namespace), indent=2) + "\n")
    return Path(out)
