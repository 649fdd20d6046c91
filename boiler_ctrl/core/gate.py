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

HOLD has causes (:class:`~boiler_ctrl.core.health.HoldCause`, each with its reason code): a critical
input bad for too long (the solution's input state says so), and what the setpoint node observes
around it (:class:`~boiler_ctrl.core.health.Health`: another participant on the command path, the
plant not following, no frames, the recorder not recording, ...). The gate is in HOLD while any
cause is in force and returns to the commanding mode asked for last when none is.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Any

import numpy as np

from boiler_ctrl.core.assembly import TagQuality
from boiler_ctrl.core.health import Health, HoldCause
from boiler_ctrl.core.history import NS_PER_S, iso_from_ns
from boiler_ctrl.core.reasons import ReasonCode, code_of, reason_text
from boiler_ctrl.core.setup import ControllableLimits
from boiler_ctrl.core.validation import InputState, received_input_state

HOLD_TICKS = 2  # how long a DCS keeps applying a command without a new one (its heartbeat timeout)


class Mode(enum.IntEnum):
    """Numbers match ``SetpointCommand.MODE_*``."""

    OFF = 0
    ADVISORY = 1
    ON = 2
    HOLD = 3
    IDENTIFY = 4  # as ON, with designed test moves superimposed (core.identification)


COMMANDING = (Mode.ON, Mode.IDENTIFY)  # the modes in which commands go to the DCS


def mode_name(value: int) -> str:
    """A recorded mode in words; a number that is no mode (a forged message's) as itself."""
    return Mode(value).name if value in Mode._value2member_map_ else str(value)


@dataclass(frozen=True)
class Decision:
    publish: bool
    values: np.ndarray | None  # the command when publish, else None
    mode: Mode
    code: ReasonCode
    reason: str
    heartbeat: int


@dataclass(frozen=True)
class Readback:
    """The controllables as the DCS reports them now: ``stamp_ns`` is the scan the plant is in;
    ``values`` NaN where the value did not arrive in that scan."""

    stamp_ns: int
    values: np.ndarray

    @classmethod
    def of(cls, stamp_ns: int, values: np.ndarray, quality: np.ndarray | None) -> Readback:
        """From values and their quality (0: good in this scan; None: all good)."""
        values = np.asarray(values, dtype=float)
        if quality is None or len(quality) == 0:
            return cls(stamp_ns, values)
        return cls(stamp_ns, np.where(np.asarray(quality) == TagQuality.GOOD, values, np.nan))


@dataclass(frozen=True)
class GateInput:
    """One solution to decide, with what the gate checks it against.

    ``u_now``: the controllables in the frame the solution answers (None: no frame seen yet);
    ``latest_frame_ns``: the newest frame seen (``u_now`` is that frame's: a solution answering a
    newer one is refused, for the frame it was computed from has not arrived); ``readback``: the
    freshest the DCS reported, when it reports them apart from the frames; ``input_state``: how
    good the frame behind the solution was (a shed input puts the gate in HOLD, a good one
    resumes it; ``reason`` then says why); ``frame_check``: the caller's verdict of
    ``core.command_check.FrameCheck`` on the values (sums need the whole frame, which the gate
    does not hold), so that a solution that keeps to bounds and moves but breaks a sum is refused."""

    answers_ns: int
    values: np.ndarray
    accepted: bool
    code: ReasonCode
    reason: str
    latest_frame_ns: int
    u_now: np.ndarray | None
    readback: Readback | None = None
    input_state: InputState = InputState.GOOD
    frame_check: str = ""  # what FrameCheck found against the frame answered; '' nothing
    test_move: bool = False  # the solution carries a designed test move (mode IDENTIFY's)


def solution_input(
    controllables: tuple[str, ...],
    solution: Any,
    answers_ns: int,
    latest_frame_ns: int,
    u_now: np.ndarray | None,
    readback: Readback | None = None,
) -> GateInput:
    """A Solution message (or a recorded one: the same fields) as the gate decides it, the same
    for the setpoint node and the audit. One whose names are not the controllables, or whose
    input state is no known one, is a fallback (never commanded): a forged message must not
    raise inside a callback."""
    names_ok = tuple(solution.names) == controllables and len(solution.values) == len(solution.names)
    values = np.asarray(solution.values, dtype=float) if names_ok else np.full(len(controllables), np.nan)
    state, state_problem = received_input_state(solution.input_state)
    accepted, code, reason = bool(solution.accepted), code_of(getattr(solution, "reason_code", 0)), solution.reason
    if not names_ok:
        accepted, code, reason = False, ReasonCode.NAMES_DIFFER, ReasonCode.NAMES_DIFFER.text
    elif state_problem:
        accepted, reason = False, state_problem
    return GateInput(
        answers_ns=answers_ns,
        values=values,
        accepted=accepted,
        code=code,
        reason=reason,
        latest_frame_ns=latest_frame_ns,
        u_now=u_now,
        readback=readback,
        input_state=state,
        test_move=len(getattr(solution, "test_move", ())) > 0,
    )


class SetpointGate:
    """Decides, per solution, whether a command goes to the DCS.

    Args:
        limits: bounds and the configured move limits.
        tick_s: the plant's tick; ``hold_ticks`` of them is how long a DCS holds the last command
            (the last command is checked that long).
    """

    def __init__(
        self, limits: ControllableLimits, tick_s: float, mode: Mode = Mode.OFF, hold_ticks: int = HOLD_TICKS
    ) -> None:
        self.limits = limits
        self.hold_ns = hold_ticks * tick_s * NS_PER_S
        self.mode = mode
        self.heartbeat = 0
        self.resume_mode = Mode.ON  # the commanding mode HOLD returns to
        self.last_command: tuple[int, np.ndarray] | None = None  # (stamp answered, values) of the last sent
        self.input_cause: HoldCause | None = None  # a critical input bad for too long
        self.health = Health()

    @property
    def causes(self) -> tuple[HoldCause, ...]:
        """Every HOLD cause in force, the input's first."""
        return (self.input_cause, *self.health.causes) if self.input_cause else self.health.causes

    @property
    def hold_code(self) -> ReasonCode:
        causes = self.causes
        return causes[0].code if causes else ReasonCode.UNSPECIFIED

    @property
    def hold_reason(self) -> str:
        return "; ".join(cause.text for cause in self.causes)

    def request_mode(self, mode: Mode) -> tuple[bool, str]:
        """An operator's request. HOLD is entered by the controller itself, never requested."""
        if mode is Mode.HOLD:
            return False, "HOLD cannot be requested; the controller enters it when something is wrong"
        if self.mode is Mode.HOLD and mode in COMMANDING:
            self.resume_mode = mode
            return False, f"in HOLD ({self.hold_reason}); {mode.name} resumes by itself once that is over"
        self.mode = mode
        return True, f"mode {mode.name}"

    def shed(self, code: ReasonCode, reason: str) -> None:
        """Stop commanding (the DCS keeps its base control) for ``code``: critical inputs bad."""
        self.input_cause = HoldCause(code, reason)
        self._follow_causes()

    def resume(self) -> None:
        """The input is good again (HOLD ends unless another cause is in force)."""
        self.input_cause = None
        self._follow_causes()

    def follow_input(self, state: InputState, reason: str) -> None:
        """Shed on a critical input bad for too long; resume only when the input is good again."""
        if state is InputState.SHED:
            self.shed(ReasonCode.INPUT_SHED, reason)
        elif state is InputState.GOOD:
            self.resume()

    def follow_health(self, health: Health) -> None:
        """What the node observes now: HOLD while any of its causes is in force."""
        self.health = health
        self._follow_causes()

    def _follow_causes(self) -> None:
        if self.causes and self.mode in COMMANDING:
            self.resume_mode = self.mode
            self.mode = Mode.HOLD
        elif not self.causes and self.mode is Mode.HOLD:
            self.mode = self.resume_mode

    def decide(self, tick: GateInput) -> Decision:
        self.follow_input(tick.input_state, tick.reason)

        def refuse(code: ReasonCode, detail: str = "", words: ReasonCode | None = None) -> Decision:
            reason = reason_text(words or code, detail)
            return Decision(False, None, self.mode, code, reason, self.heartbeat)

        if self.mode is Mode.OFF:
            return refuse(ReasonCode.MODE_OFF)
        if self.mode is Mode.HOLD:
            # a bad input is re-derived from the recorded solution; the other causes are said by code
            code = ReasonCode.HOLD if self.input_cause else self.hold_code
            return refuse(code, self.hold_reason, words=ReasonCode.HOLD)
        if tick.answers_ns < tick.latest_frame_ns:
            return refuse(ReasonCode.LATE_OLDER_FRAME)
        readback = tick.readback
        if readback is not None and readback.stamp_ns > tick.answers_ns:
            return refuse(ReasonCode.LATE_PLANT_MOVED_ON, f"the scan of {iso_from_ns(readback.stamp_ns)}")
        if tick.u_now is None:
            return refuse(ReasonCode.NO_FRAME_SEEN)
        if tick.answers_ns > tick.latest_frame_ns:
            # the solution overtook its frame: ``u_now`` is an older frame's, and a move checked
            # from there is checked from where the plant no longer is
            return refuse(
                ReasonCode.NO_FRAME_SEEN, f"the frame of {iso_from_ns(tick.answers_ns)} it answers has not arrived"
            )
        if not tick.accepted:
            return refuse(ReasonCode.FALLBACK, tick.reason)
        if tick.test_move and self.mode is not Mode.IDENTIFY:
            # the optimizer superimposes test moves on a mode message: one that was not the
            # setpoint node's (a forger's, or a replay) must not excite the plant in mode ON
            return refuse(ReasonCode.TEST_MOVE_OUT_OF_MODE, f"mode {self.mode.name}")
        if not np.isfinite(np.asarray(tick.u_now, dtype=float)).all():
            # a move is checked from where the plant is: a frame without that (a forged one's NaN)
            # would check no move at all (NaN constrains nothing, as in a read-back's missing tag)
            missing = [n for n, v in zip(self.limits.names, tick.u_now, strict=False) if not np.isfinite(v)]
            return refuse(ReasonCode.FINAL_CHECK_FAILED, f"the frame answered has no value of {', '.join(missing)}")
        values = np.asarray(tick.values, dtype=float)
        problem = (
            self.limits.violation(values, tick.u_now)
            or tick.frame_check
            or self._check_plant(values, tick.answers_ns, readback)
        )
        if problem:
            return refuse(ReasonCode.FINAL_CHECK_FAILED, problem)
        if self.mode is Mode.ADVISORY:
            return refuse(ReasonCode.ADVISORY)
        if self.last_command is not None and tick.answers_ns <= self.last_command[0] <= tick.latest_frame_ns:
            # one command per scan: a second solution for it is a copy or another writer's. (A last
            # command for a scan ahead of the newest frame answered a frame the plant's time has
            # left behind, one taken under a forged clock: it ends no later scan's command.)
            return refuse(ReasonCode.ALREADY_COMMANDED, f"at {iso_from_ns(self.last_command[0])}")
        self.heartbeat += 1
        self.last_command = (tick.answers_ns, values.copy())
        return Decision(True, values.copy(), self.mode, ReasonCode.COMMANDED, tick.reason or "optimum", self.heartbeat)

    def _check_plant(self, values: np.ndarray, answers_ns: int, readback: Readback | None) -> str:
        """The moves from the freshest read-back, and from the last command sent while the plant
        has reported no scan after it (and the DCS may still hold it)."""
        limits = self.limits
        problem = "" if readback is None else limits.move_violation(values, readback.values, " from the read-back")
        if not problem and self.last_command is not None:
            sent_ns, sent = self.last_command
            reported_ns = max(answers_ns, readback.stamp_ns if readback is not None else answers_ns)
            if reported_ns <= sent_ns and answers_ns - sent_ns <= self.hold_ns:
                problem = limits.move_violation(values, sent, " from the last command sent")
        return problem
