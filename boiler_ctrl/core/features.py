"""Feature layouts for the paper's three data organisations, and the training sets they give.

The prediction is always for the *next* tick ``t+1`` from the frames up to ``t``:

* (A) the non-target signals of the latest frame ``t``;
* (B) all signals of the latest frame ``t``;
* (C) all signals of frames ``t, t-1, ..., t-k``.

In every type the controllables of the step being decided (``t+1``) come first, so each model is
affine in them. A lag window never crosses a gap (missing rows, a trip) nor a row that is not
usable (non-finite, outside the valid range, controllables outside their operating bounds).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from boiler_ctrl.core.catalog import Catalog, Role
from boiler_ctrl.core.errors import DataError, ModelError
from boiler_ctrl.core.history import PlantHistory
from boiler_ctrl.core.names import name_list


class DataType(enum.Enum):
    A = "A"
    B = "B"
    C = "C"


NEXT = "next"  # feature-name suffix for the controllables of the step being decided


@dataclass(frozen=True)
class FeatureLayout:
    """Which values form a model's input vector, in order.

    ``controllables`` at ``t+1`` first, then ``lagged`` ``(signal, lag)`` pairs, lag 0 being frame ``t``.
    """

    data_type: DataType
    lags: int
    controllables: tuple[str, ...]
    lagged: tuple[tuple[str, int], ...]

    @classmethod
    def for_catalog(cls, catalog: Catalog, data_type: DataType, lags: int = 0) -> FeatureLayout:
        if data_type is not DataType.C and lags != 0:
            raise ModelError(f"data type {data_type.value} uses the latest frame only; lags must be 0, got {lags}")
        if lags < 0:
            raise ModelError(f"lags must be non-negative, got {lags}")
        signals = [s.name for s in catalog.signals if data_type is not DataType.A or s.role is not Role.TARGET]
        lagged = tuple((name, lag) for lag in range(lags + 1) for name in signals)
        return cls(data_type, lags, catalog.controllables, lagged)

    @cached_property
    def names(self) -> tuple[str, ...]:
        return tuple(f"{n}@{NEXT}" for n in self.controllables) + tuple(f"{n}@t-{lag}" for n, lag in self.lagged)

    @property
    def window(self) -> int:
        """How many latest frames a prediction needs."""
        return self.lags + 1

    @classmethod
    def from_names(cls, data_type: DataType, lags: int, names: list[str]) -> FeatureLayout:
        """Rebuild a layout from its feature names (as stored in a model file). Raises ModelError."""
        controllables: list[str] = []
        lagged: list[tuple[str, int]] = []
        for name in names:
            signal, _, when = name.rpartition("@")
            if when == NEXT and not lagged:
                controllables.append(signal)
            elif when.startswith("t-") and when[2:].isdigit():
                lagged.append((signal, int(when[2:])))
            else:
                raise ModelError(f"feature name {name!r} is not 'signal@next' or 'signal@t-LAG' in order")
        return cls(data_type, lags, tuple(controllables), tuple(lagged))

    def check_catalog(self, catalog: Catalog, source: str) -> None:
        if self.controllables != catalog.controllables:
            raise ModelError(f"{source}: the model's controllables differ from catalog {catalog.source}")
        unknown = sorted({n for n, _ in self.lagged} - set(catalog.names))
        if unknown:
            raise ModelError(f"{source}: the model uses signals not in catalog {catalog.source}: {name_list(unknown)}")

    def lag_columns(self, catalog: Catalog) -> tuple[np.ndarray, np.ndarray]:
        """Row offsets into a window (``window - 1 - lag``) and catalog columns of the lagged part."""
        rows = np.array([self.window - 1 - lag for _, lag in self.lagged], dtype=np.intp)
        cols = catalog.columns([n for n, _ in self.lagged])
        return rows, cols


# Why a row is not fit to learn from, in the order checked (a row counts under the first).
ROW_PROBLEMS = (
    "a cell that is not a number (marked bad, empty, a typo)",
    "a value outside its valid range",
    "a controllable outside its operating envelope (a trip, a mill out)",
)


def row_problems(values: np.ndarray, catalog: Catalog) -> np.ndarray:
    """Per row (n, signals): -1 when fit to learn from or to control from, else the index in
    ``ROW_PROBLEMS`` of the first thing wrong with it. Fit means finite, inside the valid ranges,
    and every controllable within one move of its operating bounds (a tripped unit, a feeder at
    zero, lies further out). Outliers inside the valid range are kept: the epsilon-SVR's l1 loss
    is meant to shrug them off."""
    values = np.atleast_2d(values)
    with np.errstate(invalid="ignore"):
        finite = np.isfinite(values).all(axis=1)
        valid = ((values >= catalog.valid_min) & (values <= catalog.valid_max)).all(axis=1)
        u = values[:, catalog.columns(catalog.controllables)]
        slack = catalog.max_move_per_tick
        inside = ((u >= catalog.controllable_lower - slack) & (u <= catalog.controllable_upper + slack)).all(axis=1)
    return np.select([~finite, ~valid, ~inside], [0, 1, 2], default=-1)


def usable_mask(values: np.ndarray, catalog: Catalog) -> np.ndarray:
    """Rows (n, signals) fit to learn from or to control from (see :func:`row_problems`)."""
    return np.asarray(row_problems(values, catalog) < 0)


def usable_rows(history: PlantHistory, catalog: Catalog) -> np.ndarray:
    """:func:`usable_mask` of every history row."""
    return usable_mask(history.values, catalog)


@dataclass(frozen=True)
class TrainingSet:
    """``x[i]`` predicts ``y[i]``, the targets at history row ``rows[i]``."""

    x: np.ndarray  # (n, features)
    y: np.ndarray  # (n, targets)
    rows: np.ndarray  # (n,) history row index of the predicted tick


def training_rows(history: PlantHistory, catalog: Catalog, layout: FeatureLayout) -> np.ndarray:
    """The history rows a layout can predict: its window and the target row lie in one usable
    segment (without building the features). Raises DataError naming why none can."""
    n = len(history)
    window = layout.window
    ok = usable_rows(history, catalog)
    segment = history.segment_ids(catalog.tick_s)
    # a broken row splits the segment too, so windows never bridge it
    segment = segment * (n + 1) + np.cumsum(~ok)
    targets_at = np.arange(window, n)
    if targets_at.size == 0:
        raise DataError(f"history has {n} rows; data type {layout.data_type.value} needs more than {window}")
    first = targets_at - window
    valid = ok[targets_at] & ok[first] & (segment[first] == segment[targets_at])
    rows = targets_at[valid]
    if rows.size == 0:
        problems = row_problems(history.values, catalog)
        counts = "; ".join(f"{int(np.sum(problems == k))} rows with {what}" for k, what in enumerate(ROW_PROBLEMS))
        gaps = int(np.sum(np.diff(history.segment_ids(catalog.tick_s)) > 0))
        raise DataError(
            f"no usable training rows in {n}: a sample needs {window + 1} rows in a row {catalog.tick_s:g} s apart "
            f"(the catalog's tick) and fit to learn from; the data comes every {history.interval_s():g} s (median "
            f"step) and has {gaps} gaps, {counts}"
        )
    return np.asarray(rows)


def training_set(
    history: PlantHistory, catalog: Catalog, layout: FeatureLayout, rows: np.ndarray | None = None
) -> TrainingSet:
    """Every (features, next targets) pair whose window and target row lie in one usable segment;
    with ``rows``, only those of them (the features of the others are never built: a long export's
    every lag set at once would not fit in memory)."""
    usable = training_rows(history, catalog, layout)
    rows = usable if rows is None else np.intersect1d(usable, rows)
    window = layout.window
    u_cols = catalog.columns(layout.controllables)
    lag_rows, lag_cols = layout.lag_columns(catalog)
    values = history.values
    x = np.empty((rows.size, len(u_cols) + lag_cols.size))
    x[:, : len(u_cols)] = values[rows][:, u_cols]
    x[:, len(u_cols) :] = values[(rows - window)[:, None] + lag_rows[None, :], lag_cols[None, :]]
    y = values[rows][:, catalog.columns(catalog.targets)]
    return TrainingSet(x, y, rows)
