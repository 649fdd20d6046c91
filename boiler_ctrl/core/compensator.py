"""Error compensation (the paper's section 3): add the mean of the last S prediction errors.

The errors are ``actual - model prediction`` (the uncompensated model, evaluated at the controllables
that were really applied), so the compensation estimates the model's local bias. The state is a
small hashed JSON file so that a restarted predictor resumes where it left off; it belongs to its
run: it names the model it compensates, the unit and the run it came from, and the plant time of
its last error. A state of another model or another unit, or one that ends later than the first
frame the predictor sees (another run's future), is refused (:func:`check_state`,
:func:`check_restore_time`); the predictor announces what it restored so an audit starts there.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from boiler_ctrl.core.errors import ModelError
from boiler_ctrl.core.hashing import sha256_json
from boiler_ctrl.core.history import iso_from_ns

STATE_SCHEMA = "boiler_ctrl.compensator/2"
DEFAULT_WINDOW = 50  # S where neither the model nor the configuration chose one (the paper's)
MAX_WINDOW = 100_000  # ticks: about 1.4 years at 432 s


OFF = 0  # a target's S when it runs uncompensated (training showed compensation made it worse)


class ErrorCompensator:
    """Per target, the running mean of its last S errors (zero before the first one, always zero
    for a target whose S is 0: uncompensated).

    Args:
        n_targets: number of targets.
        window: how many recent errors are kept (the largest S).
        target_windows: S per target (default: ``window`` for every target); 0 turns a target off.
    """

    def __init__(
        self, n_targets: int, window: int = DEFAULT_WINDOW, target_windows: Sequence[int] | None = None
    ) -> None:
        if window < 1:
            raise ModelError(f"compensator window S must be at least 1, got {window}")
        windows = np.full(n_targets, window, dtype=int) if target_windows is None else np.array(target_windows, int)
        if windows.shape != (n_targets,) or (windows < 0).any() or (windows > window).any():
            raise ModelError(f"compensator windows per target must be {n_targets} values in 0..{window}, got {windows}")
        self.window = window
        self.target_windows = windows
        self._errors = np.zeros((window, n_targets))
        self._count = 0  # errors seen since the last reset (saturates at window)
        self._next = 0
        self.resets = 0
        self.last_reset_reason = ""
        self.updates = 0  # errors taken in all (an audit tells from it when a window is refilled)

    @property
    def n_targets(self) -> int:
        return int(self._errors.shape[1])

    @property
    def filled(self) -> int:
        return self._count

    @property
    def held(self) -> np.ndarray:
        """The errors held, oldest first (a copy)."""
        return self._ordered().copy()

    def _ordered(self) -> np.ndarray:
        """The errors held, oldest first."""
        if not self._count:
            return np.zeros((0, self.n_targets))
        return np.asarray(np.roll(self._errors, -self._next, axis=0)[self.window - self._count :])

    def compensation(self) -> np.ndarray:
        if self._count == 0:
            return np.zeros(self.n_targets)
        if (self.target_windows == self.window).all():
            return np.asarray(self._errors[: self._count].mean(axis=0))
        ordered = self._ordered()
        out = np.zeros(self.n_targets)
        for k, s in enumerate(self.target_windows):
            if s:
                out[k] = ordered[-int(s) :, k].mean()
        return out

    def spread(self, min_errors: int) -> np.ndarray | None:
        """The spread left after compensation, per target, over the errors held: the RMS of what
        each target's own S leaves of them (its compensated errors; the standard deviation about
        their mean where S spans the whole buffer, their RMS where the target runs uncompensated:
        its bias is not taken out); None with fewer than ``min_errors`` errors."""
        if self._count < max(min_errors, 2):
            return None
        held = self._ordered()
        out = np.empty(self.n_targets)
        for k, window in enumerate(int(s) for s in self.target_windows):
            column = held[:, k]
            if window == OFF:
                out[k] = np.sqrt(np.mean(column**2))
            elif window + 2 > column.size:
                out[k] = column.std(ddof=1)
            else:
                left = compensated_errors(column[:, None], np.arange(column.size), window)[window:, 0]
                out[k] = np.sqrt(np.mean(left**2))
        return out

    def like(self, fresh: ErrorCompensator) -> ErrorCompensator:
        """The same errors with ``fresh``'s buffer and windows (a restored state under this run's
        choice of S, exactly as a compensator started now would hold them)."""
        if self.window == fresh.window and (self.target_windows == fresh.target_windows).all():
            return self
        other = ErrorCompensator.from_errors(self._ordered(), fresh.window, [int(s) for s in fresh.target_windows])
        other.resets, other.last_reset_reason = self.resets, self.last_reset_reason
        return other

    def update(self, error: np.ndarray) -> None:
        """Add one error vector; a non-finite one is ignored (it would poison S ticks)."""
        error = np.asarray(error, dtype=float)
        if error.shape != (self.n_targets,) or not np.isfinite(error).all():
            return
        self._errors[self._next] = error
        self._next = (self._next + 1) % self.window
        self._count = min(self._count + 1, self.window)
        self.updates += 1

    def reset(self, reason: str) -> None:
        """Forget every error: after a restart or a long gap the old bias no longer applies."""
        self._errors[:] = 0.0
        self._count = self._next = 0
        self.resets += 1
        self.last_reset_reason = reason

    def state(self, model_sha256: str, last_stamp_ns: int, unit: str, run: str) -> dict[str, Any]:
        """The state as a JSON-ready document, hashed, tied to the model it compensates, the unit
        and the run it came from, and the plant time of its last error."""
        ordered = self._ordered()
        body = {
            "schema": STATE_SCHEMA,
            "model_sha256": model_sha256,
            "unit": unit,
            "run": run,
            "window": self.window,
            "target_windows": [int(s) for s in self.target_windows],
            "last_stamp_ns": int(last_stamp_ns),
            "errors": [[float(v) for v in row] for row in ordered],
        }
        body["sha256"] = sha256_json(body)
        return body

    @classmethod
    def from_errors(
        cls, errors: np.ndarray, window: int, target_windows: Sequence[int] | None = None
    ) -> ErrorCompensator:
        """A compensator holding ``errors`` (oldest first; the last ``window`` of them)."""
        compensator = cls(int(errors.shape[1]), window, target_windows)
        for row in errors[-window:]:
            compensator.update(row)
        return compensator


@dataclass(frozen=True)
class StateRestore:
    """A compensator state that may be restored: the compensator, and what the state says of itself."""

    compensator: ErrorCompensator
    run: str
    last_stamp_ns: int
    document: dict[str, Any]


def check_state(document: dict[str, Any], *, model_sha256: str, unit: str, n_targets: int, source: str) -> StateRestore:
    """The state, if it belongs here: hashed as written, of this model and this unit. Raises
    ModelError naming ``source`` and what does not fit."""
    compensator = restored_compensator(document, model_sha256, n_targets, source)
    if document.get("unit") != unit:
        raise ModelError(f"{source}: compensator state of unit {document.get('unit')!r}, this is {unit!r}")
    return StateRestore(compensator, str(document.get("run", "")), int(document["last_stamp_ns"]), dict(document))


def check_restore_time(restore: StateRestore, first_stamp_ns: int, source: str) -> None:
    """A state is restored before the first frame it has not seen: one that ends at or after it
    is another run's (or the future's). Raises ModelError."""
    if restore.last_stamp_ns >= first_stamp_ns:
        raise ModelError(
            f"{source}: compensator state of run {restore.run!r} ends at {iso_from_ns(restore.last_stamp_ns)}, "
            f"not before the first frame here ({iso_from_ns(first_stamp_ns)})"
        )


def restored_compensator(
    document: dict[str, Any], model_sha256: str, n_targets: int, source: str = "compensator state"
) -> ErrorCompensator:
    """The compensator a state document holds (hash, schema and model checked). Raises ModelError."""
    document = dict(document)
    if document.get("schema") != STATE_SCHEMA:
        raise ModelError(f"{source}: not a compensator state of {STATE_SCHEMA} (schema {document.get('schema')!r})")
    stated = document.pop("sha256", None)
    if stated != sha256_json(document):
        raise ModelError(f"{source}: compensator state hash mismatch: altered or corrupt")
    if document.get("model_sha256") != model_sha256:
        raise ModelError(
            f"{source}: compensator state belongs to model {document.get('model_sha256')}, not {model_sha256}"
        )
    try:
        window = int(document["window"])
        int(document["last_stamp_ns"])
        errors = np.array(document["errors"], dtype=float).reshape(-1, n_targets)
        windows = [int(s) for s in document.get("target_windows", [window] * n_targets)]
    except (KeyError, TypeError, ValueError) as err:
        raise ModelError(f"{source}: malformed compensator state ({err})") from err
    if not 1 <= window <= MAX_WINDOW or not all(0 <= s <= window for s in windows):
        raise ModelError(
            f"{source}: compensator state window {window} (per target {windows}) is not within 1..{MAX_WINDOW}"
        )
    return ErrorCompensator.from_errors(errors, window, windows)


def compensated_errors(errors: np.ndarray, rows: np.ndarray, window: int) -> np.ndarray:
    """What the compensator leaves of ``errors`` (n, targets; one-tick errors of the uncompensated
    model, in time order at history rows ``rows``): each minus the mean of up to ``window``
    errors before it in the same run of consecutive rows (a break in the rows is a gap or a bad
    row, where the run-time compensator starts again). ``window`` 0: the errors unchanged."""
    errors = np.asarray(errors, dtype=float)
    if window == OFF or errors.shape[0] == 0:
        return errors.copy()
    n = errors.shape[0]
    breaks = np.concatenate([[True], np.diff(rows) != 1])
    run_start = np.maximum.accumulate(np.where(breaks, np.arange(n), 0))
    sums = np.vstack([np.zeros((1, errors.shape[1])), np.cumsum(errors, axis=0)])
    idx = np.arange(n)
    low = np.maximum(idx - window, run_start)
    count = (idx - low)[:, None]
    mean = (sums[idx] - sums[low]) / np.maximum(count, 1)
    return np.asarray(errors - np.where(count > 0, mean, 0.0))


def save_state(document: dict[str, Any], path: Path) -> None:
    """Write atomically (a crash mid-write leaves the previous state)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)  # the recording's folder, before the recorder made it
    tmp = path.with_name(f".{path.name}.partial")
    try:
        tmp.write_text(json.dumps(document, separators=(",", ":")) + "\n", encoding="utf-8")
        os.replace(tmp, path)
    except OSError:
        tmp.unlink(missing_ok=True)  # a full disk: nothing half-written left behind
        raise


def unit_of(plant: str, namespace: str) -> str:
    """The unit a predictor serves: the catalog's plant, in its ROS namespace."""
    return f"{plant}@{namespace or '/'}"


def load_state(path: Path) -> dict[str, Any]:
    path = Path(path)
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as err:
        raise ModelError(f"{path}: cannot read compensator state: {err}") from err
    if not isinstance(document, dict):
        raise ModelError(f"{path}: compensator state is not a JSON object")
    return document
