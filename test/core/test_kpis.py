"""KPIs come from the configuration's objective terms, whatever the plant calls its groups."""

from __future__ import annotations

import numpy as np

from boiler_ctrl.core.config import config_from_document
from boiler_ctrl.core.kpis import compare, kpi_definitions, plant_kpis


def _config(catalog, groups=("zone_temperatures", "flue_o2")):  # type: ignore[no-untyped-def]
    zones, o2 = groups
    return config_from_document(
        {
            "schema": "boiler_ctrl.controller/1",
            "objective": {
                "balance": [
                    {"group": zones, "weight": 1, "scale_per_unit": 10},
                    {"group": o2, "weight": 1, "scale_per_unit": 0.1},
                ],
                "level": [
                    {"group": zones, "direction": "maximize", "weight": 1, "scale_per_unit": 10},
                    {"group": o2, "direction": "minimize", "weight": 1, "scale_per_unit": 0.1},
                ],
            },
        },
        catalog,
    )


def test_kpis_follow_the_objective_terms_of_a_plant_with_other_group_names(small_catalog):
    from boiler_ctrl.core.catalog import catalog_from_document
    from test.conftest import small_catalog_document

    document = small_catalog_document()
    document["groups"] = {
        "furnace_band": document["groups"]["zone_temperatures"],
        "stack_analysers": document["groups"]["flue_o2"],
        **{k: v for k, v in document["groups"].items() if k not in ("zone_temperatures", "flue_o2")},
    }
    catalog = catalog_from_document(document, source="renamed")
    kpis = {k.key: k for k in kpi_definitions(catalog, _config(catalog, ("furnace_band", "stack_analysers")))}
    assert {"furnace_band_std", "stack_analysers_difference", "furnace_band_mean", "stack_analysers_mean"} <= set(kpis)
    assert kpis["stack_analysers_p1"].measure == "p1" and kpis["furnace_band_p95"].measure == "p95"
    assert [k for k, v in kpis.items() if v.objective] == [
        "furnace_band_std",
        "stack_analysers_difference",
        "furnace_band_mean",
        "stack_analysers_mean",
    ]
    frames = np.tile((catalog.valid_min + catalog.valid_max) / 2, (5, 1))
    zones = catalog.columns(catalog.groups["furnace_band"].members)
    frames[:, zones] += np.arange(len(zones)) * 10.0  # zones 10 degC apart
    values = plant_kpis(tuple(kpis.values()), frames)
    assert np.isclose(values["furnace_band_std"], np.std(np.arange(len(zones)) * 10.0))
    assert values["stack_analysers_difference"] == 0.0


def test_a_spread_changes_in_percent_and_a_temperature_level_in_degrees(small_catalog):
    kpis = kpi_definitions(small_catalog, _config(small_catalog))
    by_key = {k.key: k for k in kpis}
    assert by_key["zone_temperatures_std"].relative and by_key["flue_o2_difference"].relative
    assert not by_key["zone_temperatures_mean"].relative and by_key["flue_o2_mean"].relative
    change = compare(kpis, {"zone_temperatures_std": 40.0}, {"zone_temperatures_std": 10.0})
    assert change["zone_temperatures_std"]["change_pct"] == -75.0
