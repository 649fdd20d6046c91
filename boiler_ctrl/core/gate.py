"""The last gate before the DCS: mode, freshness, final bound and move check, heartbeat.

Pure logic, used by the setpoint node, the closed-loop simulation and the audit alike. It publishes
nothing rather than anything outside bounds or move limits, and every "nothing" has its reason.

A command's move is checked against everything the plant may hold when it arrives: the values in
the frame it answers, the freshest read-back the DCS reported (which may be newer than the frame),
and the last command sent while the plant has not reported a scan since it (it may not have
applied it yet; within ``hold_ticks``, as long as a DCS keeps a command). Once the plant reported a
scan after a command, its read-back is what it holds: a fuel master that rescales the feeders to
the total demand makes read-back and command differ by design. A command for a scan the plant has
already left is refused as late: applied there, it would land a tick late on a state it was not
computed for.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from boiler_ctrl.core.catalog import Catalog
from boiler_ctrl.core.history import NS_PER_S, iso_from_ns

FINAL_CHECK_TOL = 1e-9
LATE = "late: "  # the reason of every refusal for timing (an audit cannot re-derive when messages came)
HOLD_TICKS = 2  # how long a DCS keeps applying a command without a new one (its heartbeat timeout)


class Mode(enum.IntEnum):
    """Numbers match ``SetpointCommand.MODE_*``."""

    OFF = 0
    ADVISORY = 1
    ON = 2
    HOLD = 3
    IDENTIFY = 4  # as ON, with designed test moves superimposed (core.identification)


COMMANDING = (Mode.ON, Mode.IDENTIFY)  # the modes in which commands go to the DCS


@dataclass(frozen=True)
class Decision:
    publish: bool
    values: np.ndarray | None  # the command when publish, else None
    mode: Mode
    reason: str
    heartbeat: int


@dataclass(frozen=True)
class Readback:
    """The controllables as the DCS reports them now: ``stamp_ns`` is the scan the plant is in;
    ``values`` NaN where the value did not arrive in that scan."""

    stamp_ns: int
    values: np.ndarray


class SetpointGate:
    """Decides, per solution, whether a command goes to the DCS.

    Args:
        max_move_per_tick: (controllables,) the configured move limits.
        hold_ticks: ticks a DCS holds the last command (the last command is checked that long).
    """

    def __init__(
        self, catalog: Catalog, max_move_per_tick: np.ndarray, mode: Mode = Mode.OFF, hold_ticks: int = HOLD_TICKS
    ) -> None:
        self.names = catalog.controllables
        self.lower, self.upper = catalog.controllable_lower, catalog.controllable_upper
        self.max_move = np.asarray(max_move_per_tick, dtype=float)
        self.hold_ns = hold_ticks * catalog.tick_s * NS_PER_S
        self.mode = mode
        self.heartbeat = 0
        self.hold_reason = ""
        self.resume_mode = Mode.ON  # the commanding mode HOLD returns to
        self.last_command: tuple[int, np.ndarray] | None = None  # (stamp answered, values) of the last sent

    def request_mode(self, mode: Mode) -> tuple[bool, str]:
        """An operator's request. HOLD is entered by the controller itself, never requested."""
        if mode is Mode.HOLD:
            return False, "HOLD cannot be requested; it is entered when inputs are bad"
        if self.mode is Mode.HOLD and mode in COMMANDING:
            self.resume_mode = mode
            return False, f"in HOLD ({self.hold_reason}); {mode.name} resumes by itself when inputs are good"
        self.mode = mode
        return True, f"mode {mode.name}"

    def shed(self, reason: str) -> None:
        """Critical inputs are bad: stop commanding (the DCS keeps its base control)."""
        if self.mode in COMMANDING:
            self.resume_mode = self.mode
            self.mode = Mode.HOLD
        self.hold_reason = reason

    def resume(self) -> None:
        if self.mode is Mode.HOLD:
            self.mode = self.resume_mode
            self.hold_reason = ""

    def decide(
        self,
        values: np.ndarray,
        accepted: bool,
        solution_reason: str,
        source_stamp_ns: int,
        latest_frame_stamp_ns: int,
        u_now: np.ndarray,
        readback: Readback | None = None,
    ) -> Decision:
        """``u_now``: the controllables in the frame the solution answers; ``readback``: the
        freshest the DCS reported, when it reports them apart from the frames."""

        def refuse(reason: str) -> Decision:
            return Decision(False, None, self.mode, reason, self.heartbeat)

        if self.mode is Mode.OFF:
            return refuse("mode OFF")
        if self.mode is Mode.HOLD:
            return refuse(f"HOLD: {self.hold_reason}")
        if source_stamp_ns < latest_frame_stamp_ns:
            return refuse(f"{LATE}the solution answers an older frame than the latest")
        if readback is not None and readback.stamp_ns > source_stamp_ns:
            return refuse(
                f"{LATE}the plant moved on to the scan of {iso_from_ns(readback.stamp_ns)} before this decision"
            )
        if not accepted:
            return refuse(f"optimizer fallback: {solution_reason}")
        values = np.asarray(values, dtype=float)
        problem = self.check(values, u_now) or self._check_plant(values, source_stamp_ns, readback)
        if problem:
            return refuse(f"final check failed: {problem}")
        if self.mode is Mode.ADVISORY:
            return refuse("advisory: solution shown, not commanded")
        self.heartbeat += 1
        self.last_command = (source_stamp_ns, values.copy())
        return Decision(True, values.copy(), self.mode, solution_reason or "optimum", self.heartbeat)

    def check(self, values: np.ndarray, u_now: np.ndarray) -> str:
        """Empty when ``values`` lie in bounds and within one move of ``u_now``; else the first problem."""
        if values.shape != self.lower.shape or not np.isfinite(values).all():
            return "wrong length or non-finite values"
        for k in np.flatnonzero((values < self.lower - FINAL_CHECK_TOL) | (values > self.upper + FINAL_CHECK_TOL)):
            return f"{self.names[k]} = {values[k]:.6g} outside [{self.lower[k]:g}, {self.upper[k]:g}]"
        return self._check_moves(values, u_now, "")

    def _check_plant(self, values: np.ndarray, source_stamp_ns: int, readback: Readback | None) -> str:
        """The moves from the freshest read-back, and from the last command sent while the plant
        has reported no scan after it (and the DCS may still hold it)."""
        problem = "" if readback is None else self._check_moves(values, readback.values, " from the read-back")
        if not problem and self.last_command is not None:
            sent_ns, sent = self.last_command
            reported_ns = max(source_stamp_ns, readback.stamp_ns if readback is not None else source_stamp_ns)
            if reported_ns <= sent_ns and source_stamp_ns - sent_ns <= self.hold_ns:
                problem = self._check_moves(values, sent, " from the last command sent")
        return problem

    def _check_moves(self, values: np.ndarray, reference: np.ndarray, what: str) -> str:
        # a reference that is not known (NaN: not reported in this scan) constrains nothing
        with np.errstate(invalid="ignore"):
            over = np.abs(values - reference) > self.max_move + FINAL_CHECK_TOL
        for k in np.flatnonzero(over):
            return f"{self.names[k]} moves {values[k] - reference[k]:+.6g}{what}, limit {self.max_move[k]:g}"
        return ""
