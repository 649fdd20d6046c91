from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from boiler_ctrl.core.catalog import DEFAULT_CATALOG_PATH, Role, catalog_from_document, load_catalog
from boiler_ctrl.core.errors import CatalogError
from test.conftest import small_catalog_document


def test_default_catalog_is_the_papers_boiler(catalog):
    assert len(catalog.signals) == 49
    assert len(catalog.group("zone_temperatures").members) == 6
    assert len(catalog.group("flue_o2").members) == 2
    assert len(catalog.group("coal_feeders").members) == 12
    assert len(catalog.group("air_throttles").members) == 16
    # the paper's eight targets, and the flue NOx that the unit's permit holds
    assert set(catalog.targets) == set(catalog.group("zone_temperatures").members) | set(
        catalog.group("flue_o2").members
    ) | set(catalog.group("flue_nox").members)
    assert catalog.controllable_lower.shape == (28,)
    assert np.all(catalog.controllable_lower < catalog.controllable_upper)
    assert np.all(catalog.max_move_per_tick > 0)


def test_catalog_arrays_are_read_only(catalog):
    with pytest.raises(ValueError):
        catalog.controllable_upper[0] = 0.0


def test_catalog_of_other_counts_loads(small_catalog):
    assert len(small_catalog.targets) == 6
    assert len(small_catalog.controllables) == 14
    np.testing.assert_array_equal(small_catalog.columns(small_catalog.controllables), np.arange(9, 23))


def _default_document() -> dict[str, Any]:
    return yaml.safe_load(DEFAULT_CATALOG_PATH.read_text())


def _bad(mutate) -> dict[str, Any]:  # type: ignore[no-untyped-def]
    document = copy.deepcopy(_default_document())
    mutate(document)
    return document


def _set(document: dict[str, Any], index: int, key: str, value: Any) -> None:
    document["signals"][index][key] = value


BAD_CATALOGS = {
    "unknown role": (
        lambda d: _set(d, 0, "role", "setpoint"),
        r"signals\[0\] 'zone1_temp_degc': unknown role 'setpoint'",
    ),
    "lower above upper": (
        lambda d: _set(d, 0, "valid", [1800, 400]),
        r"'zone1_temp_degc'.*lower bound 1800.0 is not below",
    ),
    "bounds inverted": (lambda d: _set(d, 11, "bounds", [30, 10]), r"'coal_feed_01_tph'.*'bounds'.*not below"),
    "bounds outside valid": (lambda d: _set(d, 11, "bounds", [5, 99]), r"'coal_feed_01_tph'.*outside the valid range"),
    "duplicate name": (
        lambda d: _set(d, 1, "name", "zone1_temp_degc"),
        r"signals\[1\] 'zone1_temp_degc': duplicate name",
    ),
    "group names a missing signal": (
        lambda d: d["groups"]["coal_feeders"].append("coal_feed_99_tph"),
        r"groups.coal_feeders: names signals that are not in the catalog: 'coal_feed_99_tph'",
    ),
    "group mixes roles": (lambda d: d["groups"]["flue_o2"].append("load_mw"), r"groups.flue_o2: mixes roles"),
    "controllable without move limit": (
        lambda d: d["signals"][11].pop("max_move_per_tick"),
        r"'coal_feed_01_tph': a controllable needs 'bounds' and 'max_move_per_tick'",
    ),
    "non-positive move limit": (lambda d: _set(d, 11, "max_move_per_tick", 0), r"'max_move_per_tick' must be positive"),
    "bounds on a target": (lambda d: _set(d, 0, "bounds", [500, 900]), r"only controllables take 'bounds'"),
    "non-numeric range": (lambda d: _set(d, 0, "valid", ["low", 900]), r"'valid' lower must be a finite number"),
    # YAML 1.1 reads 1e3 as text; the message says how to write it
    "exponent without a point": (
        lambda d: _set(d, 0, "valid", ["1e3", 900]),
        r"found '1e3' \(YAML reads 1e3 as text: write it with a point and a signed exponent, 1.0e\+3\)",
    ),
    "unknown key": (lambda d: _set(d, 0, "gain", 3), r"'zone1_temp_degc': unknown keys \['gain'\]"),
    "wrong schema": (lambda d: d.update(schema="catalog/0"), r"'schema' must be 'boiler_ctrl.catalog/1'"),
    "no controllables": (
        lambda d: d.update(signals=[s for s in d["signals"] if s["role"] != "controllable"], groups={}),
        r"no signal with role 'controllable'",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_CATALOGS))
def test_bad_catalog_is_refused_naming_file_entry_and_problem(case, write_yaml):
    mutate, pattern = BAD_CATALOGS[case]
    path = write_yaml(_bad(mutate), "bad_catalog.yaml")
    with pytest.raises(CatalogError, match=pattern) as info:
        load_catalog(path)
    assert str(path) in str(info.value)


def test_missing_and_unparsable_files_are_clear(tmp_path: Path):
    with pytest.raises(CatalogError, match=r"nope\.yaml: cannot read the signal catalog"):
        load_catalog(tmp_path / "nope.yaml")
    broken = tmp_path / "broken.yaml"
    broken.write_text("signals: [\n")
    with pytest.raises(CatalogError, match=r"broken\.yaml: the signal catalog is not valid YAML"):
        load_catalog(broken)


def test_roles_are_enums(small_catalog):
    assert small_catalog.signal("feeder_0").role is Role.CONTROLLABLE
    assert catalog_from_document(small_catalog_document(zones=2, feeders=3, throttles=2)).targets[:2] == (
        "zone_0_t",
        "zone_1_t",
    )


def test_hash_changes_with_content():
    a = catalog_from_document(small_catalog_document())
    b = catalog_from_document(small_catalog_document(feeders=9))
    assert a.sha256 != b.sha256
    assert a.sha256 == catalog_from_document(small_catalog_document()).sha256
