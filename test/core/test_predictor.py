from __future__ import annotations

import numpy as np
import pytest

from boiler_ctrl.core.features import DataType, training_set
from boiler_ctrl.core.predictor import MIN_SPREAD_ERRORS, AffineModel, OnlinePredictor
from boiler_ctrl.core.training import fit_models, grid_search, split_rows
from boiler_ctrl.twin.simulate import simulate_history


@pytest.fixture(scope="module")
def setup(catalog):  # type: ignore[no-untyped-def]
    history = simulate_history(catalog, 4, seed=3)
    train, val = split_rows(history, [0.8, 0.2])
    search = grid_search(history, catalog, DataType.C, train, val, lags_grid=(2,))
    return fit_models(history, catalog, search, DataType.C, train, source="twin"), history


def test_affine_form_equals_the_models_prediction_anywhere(setup, catalog):
    model, history = setup
    affine = AffineModel(model, catalog)
    ts = training_set(history, catalog, model.layout)
    rng = np.random.default_rng(0)
    n_u = len(catalog.controllables)
    for i in rng.choice(len(ts.rows), 20, replace=False):
        row = ts.rows[i]
        frames = history.values[row - model.layout.window : row]
        u = rng.uniform(catalog.controllable_lower, catalog.controllable_upper)
        x = np.concatenate([u, ts.x[i, n_u:]])
        np.testing.assert_allclose(affine.gain @ u + affine.offset(frames), model.predict(x), rtol=1e-12, atol=1e-9)


def test_online_prediction_matches_the_batch_features(setup, catalog):
    model, history = setup
    online = OnlinePredictor(model, catalog, compensation_window=50)
    ts = training_set(history, catalog, model.layout)
    by_row = {int(r): i for i, r in enumerate(ts.rows)}
    checked = 0
    for row in range(len(history) - 1):
        prediction = online.observe(int(history.stamps_ns[row]), history.values[row])
        if prediction is None or row + 1 not in by_row:
            continue
        x = ts.x[by_row[row + 1]]
        u_next = x[: len(catalog.controllables)]
        expected = model.predict(x) + prediction.compensation
        np.testing.assert_allclose(prediction.gain @ u_next + prediction.offset, expected, rtol=1e-12, atol=1e-9)
        checked += 1
    assert checked > 500


def test_compensation_with_window_one_adds_the_last_error(setup, catalog):
    model, history = setup
    online = OnlinePredictor(model, catalog, compensation_window=1)
    previous = None
    for row in range(200):
        prediction = online.observe(int(history.stamps_ns[row]), history.values[row])
        if prediction is not None and previous is not None and online.last_error is not None:
            np.testing.assert_allclose(prediction.compensation, online.last_error)
        previous = prediction
    # S = 1 for every target; the buffer keeps enough errors for their spread all the same
    assert (online.compensator.target_windows == 1).all()
    assert online.compensator.filled == online.compensator.window >= MIN_SPREAD_ERRORS


def test_gap_resets_compensation_and_window(setup, catalog):
    model, history = setup
    online = OnlinePredictor(model, catalog)
    for row in range(100):
        online.observe(int(history.stamps_ns[row]), history.values[row])
    assert online.compensator.filled > 0
    late = int(history.stamps_ns[100]) + 10 * int(catalog.tick_s * 1e9)
    assert online.observe(late, history.values[100]) is None  # window refilling after the gap
    assert online.compensator.filled == 0
    assert "gap" in online.compensator.last_reset_reason
