"""The last gate before the DCS: mode, freshness, final bound and move check, heartbeat.

Pure logic, used by the setpoint node and by the closed-loop simulation alike. It publishes nothing
rather than anything outside bounds or move limits, and every "nothing" has its reason.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from boiler_ctrl.core.catalog import Catalog

FINAL_CHECK_TOL = 1e-9


class Mode(enum.IntEnum):
    """Numbers match ``SetpointCommand.MODE_*``."""

    OFF = 0
    ADVISORY = 1
    ON = 2
    HOLD = 3


@dataclass(frozen=True)
class Decision:
    publish: bool
    values: np.ndarray | None  # the command when publish, else None
    mode: Mode
    reason: str
    heartbeat: int


class SetpointGate:
    """Decides, per solution, whether a command goes to the DCS.

    Args:
        max_move_per_tick: (controllables,) the configured move limits.
    """

    def __init__(self, catalog: Catalog, max_move_per_tick: np.ndarray, mode: Mode = Mode.OFF) -> None:
        self.names = catalog.controllables
        self.lower, self.upper = catalog.controllable_lower, catalog.controllable_upper
        self.max_move = np.asarray(max_move_per_tick, dtype=float)
        self.mode = mode
        self.heartbeat = 0
        self.hold_reason = ""

    def request_mode(self, mode: Mode) -> tuple[bool, str]:
        """An operator's request. HOLD is entered by the controller itself, never requested."""
        if mode is Mode.HOLD:
            return False, "HOLD cannot be requested; it is entered when inputs are bad"
        if self.mode is Mode.HOLD and mode is Mode.ON:
            return False, f"in HOLD ({self.hold_reason}); ON resumes by itself when inputs are good"
        self.mode = mode
        return True, f"mode {mode.name}"

    def shed(self, reason: str) -> None:
        """Critical inputs are bad: stop commanding (the DCS keeps its base control)."""
        if self.mode is Mode.ON:
            self.mode = Mode.HOLD
        self.hold_reason = reason

    def resume(self) -> None:
        if self.mode is Mode.HOLD:
            self.mode = Mode.ON
            self.hold_reason = ""

    def decide(
        self,
        values: np.ndarray,
        accepted: bool,
        solution_reason: str,
        source_stamp_ns: int,
        latest_frame_stamp_ns: int,
        u_now: np.ndarray,
    ) -> Decision:
        """``u_now``: the controllables in the latest frame (what the DCS holds now)."""

        def refuse(reason: str) -> Decision:
            return Decision(False, None, self.mode, reason, self.heartbeat)

        if self.mode is Mode.OFF:
            return refuse("mode OFF")
        if self.mode is Mode.HOLD:
            return refuse(f"HOLD: {self.hold_reason}")
        if source_stamp_ns < latest_frame_stamp_ns:
            return refuse("solution answers an older frame than the latest; refused as stale")
        if not accepted:
            return refuse(f"optimizer fallback: {solution_reason}")
        values = np.asarray(values, dtype=float)
        problem = self.check(values, u_now)
        if problem:
            return refuse(f"final check failed: {problem}")
        if self.mode is Mode.ADVISORY:
            return refuse("advisory: solution shown, not commanded")
        self.heartbeat += 1
        return Decision(True, values.copy(), self.mode, solution_reason or "optimum", self.heartbeat)

    def check(self, values: np.ndarray, u_now: np.ndarray) -> str:
        """Empty when ``values`` lie in bounds and within one move of ``u_now``; else the first problem."""
        if values.shape != self.lower.shape or not np.isfinite(values).all():
            return "wrong length or non-finite values"
        for k in np.flatnonzero((values < self.lower - FINAL_CHECK_TOL) | (values > self.upper + FINAL_CHECK_TOL)):
            return f"{self.names[k]} = {values[k]:.6g} outside [{self.lower[k]:g}, {self.upper[k]:g}]"
        for k in np.flatnonzero(np.abs(values - u_now) > self.max_move + FINAL_CHECK_TOL):
            return f"{self.names[k]} moves {values[k] - u_now[k]:+.6g}, limit {self.max_move[k]:g}"
        return ""
