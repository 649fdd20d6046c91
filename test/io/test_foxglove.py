"""The committed Foxglove layout is the one the catalog makes, and names topics that exist."""

from __future__ import annotations

import json

import pytest

from boiler_ctrl.core import topics
from boiler_ctrl.core.paths import config_dir
from boiler_ctrl.io.foxglove import layout


def test_the_committed_layout_is_made_from_the_catalog(catalog):
    committed = json.loads((config_dir() / "foxglove_layout.json").read_text())
    assert committed == layout(catalog)  # regenerate with: boiler-ctrl layout --out config/foxglove_layout.json


@pytest.mark.parametrize("namespace", ["unit2", "/unit2", "/unit2/"])
def test_a_namespaced_layout_points_at_the_unit_topics(catalog, namespace):
    document = layout(catalog, namespace)
    paths = [p["value"] for panel in document["configById"].values() for p in panel.get("paths", [])]
    assert paths and all(
        p.startswith(f"/unit2/{topics.PLANT_FRAME}") or p.startswith(f"/unit2/{topics.SETPOINT}") for p in paths
    )
    zone = catalog.groups["zone_temperatures"].members[0]
    assert f"/unit2/{topics.PLANT_FRAME}.values[{catalog.index[zone]}]" in paths
    assert document["configById"]["RawMessages!decision"]["topicPath"] == f"/unit2/{topics.DECISION}"
