from __future__ import annotations

import numpy as np
import pytest

from boiler_ctrl.core.errors import ModelError
from boiler_ctrl.core.features import DataType, FeatureLayout, training_set, usable_rows
from boiler_ctrl.core.history import NS_PER_S, PlantHistory


def _history(catalog, n=40, drop=(), seed=0):  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(seed)
    lo, hi = catalog.valid_min, catalog.valid_max
    values = lo + (hi - lo) * rng.uniform(0.3, 0.7, (n, len(catalog.signals)))
    u = catalog.columns(catalog.controllables)
    values[:, u] = rng.uniform(catalog.controllable_lower, catalog.controllable_upper, (n, u.size))
    keep = np.array([i for i in range(n) if i not in drop])
    stamps = (np.arange(n) * int(catalog.tick_s) * NS_PER_S)[keep]
    return PlantHistory(catalog.names, stamps, values[keep])


def test_layouts_of_the_three_data_types(small_catalog):
    a = FeatureLayout.for_catalog(small_catalog, DataType.A)
    b = FeatureLayout.for_catalog(small_catalog, DataType.B)
    c = FeatureLayout.for_catalog(small_catalog, DataType.C, lags=2)
    n_u, n_all = len(small_catalog.controllables), len(small_catalog.signals)
    assert len(a.names) == n_u + n_all - len(small_catalog.targets)
    assert len(b.names) == n_u + n_all
    assert len(c.names) == n_u + 3 * n_all
    assert all(n.endswith("@next") for n in c.names[:n_u])
    assert FeatureLayout.from_names(DataType.C, 2, list(c.names)) == c
    with pytest.raises(ModelError, match="lags must be 0"):
        FeatureLayout.for_catalog(small_catalog, DataType.B, lags=1)


def test_features_use_only_the_past_and_the_decided_controllables(small_catalog):
    history = _history(small_catalog)
    layout = FeatureLayout.for_catalog(small_catalog, DataType.C, lags=1)
    ts = training_set(history, small_catalog, layout)
    i = 5
    row = ts.rows[i]
    n_u = len(small_catalog.controllables)
    u_cols = small_catalog.columns(small_catalog.controllables)
    np.testing.assert_array_equal(ts.x[i, :n_u], history.values[row, u_cols])
    n_sig = len(small_catalog.signals)
    np.testing.assert_array_equal(ts.x[i, n_u : n_u + n_sig], history.values[row - 1])  # lag 0 = frame t
    np.testing.assert_array_equal(ts.x[i, n_u + n_sig :], history.values[row - 2])  # lag 1 = frame t-1
    np.testing.assert_array_equal(ts.y[i], history.values[row, small_catalog.columns(small_catalog.targets)])


def test_lag_windows_never_cross_a_gap(small_catalog):
    history = _history(small_catalog, n=40, drop=(20,))
    layout = FeatureLayout.for_catalog(small_catalog, DataType.C, lags=2)
    ts = training_set(history, small_catalog, layout)
    stamps = history.stamps_ns
    tick = int(small_catalog.tick_s) * NS_PER_S
    for row in ts.rows:
        window = stamps[row - layout.window : row + 1]
        assert np.all(np.diff(window) == tick), f"row {row} joins across a gap"
    assert len(ts.rows) == (20 - 3) + (19 - 3)


def test_bad_rows_break_windows_too(small_catalog):
    history = _history(small_catalog, n=30)
    history.values[10, 0] = np.nan
    history.values[20, small_catalog.index["feeder_0"]] = 0.0  # below its operating bound: a trip
    assert not usable_rows(history, small_catalog)[[10, 20]].any()
    layout = FeatureLayout.for_catalog(small_catalog, DataType.C, lags=1)
    ts = training_set(history, small_catalog, layout)
    for row in ts.rows:
        assert not {10, 20} & set(range(row - 2, row + 1))
