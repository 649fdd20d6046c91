"""Output-limit margins from the errors where the controller operates, and rolling-mean permits."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from boiler_ctrl.core.catalog import catalog_from_document
from boiler_ctrl.core.config import config_from_document
from boiler_ctrl.core.errors import ConfigError
from boiler_ctrl.core.margins import MIN_ERRORS, LimitContext, LimitTracker
from boiler_ctrl.core.qp import OsqpController, TickProblem
from test.conftest import small_catalog_document
from test.core.test_qp import BASE_CONFIG


def _setup(outputs):  # type: ignore[no-untyped-def]
    catalog = catalog_from_document(small_catalog_document())
    document = copy.deepcopy(BASE_CONFIG)
    document["constraints"]["outputs"] = outputs
    return catalog, config_from_document(document, catalog)


def test_a_bias_where_the_controller_went_raises_the_floor_a_spread_never_sees():
    """The compensated prediction overestimating O2 by 0.3 tick after tick (a region the model
    does not know): the errors' spread about their mean is small, so margin_sigma holds the floor
    almost on the prediction; the quantile of the shortfalls holds it 0.3 higher."""
    catalog, config = _setup([{"group": "flue_o2", "min": 2.0, "margin_sigma": 2.0, "margin_quantile": 0.95}])
    _, legacy = _setup([{"group": "flue_o2", "min": 2.0, "margin_sigma": 2.0}])
    n_y = len(catalog.targets)
    o2 = catalog.targets.index("o2_a")
    rmse = np.full(n_y, 0.05)
    tracker, old = LimitTracker(config, rmse), LimitTracker(legacy, rmse)
    rng = np.random.default_rng(1)
    targets = np.full(n_y, 3.0)
    assert tracker.context(np.zeros(n_y)).margin_low[o2] == pytest.approx(2.0 * 0.05)  # cold start
    errors = []
    for _ in range(60):
        error = np.zeros(n_y)
        error[o2] = -0.3 + rng.normal(0, 0.02)  # actual below the compensated prediction
        errors.append(error)
        tracker.observe(targets, error)
        old.observe(targets, error)
    spread = np.std(np.array(errors), axis=0, ddof=1)
    assert tracker.context(spread).margin_low[o2] >= 0.3
    assert old.context(spread).margin_low[o2] < 0.1


def test_the_cold_start_and_a_non_finite_error_are_handled():
    catalog, config = _setup([{"group": "flue_o2", "min": 2.0, "margin_sigma": 3.0, "margin_quantile": 0.9}])
    n_y = len(catalog.targets)
    tracker = LimitTracker(config, np.full(n_y, 0.1))
    for _ in range(MIN_ERRORS - 1):
        tracker.observe(np.full(n_y, 3.0), np.full(n_y, np.nan))  # a bad frame's error never counts
    assert tracker.context(np.zeros(n_y)).margin_low[catalog.targets.index("o2_b")] == pytest.approx(0.3)


def test_a_permit_on_a_rolling_mean_holds_the_next_value_to_what_keeps_the_mean():
    """mean_over_ticks 4, max 300: three values of 310 already in the window leave 270 for the next."""
    catalog, config = _setup([{"signal": "zone_0_t", "max": 300.0, "mean_over_ticks": 4}])
    n_y, n_u = len(catalog.targets), len(catalog.controllables)
    zone = catalog.targets.index("zone_0_t")
    tracker = LimitTracker(config, np.zeros(n_y))
    for value in (290.0, 310.0, 310.0, 310.0):
        targets = np.full(n_y, 1000.0)
        targets[zone] = value
        tracker.observe(targets, None)
    context = tracker.context(np.zeros(n_y))
    assert context.window_count[zone] == 3 and context.window_sum[zone] == pytest.approx(930.0)
    gain = np.zeros((n_y, n_u))
    gain[zone, :] = 1.0  # more of every controllable heats zone 0
    u_now = (catalog.controllable_lower + catalog.controllable_upper) / 2
    offset = np.full(n_y, 1000.0)
    offset[zone] = 280.0 - u_now.sum()  # the prediction at u_now: 280
    frame = (catalog.valid_min + catalog.valid_max) / 2
    frame[catalog.index["coal_dem"]] = u_now[
        [catalog.controllables.index(m) for m in catalog.groups["coal_feeders"].members]
    ].sum()
    controller = OsqpController(catalog, config, gain)
    held = controller.builder.limits_with_margin(TickProblem(offset, u_now, frame, context))
    assert held.min() == pytest.approx(4 * 300.0 - 930.0)
    solution = controller.solve(TickProblem(offset, u_now, frame, context))
    assert solution.accepted, solution.reason
    assert (gain @ solution.values + offset)[zone] <= 270.0 + 1e-3


def test_a_rolling_floor_and_two_margins_on_one_side_are_refused():
    with pytest.raises(ConfigError, match="rolling mean"):
        _setup([{"group": "flue_o2", "min": 2.0, "mean_over_ticks": 8}])
    with pytest.raises(ConfigError, match="one margin"):
        _setup(
            [
                {"group": "flue_o2", "min": 2.0, "margin_sigma": 2.0},
                {"signal": "o2_a", "min": 1.5, "margin_quantile": 0.9},
            ]
        )


def test_a_prediction_recorded_before_margins_existed_keeps_the_earlier_rule():
    from boiler_ctrl.core.margins import recorded_context

    catalog, config = _setup([{"group": "flue_o2", "min": 2.0, "margin_sigma": 2.0}])
    n_y = len(catalog.targets)
    spread = np.full(n_y, 0.1)
    context = recorded_context(config, spread, (), (), (), ())
    assert context.margin_low[catalog.targets.index("o2_a")] == pytest.approx(0.2)
    assert isinstance(context, LimitContext) and not context.window_count.any()


def test_the_analysers_accuracy_is_added_to_the_margin_under_either_rule():
    """The errors are measured against the analyser, so an unbiased prediction of the reading
    says nothing of the analyser's own error: ``analyser_accuracy`` is added to the cold start,
    to the quantile of the shortfalls and to the earlier rule's spreads."""
    accuracy = 0.1
    catalog, config = _setup(
        [
            {
                "group": "flue_o2",
                "min": 2.0,
                "margin_sigma": 2.0,
                "margin_quantile": 0.95,
                "analyser_accuracy": accuracy,
            }
        ]
    )
    _, legacy = _setup([{"group": "flue_o2", "min": 2.0, "margin_sigma": 2.0, "analyser_accuracy": accuracy}])
    n_y = len(catalog.targets)
    o2 = catalog.targets.index("o2_a")
    rmse = np.full(n_y, 0.05)
    tracker, old = LimitTracker(config, rmse), LimitTracker(legacy, rmse)
    assert tracker.context(np.zeros(n_y)).margin_low[o2] == pytest.approx(2.0 * 0.05 + accuracy)
    rng = np.random.default_rng(2)
    errors = np.zeros((60, n_y))
    errors[:, o2] = rng.normal(0, 0.04, 60)  # unbiased predictions of the reading
    for error in errors:
        tracker.observe(np.full(n_y, 3.0), error)
        old.observe(np.full(n_y, 3.0), error)
    shortfall = np.quantile(-errors[-50:, o2], 0.95)
    assert tracker.context(np.zeros(n_y)).margin_low[o2] == pytest.approx(shortfall + accuracy)
    spread = np.full(n_y, 0.04)
    assert old.context(spread).margin_low[o2] == pytest.approx(2.0 * 0.04 + accuracy)
    assert LimitContext.from_spread(legacy, spread).margin_low[o2] == pytest.approx(2.0 * 0.04 + accuracy)


def test_in_quadrature_the_accuracy_joins_the_margin_as_an_independent_uncertainty():
    """``analyser_combination: quadrature``: the root of the sum of the squares, under every rule;
    without the key the accuracy is added (configurations recorded before the key keep their
    margins, which the audit derives again)."""
    accuracy, rmse_o2 = 0.1, 0.05
    limit = {"group": "flue_o2", "min": 2.0, "margin_sigma": 2.0, "analyser_accuracy": accuracy}
    catalog, quadrature = _setup([{**limit, "margin_quantile": 0.95, "analyser_combination": "quadrature"}])
    _, added = _setup([{**limit, "margin_quantile": 0.95}])
    _, legacy = _setup([{**limit, "analyser_combination": "quadrature"}])
    n_y = len(catalog.targets)
    o2 = catalog.targets.index("o2_a")
    rmse = np.full(n_y, rmse_o2)
    tracker, plain = LimitTracker(quadrature, rmse), LimitTracker(added, rmse)
    assert tracker.context(np.zeros(n_y)).margin_low[o2] == pytest.approx(np.hypot(2.0 * rmse_o2, accuracy))
    assert plain.context(np.zeros(n_y)).margin_low[o2] == pytest.approx(2.0 * rmse_o2 + accuracy)
    errors = np.zeros((60, n_y))
    errors[:, o2] = np.random.default_rng(4).normal(0, 0.2, 60)
    for error in errors:
        tracker.observe(np.full(n_y, 3.0), error)
    shortfall = np.quantile(-errors[-50:, o2], 0.95)
    assert tracker.context(np.zeros(n_y)).margin_low[o2] == pytest.approx(np.hypot(shortfall, accuracy))
    assert shortfall < tracker.context(np.zeros(n_y)).margin_low[o2] < shortfall + accuracy
    spread = np.full(n_y, 0.04)
    assert LimitContext.from_spread(legacy, spread).margin_low[o2] == pytest.approx(np.hypot(0.08, accuracy))


def test_an_analyser_combination_other_than_sum_or_quadrature_is_refused():
    with pytest.raises(ConfigError, match=r"outputs\[0\]\.analyser_combination must be 'sum' or 'quadrature'"):
        _setup([{"group": "flue_o2", "min": 2.0, "margin_sigma": 2.0, "analyser_combination": "rss"}])


def test_an_analyser_accuracy_must_be_a_number_not_below_zero():
    with pytest.raises(ConfigError, match=r"analyser_accuracy"):
        _setup([{"group": "flue_o2", "min": 2.0, "margin_sigma": 2.0, "analyser_accuracy": -0.1}])


def test_an_analyser_accuracy_of_a_tenth_of_the_valid_range_is_taken_for_a_typo():
    with pytest.raises(ConfigError, match=r"analyser_accuracy 1000 .*valid range"):
        _setup([{"group": "flue_o2", "min": 2.0, "margin_sigma": 2.0, "analyser_accuracy": 1000}])
