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
from dataclasses import dataclass
from typing import Any

import numpy as np

from boiler_ctrl.core.catalog import Catalog, Role
from boiler_ctrl.core.errors import DataError
from boiler_ctrl.core.features import ROW_PROBLEMS, DataType, FeatureLayout, TrainingSet, row_problems, training_set
from boiler_ctrl.core.history import PlantHistory, iso_from_ns
from boiler_ctrl.core.model import VALIDITY_QUANTILE, LinearModelSet, TargetFit, ValidityRegion, mape_pct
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

    def unscale(self, weights: np.ndarray, intercepts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Standardised ``(features, targets)`` weights and intercepts -> ``(targets, features)`` in units."""
        w = (weights / self.sx.scale[:, None]) * self.sy.scale[None, :]
        b = self.sy.mean + self.sy.scale * intercepts - self.sx.mean @ w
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
    """One target on the validation rows: the model against persistence and ridge, same rows."""

    mse: float
    mape_pct: float
    persistence_mse: float
    persistence_mape_pct: float
    ridge_mse: float
    c: float
    epsilon: float
    search_gap: float  # certified relative duality gap of the fit scored

    @property
    def beats_persistence(self) -> bool:
        return self.mse < self.persistence_mse


@dataclass(frozen=True)
class SearchResult:
    lags: int
    scores: tuple[TargetScore, ...]
    validation_rows: int  # the same rows for every candidate
    table: list[dict[str, float]]  # one row per (lags, C, epsilon, target)
    coefficients: np.ndarray  # (targets, features + 1) the chosen fits in units, weights then intercept

    @property
    def c(self) -> np.ndarray:
        return np.array([s.c for s in self.scores])

    @property
    def epsilon(self) -> np.ndarray:
        return np.array([s.epsilon for s in self.scores])


def grid_search(
    history: PlantHistory,
    catalog: Catalog,
    data_type: DataType,
    train_rows: np.ndarray,
    val_rows: np.ndarray,
    *,
    lags_grid: Sequence[int] = DEFAULT_LAGS,
    c_grid: Sequence[float] = DEFAULT_C,
    epsilon_grid: Sequence[float] = DEFAULT_EPSILON,
    progress: Callable[[int], None] | None = None,
) -> SearchResult:
    """Pick lags (shared by all targets: one feature layout) and C, epsilon (per target) by the
    validation MSE, every candidate scored on the same validation rows (those every layout can
    predict). ``train_rows``/``val_rows`` select history rows of predicted ticks.

    Raises DataError when a split holds no usable rows (the message says why, in numbers).
    """
    lags_options = tuple(lags_grid) if data_type is DataType.C else (0,)
    sets = {
        lags: training_set(history, catalog, FeatureLayout.for_catalog(catalog, data_type, lags))
        for lags in lags_options
    }
    common = np.asarray(val_rows)
    for ts in sets.values():
        common = np.intersect1d(common, ts.rows)
    if common.size == 0:
        raise DataError("the validation split holds no row every lag candidate can predict; give more history")
    table: list[dict[str, float]] = []
    grid = list(itertools.product(epsilon_grid, c_grid))
    best: tuple[float, int, np.ndarray, np.ndarray] | None = None
    for lags, ts in sets.items():
        train, val = _rows(ts, train_rows), _rows(ts, common)
        scaled = Scaled.of(train)
        k = ts.y.shape[1]
        # every (grid point, target) is one column of a single run: grid-major, target-minor
        fit = scaled.problem.fit(
            np.repeat([c for _, c in grid], k),
            np.repeat([e for e, _ in grid], k),
            targets=np.tile(np.arange(k), len(grid)),
            tol=SEARCH_TOL,
            max_iter=MAX_ITER,
        )
        metrics = np.full((3, len(grid), k), np.inf)  # mse, mape, gap per grid point and target
        for g, (eps, c) in enumerate(grid):
            cols = slice(g * k, (g + 1) * k)
            weights, intercepts = scaled.unscale(fit.weights[:, cols], fit.intercepts[cols])
            predicted = val.x @ weights.T + intercepts
            metrics[0, g] = np.mean((val.y - predicted) ** 2, axis=0)
            metrics[1, g] = [mape_pct(val.y[:, j], predicted[:, j]) for j in range(k)]
            metrics[2, g] = fit.gap[cols]
            table += [
                {
                    "lags": lags,
                    "C": c,
                    "epsilon": eps,
                    "target": j,
                    "mse": float(metrics[0, g, j]),
                    "gap": float(fit.gap[g * k + j]),
                }
                for j in range(k)
            ]
        if progress is not None:
            progress(1)
        pick = metrics[0].argmin(axis=0)
        chosen = metrics[:, pick, np.arange(k)]  # (3, targets)
        # lags are shared: compare layouts by the mean of per-target MSE relative to the target's variance
        score = float(np.mean(chosen[0] / np.maximum(val.y.var(axis=0), 1e-12)))
        if best is None or score < best[0]:
            columns = pick * k + np.arange(k)
            units = scaled.unscale(fit.weights[:, columns], fit.intercepts[columns])
            best = (score, lags, np.vstack([chosen, pick]), np.hstack([units[0], units[1][:, None]]))
    assert best is not None
    _, lags, chosen, coefficients = best
    scores = _scores(history, catalog, sets[lags], train_rows, common, chosen, grid)
    return SearchResult(lags, scores, int(common.size), table, coefficients)


def _scores(
    history: PlantHistory,
    catalog: Catalog,
    ts: TrainingSet,
    train_rows: np.ndarray,
    val_rows: np.ndarray,
    chosen: np.ndarray,
    grid: list[tuple[float, float]],
) -> tuple[TargetScore, ...]:
    """The chosen fit per target (``chosen``: mse, mape, gap, grid index per target) against
    persistence (the target as it is now) and ridge on the same features, same rows."""
    from sklearn.linear_model import RidgeCV

    train, val = _rows(ts, train_rows), _rows(ts, val_rows)
    now = history.values[val.rows - 1][:, catalog.columns(catalog.targets)]  # frame t: a window never crosses a gap
    sx, sy = Standardiser.fit(train.x), Standardiser.fit(train.y)
    ridge = RidgeCV(alphas=RIDGE_ALPHAS).fit(sx.apply(train.x), sy.apply(train.y))
    ridge_pred = ridge.predict(sx.apply(val.x)) * sy.scale + sy.mean
    scores = []
    for k in range(ts.y.shape[1]):
        mse, mape, gap, g = chosen[:, k]
        eps, c = grid[int(g)]
        scores.append(
            TargetScore(
                mse=float(mse),
                mape_pct=float(mape),
                persistence_mse=float(np.mean((val.y[:, k] - now[:, k]) ** 2)),
                persistence_mape_pct=mape_pct(val.y[:, k], now[:, k]),
                ridge_mse=float(np.mean((val.y[:, k] - ridge_pred[:, k]) ** 2)),
                c=float(c),
                epsilon=float(eps),
                search_gap=float(gap),
            )
        )
    return tuple(scores)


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
) -> LinearModelSet:
    """Refit every target with its chosen hyperparameters on ``fit_rows`` to ``FIT_TOL`` and
    package the model, with the validation, the baselines and the row accounting in it
    (``resampled_from``: how the source was read before it was resampled to the tick)."""
    layout = FeatureLayout.for_catalog(catalog, data_type, search.lags)
    ts = _rows(training_set(history, catalog, layout), fit_rows)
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
        validity=_validity(history, catalog, ts),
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
            **({"resampled_from": resampled_from} if resampled_from is not None else {}),
        },
    )


def data_region(history: PlantHistory, catalog: Catalog, layout: FeatureLayout) -> ValidityRegion:
    """The validity region a model fitted on all of ``history`` gets (what :func:`fit_models`
    gives for every row): how an audit re-derives a model's region from the history it names."""
    return _validity(history, catalog, _rows(training_set(history, catalog, layout), split_rows(history, [1.0])[0]))


def _validity(history: PlantHistory, catalog: Catalog, ts: TrainingSet) -> ValidityRegion:
    u = history.values[ts.rows][:, catalog.columns(catalog.controllables)]
    q = VALIDITY_QUANTILE
    sums = {}
    for g in catalog.groups.values():
        if g.role is Role.CONTROLLABLE:
            total = u[:, [catalog.controllables.index(m) for m in g.members]].sum(axis=1)
            sums[g.name] = (float(np.quantile(total, q)), float(np.quantile(total, 1 - q)))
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
    bounds = sorted({int(s) for s in source_starts_ns})
    segment = np.searchsorted(np.array(bounds, dtype=np.int64), history.stamps_ns, side="right")
    parts: list[list[np.ndarray]] = [[] for _ in fractions]
    for k in np.unique(segment):
        rows = np.flatnonzero(segment == k)
        edges = np.floor(np.cumsum([0.0, *fractions]) / sum(fractions) * rows.size).astype(int)
        for part, (a, b) in zip(parts, itertools.pairwise(edges), strict=True):
            part.append(rows[a:b])
    return [np.concatenate(p) if p else np.zeros(0, dtype=int) for p in parts]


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
