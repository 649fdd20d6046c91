"""Error compensation (the paper's section 3): add the mean of the last S prediction errors.

The errors are ``actual - model prediction`` (the uncompensated model, evaluated at the controllables
that were really applied), so the compensation estimates the model's local bias. The state is a
small hashed JSON file so that a restarted predictor resumes where it left off.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from boiler_ctrl.core.errors import ModelError
from boiler_ctrl.core.hashing import sha256_json

STATE_SCHEMA = "boiler_ctrl.compensator/1"
DEFAULT_WINDOW = 50


class ErrorCompensator:
    """Per target, the running mean of the last ``window`` errors (zero before the first one).

    Args:
        n_targets: number of targets.
        window: S, how many recent errors are averaged (S = 1 adds the last error).
    """

    def __init__(self, n_targets: int, window: int = DEFAULT_WINDOW) -> None:
        if window < 1:
            raise ModelError(f"compensator window S must be at least 1, got {window}")
        self.window = window
        self._errors = np.zeros((window, n_targets))
        self._count = 0  # errors seen since the last reset (saturates at window)
        self._next = 0
        self.resets = 0
        self.last_reset_reason = ""

    @property
    def n_targets(self) -> int:
        return int(self._errors.shape[1])

    @property
    def filled(self) -> int:
        return self._count

    def compensation(self) -> np.ndarray:
        if self._count == 0:
            return np.zeros(self.n_targets)
        return np.asarray(self._errors[: self._count].mean(axis=0))

    def spread(self, min_errors: int) -> np.ndarray | None:
        """The standard deviation of the errors in the window about their mean (the spread left
        after compensation), per target; None with fewer than ``min_errors`` errors."""
        if self._count < max(min_errors, 2):
            return None
        return np.asarray(self._errors[: self._count].std(axis=0, ddof=1))

    def update(self, error: np.ndarray) -> None:
        """Add one error vector; a non-finite one is ignored (it would poison S ticks)."""
        error = np.asarray(error, dtype=float)
        if error.shape != (self.n_targets,) or not np.isfinite(error).all():
            return
        self._errors[self._next] = error
        self._next = (self._next + 1) % self.window
        self._count = min(self._count + 1, self.window)

    def reset(self, reason: str) -> None:
        """Forget every error: after a restart or a long gap the old bias no longer applies."""
        self._errors[:] = 0.0
        self._count = self._next = 0
        self.resets += 1
        self.last_reset_reason = reason

    def state(self, model_sha256: str, last_stamp_ns: int) -> dict[str, Any]:
        """The state as a JSON-ready document, hashed, tied to the model it compensates."""
        ordered = (
            np.roll(self._errors, -self._next, axis=0)[self.window - self._count :]
            if self._count
            else np.zeros((0, self.n_targets))
        )
        body = {
            "schema": STATE_SCHEMA,
            "model_sha256": model_sha256,
            "window": self.window,
            "last_stamp_ns": int(last_stamp_ns),
            "errors": [[float(v) for v in row] for row in ordered],
        }
        body["sha256"] = sha256_json(body)
        return body

    @classmethod
    def from_state(
        cls, document: dict[str, Any], model_sha256: str, n_targets: int, source: str
    ) -> tuple[ErrorCompensator, int]:
        """Rebuild from :meth:`state`; returns ``(compensator, last_stamp_ns)``. Raises ModelError."""
        document = dict(document)
        if document.get("schema") != STATE_SCHEMA:
            raise ModelError(f"{source}: not a compensator state file (schema {document.get('schema')!r})")
        stated = document.pop("sha256", None)
        if stated != sha256_json(document):
            raise ModelError(f"{source}: compensator state hash mismatch: altered or corrupt")
        if document.get("model_sha256") != model_sha256:
            raise ModelError(
                f"{source}: compensator state belongs to model {document.get('model_sha256')}, not {model_sha256}"
            )
        try:
            errors = np.array(document["errors"], dtype=float).reshape(-1, n_targets)
            compensator = cls(n_targets, int(document["window"]))
            last_stamp_ns = int(document["last_stamp_ns"])
        except (KeyError, TypeError, ValueError) as err:
            raise ModelError(f"{source}: malformed compensator state ({err})") from err
        for row in errors[-compensator.window :]:
            compensator.update(row)
        return compensator, last_stamp_ns


def save_state(document: dict[str, Any], path: Path) -> None:
    """Write atomically (a crash mid-write leaves the previous state)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.partial")
    try:
        tmp.write_text(json.dumps(document, separators=(",", ":")) + "\n", encoding="utf-8")
        os.replace(tmp, path)
    except OSError:
        tmp.unlink(missing_ok=True)  # a full disk: nothing half-written left behind
        raise


def load_state(path: Path) -> dict[str, Any]:
    path = Path(path)
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as err:
        raise ModelError(f"{path}: cannot read compensator state: {err}") from err
    if not isinstance(document, dict):
        raise ModelError(f"{path}: compensator state is not a JSON object")
    return document
