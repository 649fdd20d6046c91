from __future__ import annotations

import numpy as np
import pytest

from boiler_ctrl.core.catalog import catalog_from_document
from boiler_ctrl.core.features import DataType, FeatureLayout, training_set
from boiler_ctrl.core.history import NS_PER_S, PlantHistory
from boiler_ctrl.core.predictor import AffineModel
from boiler_ctrl.core.training import fit_linear_svr, fit_models, grid_search, split_rows
from test.conftest import small_catalog_document


@pytest.fixture
def small_catalog():  # type: ignore[no-untyped-def]
    """The small test plant, with target ranges wide enough for a synthetic linear plant."""
    document = small_catalog_document()
    for signal in document["signals"]:
        if signal["role"] == "target":
            signal["valid"] = [-1e6, 1e6]
    return catalog_from_document(document)


def _known_linear_plant(catalog, n=3000, seed=0):  # type: ignore[no-untyped-def]
    """targets[t+1] = G u[t+1] + 0.5 targets[t] + c, plus small noise."""
    rng = np.random.default_rng(seed)
    n_y, n_u = len(catalog.targets), len(catalog.controllables)
    gain = rng.normal(0, 2.0, (n_y, n_u))
    u_cols, y_cols = catalog.columns(catalog.controllables), catalog.columns(catalog.targets)
    values = np.tile((catalog.valid_min + catalog.valid_max) / 2, (n, 1))
    values[:, u_cols] = rng.uniform(catalog.controllable_lower, catalog.controllable_upper, (n, n_u))
    y = np.full(n_y, 10.0)
    for t in range(n):
        y = gain @ values[t, u_cols] + 0.5 * y + 5.0 + rng.normal(0, 0.05, n_y)
        values[t, y_cols] = y
    stamps = np.arange(n, dtype=np.int64) * int(catalog.tick_s) * NS_PER_S
    return PlantHistory(catalog.names, stamps, values), gain


def test_a_known_linear_plant_is_recovered(small_catalog):
    history, gain = _known_linear_plant(small_catalog)
    train, val = split_rows(history, [0.8, 0.2])
    search = grid_search(history, small_catalog, DataType.C, train, val, lags_grid=(0, 1))
    model = fit_models(history, small_catalog, search, DataType.C, np.arange(len(history)), source="synthetic")
    affine = AffineModel(model, small_catalog)
    np.testing.assert_allclose(affine.gain, gain, atol=0.05 * np.abs(gain).max())
    # the autoregressive part has several exact representations (y[t] is itself G u[t] + 0.5 y[t-1]),
    # so check what it predicts rather than its weights
    ts = training_set(history, small_catalog, model.layout)
    residual = ts.y - model.predict(ts.x)
    assert np.abs(residual).mean() < 0.01 * ts.y.std()


def test_svr_weights_are_in_engineering_units():
    rng = np.random.default_rng(1)
    x = rng.normal([100.0, -3.0], [20.0, 0.1], (2000, 2))
    y = 0.3 * x[:, 0] + 40.0 * x[:, 1] + 7.0
    w, b = fit_linear_svr(x, y, c=1.0, epsilon=0.0)
    np.testing.assert_allclose(w, [0.3, 40.0], rtol=0.02)
    np.testing.assert_allclose(x @ w + b, y, atol=0.05 * y.std())


def test_layout_of_fitted_model_matches(small_catalog):
    history, _ = _known_linear_plant(small_catalog, n=600)
    train, val = split_rows(history, [0.8, 0.2])
    search = grid_search(history, small_catalog, DataType.B, train, val)
    model = fit_models(history, small_catalog, search, DataType.B, train, source="synthetic")
    assert model.layout == FeatureLayout.for_catalog(small_catalog, DataType.B)
    assert model.training["rows"] == len(train) - 1
