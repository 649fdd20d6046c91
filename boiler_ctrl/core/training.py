"""Offline training: one linear epsilon-SVR per target, hyperparameters by chronological grid search.

scikit-learn is used here only; the exported model is a plain affine map (see ``boiler_ctrl.core.model``).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from boiler_ctrl.core.catalog import Catalog, Role
from boiler_ctrl.core.errors import DataError
from boiler_ctrl.core.features import DataType, FeatureLayout, TrainingSet, training_set
from boiler_ctrl.core.history import PlantHistory, iso_from_ns
from boiler_ctrl.core.model import VALIDITY_QUANTILE, LinearModelSet, TargetFit, ValidityRegion, mape_pct

DEFAULT_LAGS = (0, 1, 2, 3)
DEFAULT_C = (0.01, 0.1, 1.0)
DEFAULT_EPSILON = (0.0, 0.1)  # in units of the target's standard deviation
SGD_EPOCHS = 12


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


def fit_linear_svr(
    x: np.ndarray, y: np.ndarray, c: float, epsilon: float, epochs: int = SGD_EPOCHS
) -> tuple[np.ndarray, float]:
    """Fit one epsilon-SVR with a linear kernel on standardised data; return ``(weights, intercept)``
    in the original units of ``x`` and ``y``.

    The primal ``1/2 |w|^2 + C sum max(0, |y - w.x - b| - epsilon)`` (the l1 epsilon-insensitive
    loss) is solved by averaged stochastic gradient descent (scikit-learn's SGDRegressor with
    ``alpha = 1 / (C n)``). liblinear's dual solver reaches the same validation error here but
    takes 1-25 s per fit on these collinear, lagged features; SGD takes about 0.1 s.
    ``epsilon`` is in standard deviations of the target.
    """
    from sklearn.linear_model import SGDRegressor

    sx, sy = Standardiser.fit(x), Standardiser.fit(y[:, None])
    svr = SGDRegressor(
        loss="epsilon_insensitive",
        epsilon=epsilon,
        penalty="l2",
        alpha=1.0 / (c * x.shape[0]),
        max_iter=epochs,
        tol=None,
        average=True,
        learning_rate="invscaling",
        eta0=0.01,
        random_state=0,
    )
    svr.fit(sx.apply(x), sy.apply(y[:, None])[:, 0])
    w_std, b_std = svr.coef_.astype(float), float(svr.intercept_[0])
    y_scale, y_mean = float(sy.scale[0]), float(sy.mean[0])
    weights = y_scale * w_std / sx.scale
    intercept = y_mean + y_scale * (b_std - float(np.sum(w_std * sx.mean / sx.scale)))
    return weights, intercept


@dataclass(frozen=True)
class SearchResult:
    lags: int
    c: np.ndarray  # per target
    epsilon: np.ndarray
    validation_mse: np.ndarray
    validation_mape_pct: np.ndarray
    table: list[dict[str, float]]  # one row per (lags, C, epsilon, target)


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
    validation MSE. ``train_rows``/``val_rows`` select history rows of predicted ticks.
    """
    lags_options = lags_grid if data_type is DataType.C else (0,)
    best: SearchResult | None = None
    best_score = np.inf
    table: list[dict[str, float]] = []
    for lags in lags_options:
        layout = FeatureLayout.for_catalog(catalog, data_type, lags)
        ts = training_set(history, catalog, layout)
        train, val = _rows(ts, train_rows), _rows(ts, val_rows)
        n_targets = ts.y.shape[1]
        mse = np.full((len(c_grid), len(epsilon_grid), n_targets), np.inf)
        mape = np.full_like(mse, np.nan)
        for (i, c), (j, eps) in itertools.product(enumerate(c_grid), enumerate(epsilon_grid)):
            for k in range(n_targets):
                w, b = fit_linear_svr(train.x, train.y[:, k], c, eps)
                predicted = val.x @ w + b
                mse[i, j, k] = float(np.mean((val.y[:, k] - predicted) ** 2))
                mape[i, j, k] = mape_pct(val.y[:, k], predicted)
                table.append({"lags": lags, "C": c, "epsilon": eps, "target": k, "mse": mse[i, j, k]})
                if progress is not None:
                    progress(1)
        flat = mse.reshape(-1, n_targets)
        pick = flat.argmin(axis=0)
        chosen_mse = flat[pick, np.arange(n_targets)]
        candidate = SearchResult(
            lags=lags,
            c=np.array([c_grid[p // len(epsilon_grid)] for p in pick]),
            epsilon=np.array([epsilon_grid[p % len(epsilon_grid)] for p in pick]),
            validation_mse=chosen_mse,
            validation_mape_pct=mape.reshape(-1, n_targets)[pick, np.arange(n_targets)],
            table=table,
        )
        # lags are shared: compare layouts by the mean of per-target MSE relative to the target's variance
        score = float(np.mean(chosen_mse / np.maximum(val.y.var(axis=0), 1e-12)))
        if score < best_score:
            best, best_score = candidate, score
    assert best is not None
    return SearchResult(best.lags, best.c, best.epsilon, best.validation_mse, best.validation_mape_pct, table)


def search_steps(data_type: DataType, catalog: Catalog, lags_grid: Sequence[int] = DEFAULT_LAGS) -> int:
    """How many fits :func:`grid_search` makes (for a progress bar)."""
    lags = len(lags_grid) if data_type is DataType.C else 1
    return lags * len(DEFAULT_C) * len(DEFAULT_EPSILON) * len(catalog.targets)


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
) -> LinearModelSet:
    """Refit every target with its chosen hyperparameters on ``fit_rows`` and package the model."""
    layout = FeatureLayout.for_catalog(catalog, data_type, search.lags)
    ts = _rows(training_set(history, catalog, layout), fit_rows)
    weights, intercepts = [], []
    for k in range(ts.y.shape[1]):
        w, b = fit_linear_svr(ts.x, ts.y[:, k], float(search.c[k]), float(search.epsilon[k]))
        weights.append(w)
        intercepts.append(b)
    fits = tuple(
        TargetFit(
            float(search.c[k]),
            float(search.epsilon[k]),
            float(search.validation_mse[k]),
            float(search.validation_mape_pct[k]),
        )
        for k in range(len(weights))
    )
    stamps = history.stamps_ns[ts.rows]
    u = history.values[ts.rows][:, catalog.columns(catalog.controllables)]
    q = VALIDITY_QUANTILE
    group_sums = {
        g.name: (
            float(np.quantile(s := u[:, [catalog.controllables.index(m) for m in g.members]].sum(axis=1), q)),
            float(np.quantile(s, 1 - q)),
        )
        for g in catalog.groups.values()
        if g.role is Role.CONTROLLABLE
    }
    validity = ValidityRegion(np.quantile(u, q, axis=0), np.quantile(u, 1 - q, axis=0), group_sums)
    return LinearModelSet(
        targets=catalog.targets,
        layout=layout,
        weights=np.vstack(weights),
        intercepts=np.array(intercepts),
        fits=fits,
        catalog_sha256=catalog.sha256,
        catalog_names=catalog.names,
        catalog_document=dict(catalog.document),
        validity=validity,
        training={
            "source": source,
            "rows": int(ts.rows.size),
            "window_start": iso_from_ns(int(stamps[0])),
            "window_end": iso_from_ns(int(stamps[-1])),
            "epsilon_unit": "standard deviations of the target",
        },
    )


def split_rows(history: PlantHistory, fractions: Sequence[float]) -> list[np.ndarray]:
    """History row indices cut into consecutive blocks in time."""
    n = len(history)
    edges = np.floor(np.cumsum([0.0, *fractions]) / sum(fractions) * n).astype(int)
    return [np.arange(a, b) for a, b in itertools.pairwise(edges)]
