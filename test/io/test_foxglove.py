"""The Foxglove layout: the committed one is the one the catalog makes, and every panel shows
something in a recording made in ADVISORY (the mode a plant starts in), each series the signal
its label names."""

from __future__ import annotations

import json
import re
from typing import Any

import pytest

from boiler_ctrl.core import topics
from boiler_ctrl.core.paths import config_dir
from boiler_ctrl.io.foxglove import SCRIPT_TOPIC, layout
from boiler_ctrl.io.mcap_scan import scan_mcap
from boiler_ctrl.io.msgtypes import typestore_for
from boiler_ctrl.io.recording import recording_files

PATH = re.compile(r"(?P<topic>/[^.]+)\.(?P<field>\w+)(?:\[(?P<index>\d+)\])?")
NAMESPACE = "unit2"


def test_the_committed_layout_is_made_from_the_catalog(catalog):
    committed = json.loads((config_dir() / "foxglove_layout.json").read_text())
    assert committed == layout(catalog)  # regenerate with: boiler-ctrl layout --out config/foxglove_layout.json


def _series(document: dict[str, Any]) -> list[tuple[str, str, str]]:
    """(panel, path, label) of every series of every panel."""
    return [
        (panel, p["value"], p.get("label", ""))
        for panel, config in document["configById"].items()
        for p in config.get("paths", [])
    ]


@pytest.mark.parametrize("namespace", ["unit2", "/unit2", "/unit2/"])
def test_a_namespaced_layout_points_at_the_unit_topics(catalog, namespace):
    document = layout(catalog, namespace)
    script = SCRIPT_TOPIC.format(namespace="/unit2")
    paths = [path for _, path, _ in _series(document)]
    assert paths and all(p.startswith(("/unit2/", f"{script}.")) for p in paths), paths
    source = document["userNodes"]["prediction_next"]["sourceCode"]
    assert f'inputs = ["/unit2/{topics.PREDICTION}"]' in source and f'output = "{script}"' in source
    assert f"const TICK_SEC = {int(catalog.tick_s)};" in source
    for config in document["configById"].values():
        for key in ("topicPath", "topicToRender"):
            if key in config:
                assert config[key].startswith("/unit2/")


@pytest.fixture(scope="module")
def advisory_recording(model_file, tmp_path_factory) -> dict[str, list[Any]]:
    """A short closed loop on the twin in ADVISORY under /unit2, decoded by full topic name."""
    from boiler_ctrl.nodes.launcher import RunOptions, run_in_process

    run_dir = tmp_path_factory.mktemp("foxglove") / "run"
    run_in_process(
        RunOptions(source="sim", models=model_file, days=0.2, mode="ADVISORY", record=run_dir, namespace=NAMESPACE)
    )
    messages: dict[str, list[Any]] = {}
    for path in recording_files(run_dir):
        scan = scan_mcap(path)
        store = typestore_for(scan.definitions)
        for m in scan.messages:
            messages.setdefault(m.topic, []).append(store.deserialize_cdr(m.data, m.schema))
    return messages


def _moved_predictions(messages: list[Any]) -> list[Any]:
    """What the layout's user script publishes for these predictions: the valid ones, re-timed.
    The script is TypeScript and Foxglove runs it; it is not run here (no TypeScript compiler in
    the project's tools): it was compiled with ``tsc --strict`` and run with node on such a
    recording by hand (58 of 60 predictions moved onto recorded frame stamps, 2 invalid left out)."""
    return [m for m in messages if m.valid]


def test_every_panel_shows_its_signals_in_advisory(catalog, advisory_recording):
    document = layout(catalog, NAMESPACE)
    messages = dict(advisory_recording)
    messages[SCRIPT_TOPIC.format(namespace="/unit2")] = _moved_predictions(messages[f"/unit2/{topics.PREDICTION}"])
    names_of = {"values": "names", "predicted": "target_names"}  # the parallel array naming each value
    shown: dict[str, int] = {}
    for panel, path, label in _series(document):
        match = PATH.fullmatch(path)
        assert match, f"{panel}: {path} is not a message path of the form /topic.field[index]"
        topic, field, index = match["topic"], match["field"], match["index"]
        received = messages.get(topic, [])
        if topic.endswith(topics.SETPOINT):
            assert not received  # ADVISORY commands nothing; the panel shows advice and the plant
            continue
        assert received, f"{panel}: nothing on {topic} in an ADVISORY recording"
        for msg in received:
            value = getattr(msg, field)
            if index is not None:
                assert int(index) < len(value), f"{panel}: {path} beyond the message's {len(value)} values"
                member = label.removesuffix(" predicted").removesuffix(" advised").removesuffix(" at the plant")
                assert list(getattr(msg, names_of[field]))[int(index)] == member, f"{panel}: {path} is not {label}"
        shown[panel] = shown.get(panel, 0) + 1
    panels = {p for p in document["configById"] if p.startswith(("Plot!", "StateTransitions!"))}
    assert set(shown) == panels  # every plot shows something in ADVISORY
    advised = [p for p in panels if p.endswith("_advised")]
    assert len(advised) == sum(1 for g in catalog.groups.values() if g.role.value == "controllable")
    statuses = {s.name for d in messages[f"/unit2/{topics.DIAGNOSTICS}"] for s in d.status}
    assert document["configById"]["DiagnosticStatusPanel!setpoint"]["selectedName"] in statuses
    assert messages[document["configById"]["RawMessages!decision"]["topicPath"]]


def test_another_plants_catalog_gets_its_own_panels_and_indices(small_catalog):
    document = layout(small_catalog)
    groups = {g.name for g in small_catalog.groups.values()}
    assert {"Plot!zone_temperatures", "Plot!coal_feeders_advised", "Plot!air_throttles_applied"} <= set(
        document["configById"]
    ) and groups == {"zone_temperatures", "flue_o2", "coal_feeders", "air_throttles"}
    for panel, path, label in _series(document):
        match = PATH.fullmatch(path)
        assert match, path
        if match["index"] is None:
            continue
        member = label.split(" ")[0]
        if match["topic"].endswith(topics.PLANT_FRAME):
            assert small_catalog.names[int(match["index"])] == member, (panel, path)
        elif match["field"] == "predicted":
            assert small_catalog.targets[int(match["index"])] == member, (panel, path)
        else:
            assert small_catalog.controllables[int(match["index"])] == member, (panel, path)
