from __future__ import annotations

import numpy as np
import pytest

from boiler_ctrl.core.catalog import catalog_from_document
from boiler_ctrl.core.compensator import ErrorCompensator, compensated_errors
from boiler_ctrl.core.errors import DataError
from boiler_ctrl.core.features import DataType, FeatureLayout, training_set
from boiler_ctrl.core.history import NS_PER_S, PlantHistory
from boiler_ctrl.core.predictor import AffineModel
from boiler_ctrl.core.training import (
    C_RANGE,
    DEFAULT_C,
    EPSILON_MAX,
    FIT_TOL,
    MIN_SOURCE_ROWS,
    SPLIT,
    compensation_choice,
    data_region,
    fit_linear_svr,
    fit_models,
    grid_search,
    split_rows,
    split_rows_by_source,
    train_models,
)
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


def test_every_fit_of_training_runs_on_one_blas_thread(small_catalog, monkeypatch):  # type: ignore[no-untyped-def]
    """Beside other work on 2 cores, OpenBLAS's second thread waited for a core another process
    held and training took 2-6x as long (`bench training`): the ADMM iterations of every fit
    ``train_models`` makes run with ``svr.BLAS_THREADS``, and the limit ends with the fit."""
    from threadpoolctl import threadpool_info

    from boiler_ctrl.core import svr

    def blas_threads() -> set[int]:
        return {int(i["num_threads"]) for i in threadpool_info() if i["user_api"] == "blas"}

    seen: list[set[int]] = []
    check = svr.SvrProblem._check  # called inside the iterations

    def watched(self, *args, **kwargs):  # type: ignore[no-untyped-def]
        seen.append(blas_threads())
        return check(self, *args, **kwargs)

    monkeypatch.setattr(svr.SvrProblem, "_check", watched)
    before = blas_threads()
    history, _ = _known_linear_plant(small_catalog, n=600)
    train_models(history, small_catalog, DataType.C, source="synthetic", lags_grid=(0,))
    assert len(seen) >= 2 and all(threads == {svr.BLAS_THREADS} for threads in seen), seen[:5]
    assert blas_threads() == before


def test_svr_weights_are_in_engineering_units():
    rng = np.random.default_rng(1)
    x = rng.normal([100.0, -3.0], [20.0, 0.1], (2000, 2))
    y = 0.3 * x[:, 0] + 40.0 * x[:, 1] + 7.0
    w, b, gap = fit_linear_svr(x, y, c=1.0, epsilon=0.0)
    assert gap <= FIT_TOL
    np.testing.assert_allclose(w, [0.3, 40.0], rtol=0.02)
    np.testing.assert_allclose(x @ w + b, y, atol=0.05 * y.std())


def test_layout_of_fitted_model_matches(small_catalog):
    history, _ = _known_linear_plant(small_catalog, n=600)
    train, val = split_rows(history, [0.8, 0.2])
    search = grid_search(history, small_catalog, DataType.B, train, val)
    model = fit_models(history, small_catalog, search, DataType.B, train, source="synthetic")
    assert model.layout == FeatureLayout.for_catalog(small_catalog, DataType.B)
    assert model.training["rows"]["used"] == len(train) - 1


def _slow_first_order_plant(catalog, n=1000, seed=3):  # type: ignore[no-untyped-def]
    """A slow process (time constant ~25 ticks) with small moves and measurement noise, as a real
    unit's 10-minute export: next value ~ current value, so persistence is a strong baseline and
    only a converged fit of the (small) input effect beats it."""
    rng = np.random.default_rng(seed)
    n_y, n_u = len(catalog.targets), len(catalog.controllables)
    gain = rng.normal(0, 1.0, (n_y, n_u))
    u_cols, y_cols = catalog.columns(catalog.controllables), catalog.columns(catalog.targets)
    values = np.tile((catalog.valid_min + catalog.valid_max) / 2, (n, 1))
    mid = (catalog.controllable_lower + catalog.controllable_upper) / 2
    u = mid.copy()
    state = np.zeros(n_y)
    for t in range(n):
        u = np.clip(u + rng.normal(0, 0.3, n_u), catalog.controllable_lower, catalog.controllable_upper)
        values[t, u_cols] = u
        state = 0.96 * state + 0.04 * (gain @ (u - mid)) * 5 + rng.normal(0, 0.3, n_y)
        values[t, y_cols] = 100.0 + state + rng.normal(0, 0.2, n_y)
    stamps = np.arange(n, dtype=np.int64) * int(catalog.tick_s) * NS_PER_S
    return PlantHistory(catalog.names, stamps, values)


def test_on_a_slow_process_with_few_rows_every_target_beats_persistence(small_catalog):
    """The outside report: an under-converged fit lost to "next value = current value" on ~1,000
    rows of a slow unit. Persistence is computed here, independently, on the validation rows."""
    history = _slow_first_order_plant(small_catalog)
    train, val = split_rows(history, [0.8, 0.2])
    search = grid_search(history, small_catalog, DataType.C, train, val, lags_grid=(0, 1, 2))
    model = fit_models(history, small_catalog, search, DataType.C, train, source="synthetic")
    ts = training_set(history, small_catalog, model.layout)
    rows = np.isin(ts.rows, val)
    predicted = model.predict(ts.x[rows])
    now = history.values[ts.rows[rows] - 1][:, small_catalog.columns(small_catalog.targets)]
    for k, name in enumerate(small_catalog.targets):
        model_mse = float(np.mean((ts.y[rows, k] - predicted[:, k]) ** 2))
        persistence_mse = float(np.mean((ts.y[rows, k] - now[:, k]) ** 2))
        assert model_mse < 0.9 * persistence_mse, (name, model_mse, persistence_mse)


def test_each_source_keeps_its_share_of_the_validation_rows(small_catalog):
    """History of 1000 rows and a recording of 200 after it: validating on the last 15 % of the
    whole would be the recording alone; by source it is the last 15 % of each."""
    names = small_catalog.names
    stamps = np.concatenate([np.arange(1000), np.arange(2000, 2200)]) * 432 * NS_PER_S
    history = PlantHistory(names, stamps, np.zeros((1200, len(names))))
    train, val = split_rows_by_source(history, [2000 * 432 * NS_PER_S], [0.85, 0.15])
    assert np.array_equal(np.sort(np.concatenate([train, val])), np.arange(1200))
    assert (val < 1000).sum() == 150 and (val >= 1000).sum() == 30
    assert val[val < 1000].min() == 850 and val[val >= 1000].min() == 1170


def test_a_recording_beyond_the_history_widens_the_region_by_its_own_reach(small_catalog):
    """History of 2000 rows with the first controllable in [10, 30], then an identification run
    of 400 rows inside it but for 8 test moves to 35: pooled, those 8 rows fall in the trimmed
    top 0.5 % and the region ends below 30; by source, the run's own trim (2 rows) keeps 35. A
    recording too short for a trim of its own (5 rows at 35) is judged pooled only. Controllables
    no source moved keep the history's range."""
    names = small_catalog.names
    u0 = small_catalog.columns(small_catalog.controllables)[0]
    rng = np.random.default_rng(3)

    def regions(recording: np.ndarray):  # type: ignore[no-untyped-def]
        n = 2000 + recording.size
        values = np.tile((small_catalog.valid_min + small_catalog.valid_max) / 2, (n, 1))
        values[:, u0] = np.concatenate([rng.uniform(10.0, 30.0, 2000), recording])
        stamps = np.concatenate([np.arange(2000), 3000 + np.arange(recording.size)]) * 432 * NS_PER_S
        history = PlantHistory(names, stamps, values)
        layout = FeatureLayout.for_catalog(small_catalog, DataType.C, 0)
        return data_region(history, small_catalog, layout), data_region(
            history, small_catalog, layout, source_starts_ns=[3000 * 432 * NS_PER_S]
        )

    identification = rng.uniform(15.0, 25.0, 400)
    identification[rng.choice(400, 8, replace=False)] = 35.0
    pooled, by_source = regions(identification)
    assert pooled.upper[0] < 30.0 and by_source.upper[0] == pytest.approx(35.0)
    assert pooled.lower[0] - 0.1 < by_source.lower[0] <= pooled.lower[0]  # the history's own trim, nearly the same
    assert np.allclose(by_source.lower[1:], pooled.lower[1:]) and np.allclose(by_source.upper[1:], pooled.upper[1:])
    assert by_source.group_sums.keys() == pooled.group_sums.keys()
    assert 5 < MIN_SOURCE_ROWS <= 400
    pooled, by_source = regions(np.full(5, 35.0))
    assert by_source.upper[0] == pytest.approx(pooled.upper[0]) and pooled.upper[0] < 30.0


def _drifting_plant(catalog, n=2400, seed=5):  # type: ignore[no-untyped-def]
    """The known linear plant, with a slow random-walk bias on the first target (a fouling
    furnace: what the compensator is for) and white noise only on the others."""
    history, _ = _known_linear_plant(catalog, n, seed)
    rng = np.random.default_rng(seed + 1)
    values = history.values.copy()
    col = catalog.columns(catalog.targets)[0]
    values[:, col] += np.cumsum(rng.normal(0, 0.5, n))
    return PlantHistory(history.names, history.stamps_ns, values)


def test_the_verdict_is_given_on_a_test_block_neither_fit_nor_choice_touched(small_catalog):
    history = _drifting_plant(small_catalog)
    model, search = train_models(history, small_catalog, DataType.C, source="synthetic", lags_grid=(0, 1))
    train, val, test = split_rows(history, SPLIT)
    assert search.verdict_on == "test" and model.training["verdict"]["on"] == "test"
    ts = training_set(history, small_catalog, model.layout, test)
    assert search.verdict_rows == ts.rows.size > 0 and ts.rows.min() > max(train.max(), val.max())
    # persistence computed here, independently, on the test rows
    now = history.values[ts.rows - 1][:, small_catalog.columns(small_catalog.targets)]
    for k, fit in enumerate(model.fits):
        assert fit.persistence_mse == pytest.approx(float(np.mean((ts.y[:, k] - now[:, k]) ** 2)))
        assert fit.beats_persistence == (fit.verdict_mse < fit.persistence_mse)


def test_compensation_is_chosen_per_target_and_off_where_it_does_not_help(small_catalog):
    history = _drifting_plant(small_catalog)
    model, search = train_models(history, small_catalog, DataType.C, source="synthetic", lags_grid=(0,))
    windows = [fit.compensation_window for fit in model.fits]
    drifting, white = search.scores[0], search.scores[1:]
    assert windows[0] > 0, drifting.compensation_mse
    assert drifting.compensation_mse[windows[0]] < drifting.compensation_mse[0]
    # a white-noise error gains nothing from the mean of past errors, and loses little: the mean
    # of S errors adds 1/S of their variance, within the noise of a few hundred rows
    for s in white:
        assert s.compensation_mse[s.compensation_window] <= 1.05 * s.compensation_mse[0], s.compensation_mse


def test_a_target_runs_uncompensated_only_where_compensation_is_shown_to_hurt():
    """``compensation_choice``: the best S above 0 unless its squared errors exceed off's by more
    than two standard errors of their mean difference, row by row."""
    rng = np.random.default_rng(8)
    off = rng.normal(0.0, 1.0, 400)
    # within noise: on white errors the mean of the last 50 adds 2 % of their variance (100 rows:
    # about 0.7 standard errors), the last one doubles it
    short = off[:100]
    within = {0: short, 1: short - np.roll(short, 1), 50: short + rng.normal(0.0, np.sqrt(0.02), 100)}
    assert compensation_choice(within) == 50
    # shown to hurt: every S adds a bias the uncompensated model does not have
    hurt = {0: off, 5: off + 0.5, 50: off + 0.4}
    assert compensation_choice(hurt) == 0
    # a drift the compensator removes
    drift = np.cumsum(rng.normal(0.0, 0.3, 400))
    helped = {0: off + drift, 5: off + 0.1 * drift, 50: off + 0.5 * drift}
    assert compensation_choice(helped) == 5
    assert compensation_choice({0: off}) == 0


def test_the_training_compensation_is_the_run_time_compensator(small_catalog):
    """S chosen in training is scored with the errors the run-time compensator would leave."""
    rng = np.random.default_rng(3)
    errors = np.cumsum(rng.normal(0, 1, (300, 2)), axis=0)
    rows = np.concatenate([np.arange(100, 250), np.arange(260, 410)])  # a gap: the compensator starts again
    expected = []
    compensator = ErrorCompensator(2, 7)
    for k in range(errors.shape[0]):
        if k and rows[k] != rows[k - 1] + 1:
            compensator.reset("gap")
        expected.append(errors[k] - compensator.compensation())
        compensator.update(errors[k])
    np.testing.assert_allclose(compensated_errors(errors, rows, 7), np.array(expected), atol=1e-9)


def test_the_grid_grows_where_the_best_sits_on_its_edge(small_catalog):
    """Where the best C of the default grid sits on its edge, the grid grows by decades past it
    until the best is inside (or the bound is reached), and the model says which."""
    history, _ = _known_linear_plant(small_catalog, n=1500, seed=2)
    model, _ = train_models(history, small_catalog, DataType.C, source="synthetic", lags_grid=(1,))
    grew = 0
    for fit in model.fits:
        assert set(DEFAULT_C) <= set(fit.c_searched), fit.c_searched
        grew += len(fit.c_searched) > len(DEFAULT_C)
        if fit.c in (min(DEFAULT_C), max(DEFAULT_C)):  # an edge of the default grid: it grew past it
            assert min(fit.c_searched) < fit.c or max(fit.c_searched) > fit.c, fit
        if not fit.interior:  # only where the grid could not grow further
            assert fit.c >= C_RANGE[1] or fit.c <= C_RANGE[0] or fit.epsilon >= EPSILON_MAX, fit
    assert grew, "this plant's best C lies outside the default grid for some target"


def test_a_test_block_lost_to_an_outage_is_refused_in_numbers(small_catalog):
    history, _ = _known_linear_plant(small_catalog, n=600)
    values = history.values.copy()
    values[-95:, 0] = np.nan  # the analyser failed in the last part of the export
    broken = PlantHistory(history.names, history.stamps_ns, values)
    with pytest.raises(DataError, match=r"the test block holds \d+ rows .*--until"):
        train_models(broken, small_catalog, DataType.C, source="outage", lags_grid=(0,))
