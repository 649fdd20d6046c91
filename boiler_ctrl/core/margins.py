"""What an output limit is held with each tick: its margin, and the recent values a rolling mean
already holds.

**Margins from where the controller operates.** A floor is held on the prediction raised by a
margin, so that the true value keeps to it. A global spread of the errors (their standard
deviation about their mean) cannot see a bias that appears only where the controller now takes
the plant: in a new operating region the model is off the same way tick after tick, and the
compensation (a mean of the last S errors) lags. So the margin of a limit with
``margin_quantile: q`` is the q-quantile of how far the *compensated* prediction, the very
prediction the controller acted on, fell short on the dangerous side over the last
``margin_window`` ticks (prediction above the actual for a floor, below it for a ceiling; never
below 0). A bias in the region the controller has just moved into shows within a few ticks, and
the margin grows with it. Until ``MIN_ERRORS`` such errors exist, the margin is
``margin_sigma`` times the model's validation RMSE. A limit with ``margin_sigma`` alone keeps
the earlier rule (that many spreads of the compensated errors), as configurations recorded
before this rule were held.

**The analyser's own error.** Every error above is the prediction against the *analyser*; the
limit is on the true value, which differs from the reading by the analyser's error (drift,
noise), invisible to the controller by construction. ``analyser_accuracy`` (the instrument's
stated accuracy, in the target's unit; default 0) joins the margin of either rule: added
(``analyser_combination: sum``, the earlier rule), or in quadrature (``quadrature``: the root of
the sum of the squares, as independent uncertainties combine; the prediction's shortfall and
the analyser's error have separate causes). On the second plant (analyser drift and noise of
about 0.06 % O2 together), the quantile alone left the true O2 below its floor on a quarter of
the ticks while the predictions were unbiased. Added, the true O2 went below its floor on under
1 % of the ticks on either plant, where 5 % is the aim; in quadrature on up to 3.9 % on the twin
(its O2 held lower, nearer the true-gain QP's) and up to 7.3 % on the second plant, whose probes
drift: the errors are not independent there, and a real plant cannot measure which it has. So
the configurations here add it (README).

**Rolling means.** A permit written as a ceiling on a rolling mean (``mean_over_ticks: N``)
holds the next value to ``(n + 1) max - sum`` of the n <= N - 1 values already in the window.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from boiler_ctrl.core.config import ControllerConfig
from boiler_ctrl.core.errors import DataError

MIN_ERRORS = 10  # compensated errors before their own quantile replaces the cold-start margin


@dataclass(frozen=True)
class SideRule:
    """How one side (floor or ceiling) of one target's limit takes its margin."""

    sigma: float  # cold start (and the earlier rule): this many spreads
    quantile: float | None  # None: the earlier rule, sigma spreads of the compensated errors
    window: int
    accuracy: float = 0.0  # the analyser's stated accuracy
    quadrature: bool = False  # joined in quadrature (else added)

    def join(self, margin: float) -> float:
        """The margin with the analyser's accuracy joined."""
        return math.hypot(margin, self.accuracy) if self.quadrature else margin + self.accuracy


@dataclass(frozen=True)
class LimitContext:
    """Per target, this tick: the margin a floor is raised by (``margin_low``) and a ceiling
    lowered by (``margin_high``), and for rolling-mean limits the sum and count of the values
    already in the window (count 0 where no rolling mean applies)."""

    margin_low: np.ndarray
    margin_high: np.ndarray
    window_sum: np.ndarray
    window_count: np.ndarray

    @classmethod
    def from_spread(cls, config: ControllerConfig, spread: np.ndarray) -> LimitContext:
        """The earlier rule, ``margin_sigma`` spreads, for a prediction recorded before this record
        existed (its configuration has no quantiles or rolling means)."""
        spread = np.maximum(np.nan_to_num(np.asarray(spread, dtype=float), nan=0.0), 0.0)
        low, high = side_rules(config, spread.size)
        margin_low, margin_high, zeros = np.zeros(spread.size), np.zeros(spread.size), np.zeros(spread.size)
        for target, rule in low.items():
            margin_low[target] = rule.join(rule.sigma * spread[target])
        for target, rule in high.items():
            margin_high[target] = rule.join(rule.sigma * spread[target])
        return cls(margin_low, margin_high, zeros, zeros.copy())

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        return self.margin_low, self.margin_high, self.window_sum, self.window_count


def recorded_context(
    config: ControllerConfig,
    spread: np.ndarray,
    margin_low: Sequence[float],
    margin_high: Sequence[float],
    window_sum: Sequence[float],
    window_count: Sequence[float],
) -> LimitContext:
    """The context a recorded prediction carries; one recorded before the fields existed (they
    come empty) was held by the earlier rule, rebuilt from its spread. Raises DataError for
    arrays of the wrong length."""
    n = np.asarray(spread).size
    arrays = [np.asarray(a, dtype=float) for a in (margin_low, margin_high, window_sum, window_count)]
    if all(a.size == 0 for a in arrays):
        return LimitContext.from_spread(config, spread)
    if any(a.shape != (n,) for a in arrays):
        raise DataError(f"prediction margins or windows: expected {n} values per target")
    return LimitContext(*arrays)


def side_rules(config: ControllerConfig, n_targets: int) -> tuple[dict[int, SideRule], dict[int, SideRule]]:
    """The margin rule of each limited target's floor and ceiling (config validation makes sure
    one side of one target has one rule)."""
    low: dict[int, SideRule] = {}
    high: dict[int, SideRule] = {}
    for o in config.outputs:
        rule = SideRule(
            o.margin_sigma,
            o.margin_quantile,
            o.margin_window,
            o.analyser_accuracy,
            o.analyser_combination == "quadrature",
        )
        if np.isfinite(o.lower):
            low[o.target] = rule
        if np.isfinite(o.upper):
            high[o.target] = rule
    return low, high


class LimitTracker:
    """Keeps the recent compensated errors and target values, and gives each tick's
    :class:`LimitContext`.

    Args:
        config: its output limits say which targets and sides need what.
        validation_rmse: (targets,) the model's validation RMSE: the cold-start spread.
    """

    def __init__(self, config: ControllerConfig, validation_rmse: np.ndarray) -> None:
        n = validation_rmse.size
        self.n_targets = n
        self.low, self.high = side_rules(config, n)
        self.validation_rmse = np.nan_to_num(np.asarray(validation_rmse, dtype=float), nan=0.0)
        longest = max((r.window for r in (*self.low.values(), *self.high.values())), default=1)
        self.errors: deque[np.ndarray] = deque(maxlen=max(longest, MIN_ERRORS))
        self.windows = {o.target: o.mean_over_ticks for o in config.outputs if o.mean_over_ticks > 1}
        self.values: deque[np.ndarray] = deque(maxlen=max((*self.windows.values(), 2)) - 1)
        self.errors_seen = self.values_seen = 0  # appended in all (an audit tells from them when a window is refilled)

    def observe(self, targets_now: np.ndarray, compensated_error: np.ndarray | None) -> None:
        """This frame's target values, and the error of the compensated prediction made for it
        (actual - predicted; None when there was none)."""
        if compensated_error is not None and np.isfinite(compensated_error).all():
            self.errors.append(np.asarray(compensated_error, dtype=float).copy())
            self.errors_seen += 1
        if np.isfinite(targets_now).all():
            self.values.append(np.asarray(targets_now, dtype=float).copy())
            self.values_seen += 1

    def context(self, spread: np.ndarray) -> LimitContext:
        """This tick's margins (``spread``: the compensated errors' spread, for the earlier rule)
        and rolling-window sums."""
        low, high = np.zeros(self.n_targets), np.zeros(self.n_targets)
        errors = np.array(self.errors) if self.errors else np.zeros((0, self.n_targets))
        for target, rule in self.low.items():
            low[target] = self._margin(rule, target, errors, spread, shortfall=-1.0)
        for target, rule in self.high.items():
            high[target] = self._margin(rule, target, errors, spread, shortfall=1.0)
        window_sum, window_count = np.zeros(self.n_targets), np.zeros(self.n_targets)
        values = np.array(self.values) if self.values else np.zeros((0, self.n_targets))
        for target, n in self.windows.items():
            recent = values[-(n - 1) :, target] if len(values) else values[:, target]
            window_sum[target], window_count[target] = float(recent.sum()), float(recent.size)
        return LimitContext(low, high, window_sum, window_count)

    def _margin(self, rule: SideRule, target: int, errors: np.ndarray, spread: np.ndarray, shortfall: float) -> float:
        """``shortfall`` -1 for a floor (the actual below the prediction is the danger), +1 for
        a ceiling."""
        if rule.quantile is None:
            return rule.join(float(rule.sigma * max(float(np.nan_to_num(spread[target], nan=0.0)), 0.0)))
        recent = errors[-rule.window :, target]
        if recent.size < MIN_ERRORS:
            return rule.join(float(rule.sigma * self.validation_rmse[target]))
        return rule.join(max(0.0, float(np.quantile(shortfall * recent, rule.quantile))))
