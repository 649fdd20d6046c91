"""Run-time prediction: from the latest frames, the next tick's targets as an affine map of the
controllables (the paper's "symbolic expression"), with error compensation. numpy only.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from boiler_ctrl.core.catalog import Catalog
from boiler_ctrl.core.compensator import DEFAULT_WINDOW, ErrorCompensator
from boiler_ctrl.core.errors import DataError
from boiler_ctrl.core.history import NS_PER_S
from boiler_ctrl.core.margins import LimitContext
from boiler_ctrl.core.model import LinearModelSet

MIN_SPREAD_ERRORS = 10  # errors in the window before their own spread replaces the validation RMSE


@dataclass(frozen=True)
class AffinePrediction:
    """``targets(u) = gain @ u + offset`` for the next tick; ``offset`` includes ``compensation``.

    ``predicted`` is that map at ``u_now`` (holding the current controllables).
    Shapes: gain (targets, controllables), the rest (targets,) except u_now (controllables,).
    """

    source_stamp_ns: int
    gain: np.ndarray
    offset: np.ndarray
    compensation: np.ndarray
    error_spread: np.ndarray  # (targets,) std of the compensated errors (units of each target)
    u_now: np.ndarray
    limits: LimitContext | None = None  # this tick's output-limit margins and rolling windows

    @property
    def predicted(self) -> np.ndarray:
        return np.asarray(self.gain @ self.u_now + self.offset)

    @property
    def model_offset(self) -> np.ndarray:
        return np.asarray(self.offset - self.compensation)


class AffineModel:
    """A model's weights split into the controllable part (constant gain) and the rest."""

    def __init__(self, model: LinearModelSet, catalog: Catalog) -> None:
        model.check_catalog(catalog)
        n_u = len(model.layout.controllables)
        self.model = model
        self.window = model.layout.window
        self.gain = np.ascontiguousarray(model.weights[:, :n_u])
        self.gain.setflags(write=False)
        self._rest = np.ascontiguousarray(model.weights[:, n_u:])
        self._rows, self._cols = model.layout.lag_columns(catalog)
        self.u_cols = catalog.columns(catalog.controllables)
        self.target_cols = catalog.columns(catalog.targets)

    def offset(self, frames: np.ndarray) -> np.ndarray:
        """``frames``: (window, signals), oldest first, catalog order -> model offset (targets,)."""
        return np.asarray(self._rest @ frames[self._rows, self._cols] + self.model.intercepts)


class OnlinePredictor:
    """Feeds frames one at a time; keeps the lag window, the compensator and the pending prediction.

    The compensator is reset when frames stop being consecutive (a gap of more than
    ``max_gap_ticks`` ticks, a stamp going backwards) or when the caller marks a frame unusable
    (a trip, bad data): in both cases the old bias no longer applies and the window restarts.
    """

    def __init__(
        self,
        model: LinearModelSet,
        catalog: Catalog,
        compensation_window: int | None = None,
        max_gap_ticks: float = 1.5,
        compensator: ErrorCompensator | None = None,
    ) -> None:
        self.affine = AffineModel(model, catalog)
        self.catalog = catalog
        self.compensator = compensator or new_compensator(model, compensation_window)
        self._frames = np.zeros((self.affine.window, len(catalog.signals)))
        self._filled = 0
        self._last_stamp_ns: int | None = None
        self._pending_model_offset: np.ndarray | None = None
        self._pending_compensation: np.ndarray | None = None
        self._max_gap_ns = max_gap_ticks * catalog.tick_s * NS_PER_S
        self.last_error: np.ndarray | None = None
        # the error of the compensated prediction for the latest frame (what the controller acted on)
        self.last_compensated_error: np.ndarray | None = None
        # until the window holds enough errors, the spread the model showed in training
        self._validation_rmse = cold_start_rmse(model)

    @property
    def last_stamp_ns(self) -> int | None:
        return self._last_stamp_ns

    def break_window(self, reason: str) -> None:
        """Forget the lag window, the pending prediction and the compensation."""
        self._filled = 0
        self._pending_model_offset = self._pending_compensation = None
        self.compensator.reset(reason)

    def observe(self, stamp_ns: int, frame: np.ndarray, usable: bool = True) -> AffinePrediction | None:
        """Take frame ``t`` (catalog order); return the prediction for ``t+1``, or None while the
        window is still filling. Raises DataError on a frame of the wrong length.
        """
        frame = np.asarray(frame, dtype=float)
        self.last_compensated_error = None
        if frame.shape != (len(self.catalog.signals),):
            raise DataError(
                f"frame has {frame.shape[0]} values, catalog {self.catalog.source} has {len(self.catalog.signals)}"
            )
        if not usable:
            self.break_window("unusable frame")
            self._last_stamp_ns = stamp_ns
            return None
        if self._last_stamp_ns is not None:
            step = stamp_ns - self._last_stamp_ns
            if step <= 0:
                self.break_window("stamp did not advance")
            elif step > self._max_gap_ns:
                self.break_window(f"gap of {step / NS_PER_S:.0f} s")
        if self._pending_model_offset is not None:
            # error of last tick's (uncompensated) model at the controllables really applied
            actual_u = frame[self.affine.u_cols]
            predicted = self.affine.gain @ actual_u + self._pending_model_offset
            self.last_error = frame[self.affine.target_cols] - predicted
            if self._pending_compensation is not None:
                self.last_compensated_error = self.last_error - self._pending_compensation
            self.compensator.update(self.last_error)
        self._last_stamp_ns = stamp_ns
        self._frames = np.roll(self._frames, -1, axis=0)
        self._frames[-1] = frame
        self._filled = min(self._filled + 1, self.affine.window)
        if self._filled < self.affine.window:
            self._pending_model_offset = None
            return None
        model_offset = self.affine.offset(self._frames)
        self._pending_model_offset = model_offset
        compensation = self.compensator.compensation()
        self._pending_compensation = compensation
        spread = self.compensator.spread(MIN_SPREAD_ERRORS)
        return AffinePrediction(
            source_stamp_ns=stamp_ns,
            gain=self.affine.gain,
            offset=model_offset + compensation,
            compensation=compensation,
            error_spread=self._validation_rmse if spread is None else spread,
            u_now=frame[self.affine.u_cols],
        )


def cold_start_rmse(model: LinearModelSet) -> np.ndarray:
    """Per target, the error spread assumed before the run has measured its own: the RMS of the
    model as it runs on the training's verdict rows (the test block), else on its validation rows."""
    mse = [f.verdict_mse if np.isfinite(f.verdict_mse) else f.validation_mse for f in model.fits]
    return np.asarray(np.sqrt(np.nan_to_num(np.array(mse, dtype=float), nan=0.0)))


def compensation_windows(model: LinearModelSet, configured: int | None) -> tuple[int, ...]:
    """S per target: ``configured`` for every target, else what training chose for each (0: off),
    else the paper's ``DEFAULT_WINDOW``."""
    if configured is not None:
        return (configured,) * len(model.targets)
    return tuple(DEFAULT_WINDOW if f.compensation_window is None else f.compensation_window for f in model.fits)


def new_compensator(model: LinearModelSet, configured: int | None) -> ErrorCompensator:
    """An empty compensator with :func:`compensation_windows`."""
    windows = compensation_windows(model, configured)
    # the buffer holds the errors the largest S needs and, beyond them, those its spread needs
    return ErrorCompensator(len(windows), max(*windows, 0) + MIN_SPREAD_ERRORS, windows)


def spread_from(values: Sequence[float] | None, n_targets: int) -> np.ndarray:
    """A recorded prediction's error spread; zeros (no margin) for one recorded before the field
    existed. Raises DataError for a wrong length."""
    spread = np.zeros(n_targets) if values is None or len(values) == 0 else np.asarray(values, dtype=float)
    if spread.shape != (n_targets,):
        raise DataError(f"prediction error_spread has {spread.size} values, expected {n_targets}")
    return spread
