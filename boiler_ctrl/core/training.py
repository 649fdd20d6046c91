"""Offline training: one linear epsilon-SVR per target, hyperparameters by chronological grid search,
each fit solved to a certified tolerance of its own objective (``core.svr``), every model compared
with persistence and ridge on the same validation rows.

The exported model is a plain affine map (see ``core.model``); scikit-learn serves only the ridge
baseline, offline.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from boiler_ctrl.core.catalog import Catalog, Role
from boiler_ctrl.core.compensator import compensated_errors
from boiler_ctrl.core.config import InputPolicy
from boiler_ctrl.core.errors import DataError
from boiler_ctrl.core.features import (
    ROW_PROBLEMS,
    DataType,
    FeatureLayout,
    TrainingSet,
    row_problems,
    training_rows,
    training_set,
)
from boiler_ctrl.core.history import PlantHistory, iso_from_ns
from boiler_ctrl.core.model import VALIDITY_QUANTILE, LinearModelSet, TargetFit, ValidityRegion, mape_pct
from boiler_ctrl.core.screening import BadStretch, policy_document, screen
from boiler_ctrl.core.svr import SvrProblem

DEFAULT_LAGS = (0, 1, 2, 3)
DEFAULT_C = (0.01, 0.1, 1.0)
DEFAULT_EPSILON = (0.0, 0.1)  # in units of the target's standard deviation
SEARCH_TOL = 1e-3  # relative duality gap of each fit in the search (enough to rank candidates)
FIT_TOL = 1e-4  # relative duality gap of the model's own fit
MAX_ITER = 5_000
RIDGE_ALPHAS = tuple(np.logspace(-4, 3, 8))
NO_WINDOW = "no complete lag window before it (the start of a run, or after a gap or a bad row)"
SOLVER = "linear epsilon-SVR primal by ADMM, stopped at a certified relative duality gap"
C_RANGE = (1e-4, 1e3)  # the grid grows by decades inside this where the best C sits on its edge
EPSILON_MAX = 1.0  # standard deviations of the target
GROWTH_ROUNDS = 4
MIN_SOURCE_ROWS = 200  # a source's own quantile box counts once its 0.5 % trim holds a row a side
COMPENSATION_GRID = (0, 1, 2, 5, 10, 20, 50)  # S tried per target; 0: uncompensated
SPLIT = (0.70, 0.15, 0.15)  # training, validation, test: consecutive blocks in time within each source
VERDICT_TEXT = {
    "test": "the last block of each source: rows neither the fit nor the choice of lags, C, epsilon and S touched",
    "validation": "the validation rows the choice was made on (no test block: a number biased towards the model)",
}


@dataclass(frozen=True)
class Standardiser:
    mean: np.ndarray
    scale: np.ndarray

    @classmethod
    def fit(cls, data: np.ndarray) -> Standardiser:
        scale = data.std(axis=0)
        return cls(data.mean(axis=0), np.where(scale > 1e-12, scale, 1.0))

    def apply(self, data: np.ndarray) -> np.ndarray:
        return np.asarray((data - self.mean) / self.scale)


@dataclass(frozen=True)
class Scaled:
    """A training set standardised, and how to map a fit back to engineering units."""

    problem: SvrProblem
    sx: Standardiser
    sy: Standardiser

    @classmethod
    def of(cls, ts: TrainingSet) -> Scaled:
        sx, sy = Standardiser.fit(ts.x), Standardiser.fit(ts.y)
        return cls(SvrProblem(sx.apply(ts.x), sy.apply(ts.y)), sx, sy)

    def unscale(
        self, weights: np.ndarray, intercepts: np.ndarray, targets: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Standardised ``(features, columns)`` weights and intercepts -> ``(columns, features)`` in
        units; column ``j`` is of target ``targets[j]`` (default: one column per target)."""
        targets = np.arange(self.sy.scale.size) if targets is None else np.asarray(targets)
        scale, mean = self.sy.scale[targets], self.sy.mean[targets]
        w = (weights / self.sx.scale[:, None]) * scale[None, :]
        b = mean + scale * intercepts - self.sx.mean @ w
        return np.ascontiguousarray(w.T), np.asarray(b)

    def rescale(self, coefficients: np.ndarray) -> np.ndarray:
        """The inverse of :meth:`unscale`: ``(targets, features + 1)`` in units -> standardised
        ``(features + 1, targets)`` (a start for a fit on these rows)."""
        w, b = coefficients[:, :-1].T, coefficients[:, -1]
        weights = w * self.sx.scale[:, None] / self.sy.scale[None, :]
        intercepts = (b + self.sx.mean @ w - self.sy.mean) / self.sy.scale
        return np.vstack([weights, intercepts])


def fit_linear_svr(
    x: np.ndarray, y: np.ndarray, *, c: float, epsilon: float, tol: float = FIT_TOL
) -> tuple[np.ndarray, float, float]:
    """One linear epsilon-SVR in engineering units: ``x`` (n, features), ``y`` (n,), ``epsilon`` in
    standard deviations of ``y``. Returns (weights (features,), intercept, certified relative
    duality gap reached)."""
    ts = TrainingSet(np.asarray(x, dtype=float), np.asarray(y, dtype=float).reshape(-1, 1), np.arange(len(y)))
    scaled = Scaled.of(ts)
    fit = scaled.problem.fit(np.array([c]), np.array([epsilon]), tol=tol, max_iter=MAX_ITER)
    weights, intercepts = scaled.unscale(fit.weights, fit.intercepts)
    return weights[0], float(intercepts[0]), float(fit.gap[0])


@dataclass(frozen=True)
class TargetScore:
    """One target: the choice made on the validation rows, and the verdict on the verdict rows
    (the test block when there is one: rows neither the fit nor the choice touched), with
    persistence and ridge on those same rows."""

    mse: float  # the chosen fit on the validation rows, uncompensated (the selection score)
    mape_pct: float
    c: float
    epsilon: float
    search_gap: float  # certified relative duality gap of the fit scored
    c_searched: tuple[float, ...]  # every C tried for this target, ascending
    epsilon_searched: tuple[float, ...]
    compensation_window: int  # S chosen on the validation rows; 0: off
    compensation_mse: dict[int, float]  # validation MSE per S tried (0: uncompensated)
    verdict_mse: float  # the model as it runs (compensated with its S) on the verdict rows
    verdict_uncompensated_mse: float
    verdict_mape_pct: float
    persistence_mse: float  # on the verdict rows
    persistence_mape_pct: float
    ridge_mse: float  # on the verdict rows, ridge fitted on the training rows

    @property
    def beats_persistence(self) -> bool:
        return self.verdict_mse < self.persistence_mse


@dataclass(frozen=True)
class SearchResult:
    lags: int
    scores: tuple[TargetScore, ...]
    validation_rows: int  # the same rows for every candidate
    verdict_rows: int
    verdict_on: str  # "test" (a block neither fit nor choice touched) or "validation" (no test block given)
    table: list[dict[str, float]]  # one row per (lags, C, epsilon, target) tried
    coefficients: np.ndarray  # (targets, features + 1) the chosen fits in units, weights then intercept

    @property
    def c(self) -> np.ndarray:
        return np.array([s.c for s in self.scores])

    @property
    def epsilon(self) -> np.ndarray:
        return np.array([s.epsilon for s in self.scores])


@dataclass
class _Candidates:
    """Every (epsilon, C) fitted for each target on one layout: metrics on the validation rows and
    the standardised coefficients."""

    points: list[list[tuple[float, float]]]
    mse: list[list[float]]
    mape: list[list[float]]
    gap: list[list[float]]
    theta: list[list[np.ndarray]]

    @classmethod
    def empty(cls, k: int) -> _Candidates:
        return cls(
            [[] for _ in range(k)],
            [[] for _ in range(k)],
            [[] for _ in range(k)],
            [[] for _ in range(k)],
            [[] for _ in range(k)],
        )

    def best(self, k: int) -> int:
        return int(np.argmin(self.mse[k]))

    def add(self, scaled: Scaled, val: TrainingSet, columns: list[tuple[int, float, float]], fit: Any) -> None:
        weights, intercepts = scaled.unscale(fit.weights, fit.intercepts, np.array([k for k, _, _ in columns]))
        for j, (k, eps, c) in enumerate(columns):
            predicted = val.x @ weights[j] + intercepts[j]
            self.points[k].append((eps, c))
            self.mse[k].append(float(np.mean((val.y[:, k] - predicted) ** 2)))
            self.mape[k].append(mape_pct(val.y[:, k], predicted))
            self.gap[k].append(float(fit.gap[j]))
            self.theta[k].append(np.append(fit.weights[:, j], fit.intercepts[j]))


def grid_search(
    history: PlantHistory,
    catalog: Catalog,
    data_type: DataType,
    train_rows: np.ndarray,
    val_rows: np.ndarray,
    *,
    test_rows: np.ndarray | None = None,
    lags_grid: Sequence[int] = DEFAULT_LAGS,
    c_grid: Sequence[float] = DEFAULT_C,
    epsilon_grid: Sequence[float] = DEFAULT_EPSILON,
    compensation_grid: Sequence[int] = COMPENSATION_GRID,
    progress: Callable[[int], None] | None = None,
) -> SearchResult:
    """Fit on ``train_rows``; choose lags (shared by all targets: one feature layout), C and
    epsilon (per target; the grid grows by a decade where the best sits on its edge, within
    ``C_RANGE`` and ``EPSILON_MAX``) and the compensation window S (per target, 0 = off) on
    ``val_rows``, every candidate scored on the same rows (those every layout can predict);
    give the verdict on ``test_rows`` (without them: on the validation rows, a number biased
    towards the model) against persistence and ridge on the same rows. Rows are history rows
    of predicted ticks.

    Raises DataError when a split holds no usable rows (the message says why, in numbers).
    """
    lags_options = tuple(lags_grid) if data_type is DataType.C else (0,)
    layouts = {lags: FeatureLayout.for_catalog(catalog, data_type, lags) for lags in lags_options}
    # a longer window's rows are a subset of a shorter one's: the longest decides the common rows
    common = np.intersect1d(val_rows, training_rows(history, catalog, layouts[max(lags_options)]))
    _enough("validation", common.size, np.size(val_rows))
    table: list[dict[str, float]] = []
    best: tuple[float, int, Scaled, TrainingSet, TrainingSet, _Candidates] | None = None
    for lags, layout in layouts.items():
        # one layout's features at a time: a long export's every lag set at once would not fit in memory
        train = training_set(history, catalog, layout, np.asarray(train_rows))
        val = training_set(history, catalog, layout, common)
        if train.rows.size == 0:
            raise DataError("the training split holds no usable rows; give more history")
        scaled = Scaled.of(train)
        k = train.y.shape[1]
        candidates = _Candidates.empty(k)
        _fit_columns(scaled, val, candidates, [(j, e, c) for e in epsilon_grid for c in c_grid for j in range(k)])
        if progress is not None:
            progress(1)
        chosen = np.array([candidates.mse[j][candidates.best(j)] for j in range(k)])
        # lags are shared: compare layouts by the mean of per-target MSE relative to the target's variance
        score = float(np.mean(chosen / np.maximum(val.y.var(axis=0), 1e-12)))
        if best is None or score < best[0]:
            best = (score, lags, scaled, train, val, candidates)
        table += _table(lags, candidates)
        del train, val, scaled
    assert best is not None
    _, lags, scaled, train, val, candidates = best
    _grow(scaled, val, candidates)
    table = [row for row in table if row["lags"] != lags] + _table(lags, candidates)
    k = train.y.shape[1]
    picks = [candidates.best(j) for j in range(k)]
    theta = np.column_stack([candidates.theta[j][picks[j]] for j in range(k)])
    weights, intercepts = scaled.unscale(theta[:-1], theta[-1])
    coefficients = np.hstack([weights, intercepts[:, None]])
    verdict = training_set(history, catalog, layouts[lags], common if test_rows is None else np.asarray(test_rows))
    _enough("test", verdict.rows.size, np.size(common if test_rows is None else test_rows))
    scores = _scores(history, catalog, train, val, verdict, candidates, picks, coefficients, compensation_grid)
    return SearchResult(
        lags,
        scores,
        int(common.size),
        int(verdict.rows.size),
        "validation" if test_rows is None else "test",
        table,
        coefficients,
    )


MIN_SPLIT_ROWS = 10  # predictable rows a validation or test block needs for its numbers to mean anything


def _enough(block: str, predictable: int, rows: int) -> None:
    """Raise DataError, in numbers, when a block holds too few rows a model can be scored on."""
    if predictable < MIN_SPLIT_ROWS:
        raise DataError(
            f"the {block} block holds {predictable} rows a model can be scored on (of its {rows}; at least "
            f"{MIN_SPLIT_ROWS} needed): give more history or, where the data ends in an outage or bad data, end the "
            "window before it (--until)"
        )


def _fit_columns(
    scaled: Scaled, val: TrainingSet, candidates: _Candidates, columns: list[tuple[int, float, float]]
) -> None:
    """Fit every (target, epsilon, C) column in one run and add them to ``candidates``."""
    fit = scaled.problem.fit(
        np.array([c for _, _, c in columns]),
        np.array([e for _, e, _ in columns]),
        targets=np.array([j for j, _, _ in columns]),
        tol=SEARCH_TOL,
        max_iter=MAX_ITER,
    )
    candidates.add(scaled, val, columns, fit)


def _grow(scaled: Scaled, val: TrainingSet, candidates: _Candidates) -> None:
    """Extend each target's grid by a decade where its best point sits on an edge (C up or down,
    epsilon up), within ``C_RANGE`` and ``EPSILON_MAX``, until every best is interior or at a
    bound (at most ``GROWTH_ROUNDS`` rounds)."""
    for _ in range(GROWTH_ROUNDS):
        columns: list[tuple[int, float, float]] = []
        for j, points in enumerate(candidates.points):
            eps, c = points[candidates.best(j)]
            cs = sorted({p[1] for p in points if p[0] == eps})
            es = sorted({p[0] for p in points if p[1] == c})
            tries = []
            if c >= cs[-1] and c * 10 <= C_RANGE[1] * (1 + 1e-9):
                tries.append((eps, c * 10))
            if c <= cs[0] and c / 10 >= C_RANGE[0] * (1 - 1e-9):
                tries.append((eps, c / 10))
            if eps > 0 and eps >= es[-1] and eps * 10 <= EPSILON_MAX * (1 + 1e-9):
                tries.append((eps * 10, c))
            columns += [(j, e, cc) for e, cc in tries if (e, cc) not in points]
        if not columns:
            return
        _fit_columns(scaled, val, candidates, columns)


def _table(lags: int, candidates: _Candidates) -> list[dict[str, float]]:
    return [
        {"lags": lags, "C": c, "epsilon": eps, "target": j, "mse": mse, "gap": gap}
        for j, points in enumerate(candidates.points)
        for (eps, c), mse, gap in zip(points, candidates.mse[j], candidates.gap[j], strict=True)
    ]


def _scores(
    history: PlantHistory,
    catalog: Catalog,
    train: TrainingSet,
    val: TrainingSet,
    verdict: TrainingSet,
    candidates: _Candidates,
    picks: list[int],
    coefficients: np.ndarray,
    compensation_grid: Sequence[int],
) -> tuple[TargetScore, ...]:
    """Per target: S chosen on the validation rows (the compensated error of the chosen fit, as
    the run-time compensator makes it), then the verdict on ``verdict`` rows: the model as it
    runs against persistence (the target as it is now) and ridge on the same features, same rows."""
    from sklearn.linear_model import RidgeCV

    def errors(ts: TrainingSet) -> np.ndarray:
        return np.asarray(ts.y - (ts.x @ coefficients[:, :-1].T + coefficients[:, -1]))

    # the compensator runs on in time: at the start of the validation rows it already holds the
    # training rows' last errors (not scored), and the validation rows' errors come before the test block's
    lead = train.rows[train.rows < val.rows.min()] if val.rows.size else train.rows[:0]
    lead_at = np.isin(train.rows, lead[-max(compensation_grid, default=0) :]) if lead.size else train.rows < 0
    joined = np.concatenate([train.rows[lead_at], val.rows, verdict.rows])
    order = np.argsort(joined, kind="stable")
    joined_rows, keep = np.unique(joined[order], return_index=True)
    joined_errors = np.vstack([errors(_rows_of(train, lead_at)), errors(val), errors(verdict)])[order][keep]
    at_val = np.isin(joined_rows, val.rows)
    at_verdict = np.isin(joined_rows, verdict.rows)
    compensated = {s: compensated_errors(joined_errors, joined_rows, s) for s in sorted({0, *compensation_grid})}
    now = history.values[verdict.rows - 1][:, catalog.columns(catalog.targets)]  # frame t: a window never crosses a gap
    sx, sy = Standardiser.fit(train.x), Standardiser.fit(train.y)
    ridge = RidgeCV(alphas=RIDGE_ALPHAS).fit(sx.apply(train.x), sy.apply(train.y))
    # (one target: RidgeCV predicts a 1-D array)
    ridge_pred = ridge.predict(sx.apply(verdict.x)).reshape(verdict.rows.size, -1) * sy.scale + sy.mean
    scores = []
    for k in range(train.y.shape[1]):
        by_window = {s: float(np.mean(e[at_val, k] ** 2)) for s, e in compensated.items()}
        window = compensation_choice({s: e[at_val, k] for s, e in compensated.items()})
        run_error = compensated[window][at_verdict, k]
        actual = verdict.y[:, k]
        pick = picks[k]
        eps, c = candidates.points[k][pick]
        scores.append(
            TargetScore(
                mse=candidates.mse[k][pick],
                mape_pct=candidates.mape[k][pick],
                c=float(c),
                epsilon=float(eps),
                search_gap=candidates.gap[k][pick],
                c_searched=tuple(sorted({p[1] for p in candidates.points[k] if p[0] == eps})),
                epsilon_searched=tuple(sorted({p[0] for p in candidates.points[k] if p[1] == c})),
                compensation_window=int(window),
                compensation_mse=by_window,
                verdict_mse=float(np.mean(run_error**2)),
                verdict_uncompensated_mse=float(np.mean(compensated[0][at_verdict, k] ** 2)),
                verdict_mape_pct=mape_pct(actual, actual - run_error),
                persistence_mse=float(np.mean((actual - now[:, k]) ** 2)),
                persistence_mape_pct=mape_pct(actual, now[:, k]),
                ridge_mse=float(np.mean((actual - ridge_pred[:, k]) ** 2)),
            )
        )
    return tuple(scores)


def compensation_choice(errors_by_window: dict[int, np.ndarray]) -> int:
    """The S a target runs with, from its validation errors under each S tried (0: off): the best
    S above 0, unless its squared errors are worse than off's by more than twice the standard
    error of their mean difference (row by row, the same rows). So a target runs uncompensated
    only where compensation is shown to hurt, not where the two are within noise: the validation
    rows of a history with a recording appended are mostly base control, where the model is
    unbiased, and off won there by a hair; in closed loop, in the region the controller took the
    plant to, those zones were biased by 3 to 4 degC that the compensator would have removed
    (held-out history 71, README). A tie between two S: the smaller."""
    on = [s for s in errors_by_window if s > 0]
    if not on:
        return 0
    mse = {s: float(np.mean(errors_by_window[s] ** 2)) for s in on}
    best = min(on, key=lambda s: (mse[s], s))
    difference = errors_by_window[best] ** 2 - errors_by_window.get(0, errors_by_window[best]) ** 2
    if difference.size < 2:
        return best
    worse = float(difference.mean()) > 2.0 * float(difference.std(ddof=1)) / math.sqrt(difference.size)
    return 0 if worse else best


def _rows_of(ts: TrainingSet, keep: np.ndarray) -> TrainingSet:
    return TrainingSet(ts.x[keep], ts.y[keep], ts.rows[keep])


def search_steps(data_type: DataType, catalog: Catalog, lags_grid: Sequence[int] = DEFAULT_LAGS) -> int:
    """How many runs (each the whole grid of every target) :func:`grid_search` makes (for a progress bar)."""
    return len(lags_grid) if data_type is DataType.C else 1


def _rows(ts: TrainingSet, history_rows: np.ndarray) -> TrainingSet:
    keep = np.isin(ts.rows, history_rows)
    if not keep.any():
        raise DataError("a split holds no usable rows; give more history")
    return TrainingSet(ts.x[keep], ts.y[keep], ts.rows[keep])


def fit_models(
    history: PlantHistory,
    catalog: Catalog,
    search: SearchResult,
    data_type: DataType,
    fit_rows: np.ndarray,
    *,
    source: str,
    resampled_from: dict[str, Any] | None = None,
    source_starts_ns: Sequence[int] = (),
) -> LinearModelSet:
    """Refit every target with its chosen hyperparameters on ``fit_rows`` to ``FIT_TOL`` and
    package the model, with the choice, the verdict, the baselines and the row accounting in it
    (``resampled_from``: how the source was read before it was resampled to the tick;
    ``source_starts_ns``: where each recording after the history starts, for the region)."""
    layout = FeatureLayout.for_catalog(catalog, data_type, search.lags)
    ts = training_set(history, catalog, layout, np.asarray(fit_rows))
    if ts.rows.size == 0:
        raise DataError("no usable rows to fit on; give more history")
    scaled = Scaled.of(ts)
    fit = scaled.problem.fit(
        search.c, search.epsilon, tol=FIT_TOL, max_iter=MAX_ITER, start=scaled.rescale(search.coefficients)
    )
    weights, intercepts = scaled.unscale(fit.weights, fit.intercepts)
    fits = tuple(
        TargetFit(
            c=s.c,
            epsilon=s.epsilon,
            validation_mse=s.mse,
            validation_mape_pct=s.mape_pct,
            persistence_mse=s.persistence_mse,
            ridge_mse=s.ridge_mse,
            duality_gap=float(fit.gap[k]),
            verdict_mse=s.verdict_mse,
            verdict_uncompensated_mse=s.verdict_uncompensated_mse,
            compensation_window=s.compensation_window,
            c_searched=s.c_searched,
            epsilon_searched=s.epsilon_searched,
        )
        for k, s in enumerate(search.scores)
    )
    stamps = history.stamps_ns[ts.rows]
    return LinearModelSet(
        targets=catalog.targets,
        layout=layout,
        weights=weights,
        intercepts=intercepts,
        fits=fits,
        catalog_sha256=catalog.sha256,
        catalog_names=catalog.names,
        catalog_document=dict(catalog.document),
        validity=_validity(history, catalog, ts, source_starts_ns),
        training={
            "source": source,
            "rows": row_accounting(history, catalog, ts),
            "data_interval_s": history.interval_s(),
            "tick_s": catalog.tick_s,
            "window_start": iso_from_ns(int(stamps[0])),
            "window_end": iso_from_ns(int(stamps[-1])),
            "epsilon_unit": "standard deviations of the target",
            "solver": {
                "method": SOLVER,
                "search_tol": SEARCH_TOL,
                "fit_tol": FIT_TOL,
                "iterations": int(fit.iterations.max()),
            },
            "validation_rows": search.validation_rows,
            "verdict": {
                "on": search.verdict_on,
                "rows": search.verdict_rows,
                "what": VERDICT_TEXT[search.verdict_on],
            },
            **({"resampled_from": resampled_from} if resampled_from is not None else {}),
        },
    )


def train_models(
    history: PlantHistory,
    catalog: Catalog,
    data_type: DataType = DataType.C,
    *,
    source: str,
    lags_grid: Sequence[int] = DEFAULT_LAGS,
    source_starts_ns: Sequence[int] = (),
    progress: Callable[[int], None] | None = None,
    resampled_from: dict[str, Any] | None = None,
    input_policy: InputPolicy | None = None,
) -> tuple[LinearModelSet, SearchResult]:
    """The training procedure every route uses (``train``, the benches, re-identification): with
    ``input_policy``, drop every row the run time's input check would refuse (``core.screening``);
    split each source in time into training, validation and test blocks (``SPLIT``), search and
    choose on the first two, give the verdict on the third, then refit on every row with the
    choice (the model written; its verdict is that of the same procedure on the rows before the
    test block)."""
    stretches: tuple[BadStretch, ...] = ()
    if input_policy is not None:
        screened = screen(history, catalog, input_policy)
        history, stretches = screened.history, screened.long_stretches
    train, val, test = split_rows_by_source(history, source_starts_ns, SPLIT)
    search = grid_search(
        history, catalog, data_type, train, val, test_rows=test, lags_grid=lags_grid, progress=progress
    )
    every = split_rows(history, [1.0])[0]
    model = fit_models(
        history,
        catalog,
        search,
        data_type,
        every,
        source=source,
        resampled_from=resampled_from,
        source_starts_ns=source_starts_ns,
    )
    screening = {
        "input_check": "the run time's" if input_policy is not None else "none (rows judged on their own only)",
        **({"policy": policy_document(input_policy, catalog)} if input_policy is not None else {}),
        "long_bad_stretches": [
            {
                "signal": s.signal,
                "from": iso_from_ns(s.start_ns),
                "to": iso_from_ns(s.end_ns),
                "ticks": s.ticks,
            }
            for s in stretches
        ],
    }
    return replace(model, training={**model.training, "screening": screening}), search


def data_region(
    history: PlantHistory,
    catalog: Catalog,
    layout: FeatureLayout,
    input_policy: InputPolicy | None = None,
    source_starts_ns: Sequence[int] = (),
) -> ValidityRegion:
    """The validity region a model fitted on all of ``history`` gets (what :func:`train_models`
    gives for every row, screened with ``input_policy`` as training was, its sources starting at
    ``source_starts_ns``): how an audit re-derives a model's region from the history it names."""
    if input_policy is not None:
        history = screen(history, catalog, input_policy).history
    rows = _rows(training_set(history, catalog, layout), split_rows(history, [1.0])[0])
    return _validity(history, catalog, rows, source_starts_ns)


def _validity(
    history: PlantHistory, catalog: Catalog, ts: TrainingSet, source_starts_ns: Sequence[int] = ()
) -> ValidityRegion:
    """The range of the rows ``ts`` uses, per controllable and per group sum: the quantile box of
    all of them, joined with each source's own (from each start to the next) that holds at least
    ``MIN_SOURCE_ROWS``. Pooled alone, a week of identification beside a two-month history
    covered only what the history covered too: where the test moves went, the few rows beyond
    the history's range fell in the trimmed half percent. Each source's own trim still drops
    its outliers."""
    u = history.values[ts.rows][:, catalog.columns(catalog.controllables)]
    groups = [
        (g.name, [catalog.controllables.index(m) for m in g.members])
        for g in catalog.groups.values()
        if g.role is Role.CONTROLLABLE
    ]
    segment = source_segments(history.stamps_ns[ts.rows], source_starts_ns)
    boxes = [_box(u, groups)]
    sources = np.unique(segment)
    if sources.size > 1:
        boxes += [_box(u[segment == k], groups) for k in sources if np.sum(segment == k) >= MIN_SOURCE_ROWS]
    return ValidityRegion(
        np.min([b.lower for b in boxes], axis=0),
        np.max([b.upper for b in boxes], axis=0),
        {g: (min(b.group_sums[g][0] for b in boxes), max(b.group_sums[g][1] for b in boxes)) for g, _ in groups},
    )


def _box(u: np.ndarray, groups: Sequence[tuple[str, list[int]]]) -> ValidityRegion:
    """The quantile box of the controllables ``u`` and of each group's sum."""
    q = VALIDITY_QUANTILE
    sums = {}
    for name, members in groups:
        total = u[:, members].sum(axis=1)
        sums[name] = (float(np.quantile(total, q)), float(np.quantile(total, 1 - q)))
    return ValidityRegion(np.quantile(u, q, axis=0), np.quantile(u, 1 - q, axis=0), sums)


def row_accounting(history: PlantHistory, catalog: Catalog, used: TrainingSet) -> dict[str, Any]:
    """Every row the source held: used (a predicted tick of the training set), or dropped with the
    first reason that applies."""
    provenance = history.provenance
    dropped = dict(provenance.dropped) if provenance is not None else {}
    problems = row_problems(history.values, catalog)
    for k, what in enumerate(ROW_PROBLEMS):
        if int(np.sum(problems == k)):
            dropped[what] = int(np.sum(problems == k))
    no_window = int(np.sum(problems < 0)) - used.rows.size
    if no_window:
        dropped[NO_WINDOW] = no_window
    read = provenance.read if provenance is not None else len(history)
    with np.errstate(invalid="ignore"):
        bad = {
            "not_a_number": ~np.isfinite(history.values),
            "out_of_range": (history.values < catalog.valid_min) | (history.values > catalog.valid_max),
        }
    # where the bad cells are: per signal, how many rows (a row may count under several signals)
    signals = {
        kind: {name: int(n) for name, n in zip(catalog.names, mask.sum(axis=0).tolist(), strict=True) if n}
        for kind, mask in bad.items()
    }
    return {"read": int(read), "used": int(used.rows.size), "dropped": dropped, "bad_cells_by_signal": signals}


def split_rows(history: PlantHistory, fractions: Sequence[float]) -> list[np.ndarray]:
    """History row indices cut into consecutive blocks in time."""
    return split_rows_by_source(history, (), fractions)


def split_rows_by_source(
    history: PlantHistory, source_starts_ns: Sequence[int], fractions: Sequence[float]
) -> list[np.ndarray]:
    """Like :func:`split_rows`, within each source (from each start to the next) and joined: the
    history and each recording keep their share of every block. Validating a history with a
    recording appended on its last block alone would score the search's models only on the regime
    they were not fitted on."""
    segment = source_segments(history.stamps_ns, source_starts_ns)
    parts: list[list[np.ndarray]] = [[] for _ in fractions]
    for k in np.unique(segment):
        rows = np.flatnonzero(segment == k)
        edges = np.floor(np.cumsum([0.0, *fractions]) / sum(fractions) * rows.size).astype(int)
        for part, (a, b) in zip(parts, itertools.pairwise(edges), strict=True):
            part.append(rows[a:b])
    return [np.concatenate(p) if p else np.zeros(0, dtype=int) for p in parts]


def source_segments(stamps_ns: np.ndarray, source_starts_ns: Sequence[int]) -> np.ndarray:
    """Per stamp, which source it belongs to: 0 before the first start, k from the k-th on."""
    bounds = sorted({int(s) for s in source_starts_ns})
    return np.searchsorted(np.array(bounds, dtype=np.int64), stamps_ns, side="right")


def check_interval(history: PlantHistory, catalog: Catalog, tolerance: float = 0.1) -> None:
    """Refuse data whose sampling interval is not the catalog's tick (the model predicts one tick
    ahead: a tick of 432 s on 600 s data would be a model of the wrong thing). Raises DataError
    naming both."""
    interval = history.interval_s()
    if math.isfinite(interval) and abs(interval - catalog.tick_s) > tolerance * catalog.tick_s:
        raise DataError(
            f"the data comes every {interval:g} s (the median step between rows) but the catalog's tick is "
            f"{catalog.tick_s:g} s ({catalog.source}): set tick_s to {interval:g} in the catalog, or pass "
            "--resample to resample the data to the tick"
        )


def resample(history: PlantHistory, tick_s: float, gap_steps: float = 1.5) -> PlantHistory:
    """The history on a grid of ``tick_s``, each signal interpolated linearly inside each run of
    rows (a step of more than ``gap_steps`` of the data's interval breaks a run; nothing is made up
    across a gap). A bad value (NaN) makes the samples next to it bad."""
    interval = history.interval_s()
    step_ns = round(tick_s * 1e9)
    runs = np.concatenate([[0], np.cumsum(np.diff(history.stamps_ns) > gap_steps * interval * 1e9)])
    stamps, rows = [], []
    for run in np.unique(runs):
        idx = np.flatnonzero(runs == run)
        t = history.stamps_ns[idx]
        grid = np.arange(t[0] + (-t[0]) % step_ns, t[-1] + 1, step_ns, dtype=np.int64)
        if grid.size == 0:
            continue
        values = np.column_stack([np.interp(grid, t, history.values[idx, j]) for j in range(history.values.shape[1])])
        stamps.append(grid)
        rows.append(values)
    if not stamps:
        raise DataError(f"no run of the data spans one tick of {tick_s:g} s")
    return PlantHistory(history.names, np.concatenate(stamps), np.vstack(rows), history.provenance)
