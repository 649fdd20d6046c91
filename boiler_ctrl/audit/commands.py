"""Step 5, check commands: every tick's decision follows from its recorded solution and mode: its
reason code where the recording has codes, and its reason word for word where the gate's prose
can be re-derived (the code's prose with the solution's or the hold's detail; a refusal for
timing, or a hold whose cause came before a restart, at least begins with its code's prose).
Every published command lies inside bounds, move limits and sums of the frame it answers, was
published in a commanding mode (ON, IDENTIFY) and equals the solution it came from. A tick that
published nothing must say why."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from boiler_ctrl.audit.report import ANY_NODE, LOST_FRAME, LOST_SOLUTION, AuditReport
from boiler_ctrl.audit.series import Decimated
from boiler_ctrl.audit.ticks import Tick
from boiler_ctrl.core.command_check import FrameCheck
from boiler_ctrl.core.gate import COMMANDING, Mode, SetpointGate, mode_name, solution_input
from boiler_ctrl.core.history import iso_from_ns
from boiler_ctrl.core.qp import QPBuilder
from boiler_ctrl.core.reasons import LATE, OBSERVED_HOLDS, ReasonCode, code_of
from boiler_ctrl.core.setup import ControllerSetup
from boiler_ctrl.core.validation import InputState


class CommandCheck:
    """Goes through the ticks in order (mode changes are read off the decisions as they come)."""

    def __init__(
        self, report: AuditReport, setup: ControllerSetup, builder: QPBuilder, identify_builder: QPBuilder | None = None
    ) -> None:
        self.report, self.setup = report, setup
        # mode IDENTIFY commands within the widened region: checked against that one
        self.frame_check = FrameCheck(setup, builder, identify_builder or builder)
        self.gate = SetpointGate(setup.limits, setup.catalog.tick_s, Mode.ON)
        self.last_mode: int | None = None
        self.hold_known = False  # the audit's gate saw the shed tick of the HOLD in force (its detail)
        self.series: dict[str, Decimated] = {"command_stamps": Decimated(), "commands": Decimated()}

    def tick(self, tick: Tick, answered: np.ndarray | None) -> None:
        """``answered``: the frame's values as the controller used them (None: not recorded)."""
        if tick.decision is not None:
            self._decision(tick, answered)
        if tick.command is not None:
            self._command(tick, answered)

    def _decision(self, tick: Tick, answered: np.ndarray | None) -> None:
        msg, report = tick.decision, self.report
        if int(msg.mode) not in Mode._value2member_map_:
            report.failures.append(f"tick {tick.where}: a decision in mode {int(msg.mode)}, which is no mode")
            return
        if self.last_mode is not None and msg.mode != self.last_mode:
            # with the decision's reason: a HOLD for another participant names it
            why = f" ({msg.reason})" if msg.reason else ""
            report.mode_changes.append(f"{tick.where}: {Mode(self.last_mode).name} -> {Mode(msg.mode).name}{why}")
        self.last_mode = int(msg.mode)
        published = len(msg.values) > 0
        recorded_code = code_of(getattr(msg, "reason_code", 0))
        label = recorded_code.name if recorded_code is not ReasonCode.UNSPECIFIED else _legacy_label(msg, published)
        report.status_counts[label] = report.status_counts.get(label, 0) + 1
        if not published and not msg.reason:
            report.failures.append(f"tick {tick.where}: nothing published and no reason recorded")
        solution = tick.solution
        if solution is None or answered is None:
            if published:
                report.unexplained(
                    f"tick {tick.where}: a command whose solution or frame is not in the recording",
                    tick.stamp_ns,
                    LOST_SOLUTION if solution is None else LOST_FRAME,
                )
            return
        self.gate.mode = Mode(msg.mode)
        sent_before = self.gate.last_command
        tick_input = solution_input(
            self.setup.catalog.controllables, solution, tick.stamp_ns, tick.stamp_ns, answered[self.setup.u_cols]
        )
        if tick_input.accepted:
            tick_input = replace(
                tick_input, frame_check=self.frame_check.why(tick_input.values, answered, int(msg.mode))
            )
        expected = self.gate.decide(tick_input)
        # the gate's last command is the one the recording says went out
        self.gate.last_command = (tick.stamp_ns, np.asarray(msg.values, dtype=float)) if published else sent_before
        # a HOLD's detail is the reason of the tick that shed: known once the audit has seen it
        if int(solution.input_state) == InputState.SHED:
            self.hold_known = True
        elif msg.mode != Mode.HOLD:
            self.hold_known = False
        late = recorded_code in LATE or (recorded_code is ReasonCode.UNSPECIFIED and msg.reason.startswith("late: "))
        # the solution reached the setpoint node before the frame did (a restarted node, a busy
        # machine): which of two topics came first is timing too
        unseen = recorded_code is ReasonCode.NO_FRAME_SEEN
        if (late or unseen or recorded_code in OBSERVED_HOLDS) and not published:
            # held because a message came late, or for what the node saw around it (another participant,
            # no frames, the recorder): neither can be re-derived from the ticks, and holding is safe
            return
        if expected.publish != published:
            what = (
                f"decision published={published} ({msg.reason}), the gate on the recorded solution says "
                f"{expected.publish} ({expected.reason})"
            )
            if not published:
                # holding is safe, and what reached the setpoint node when is timing: any restart moves it
                report.unexplained(
                    what,
                    tick.stamp_ns,
                    ANY_NODE,
                    f"tick {tick.where}: {what}; a restarted node refuses until it has seen a frame",
                    difference=True,
                )
            else:
                report.differ(tick.stamp_ns, what)
        elif recorded_code is not ReasonCode.UNSPECIFIED and recorded_code is not expected.code:
            report.differ(
                tick.stamp_ns,
                f"decision reason recorded {recorded_code.name} ({msg.reason}), the gate on the recorded solution "
                f"says {expected.code.name} ({expected.reason})",
            )
        elif recorded_code is not ReasonCode.UNSPECIFIED:
            self._reason_text(tick, expected.code, expected.reason)

    def _reason_text(self, tick: Tick, code: ReasonCode, derived: str) -> None:
        """The recorded prose against the gate's: word for word where the gate's detail comes from
        the recorded inputs. The detail of a HOLD is the reason of the tick that shed: one the
        recording lost (a restart, a cut) explains a difference; without that tick, the prose must
        at least be the HOLD's."""
        recorded, report = str(tick.decision.reason), self.report
        if recorded == derived:
            return
        what = f"decision reason recorded {recorded!r}, the gate on the recorded solution says {derived!r}"
        if code is not ReasonCode.HOLD:
            report.differ(tick.stamp_ns, what)
        elif not recorded.startswith(code.text):
            report.differ(tick.stamp_ns, f"decision reason {recorded!r} is not the prose of {code.name}")
        elif self.hold_known:
            report.unexplained(
                what,
                tick.stamp_ns,
                ANY_NODE,
                f"tick {iso_from_ns(tick.stamp_ns)}: {what}; the tick that shed may be lost",
                difference=True,
            )

    def _command(self, tick: Tick, answered: np.ndarray | None) -> None:
        self.report.commands += 1
        check_command(self.report, tick.command, tick.stamp_ns, answered, tick.solution, self)
        self.series["command_stamps"].append(tick.stamp_ns)
        self.series["commands"].append(np.asarray(tick.command.values, dtype=float))


def _legacy_label(msg: Any, published: bool) -> str:
    """A decision recorded before reason codes: its reason's first words."""
    return "published" if published else (msg.reason.split(":")[0] or "no reason")


def check_command(
    report: AuditReport, msg: Any, source: int, frame: np.ndarray | None, solution: Any, check: CommandCheck
) -> None:
    """Mode ON, catalog names, inside bounds always; with its frame, inside move limits and sums
    too, and equal to its solution. A command whose frame or solution was lost beside a restart or
    a cut is a gap (it cannot be fully checked), anywhere else a failure."""
    setup = check.setup
    values = np.asarray(msg.values, dtype=float)
    if msg.mode not in COMMANDING:
        report.failures.append(
            f"command at {iso_from_ns(source)}: published in mode {mode_name(int(msg.mode))}, only ON or IDENTIFY may command"
        )
    if tuple(msg.names) != setup.catalog.controllables or values.shape != (len(setup.catalog.controllables),):
        report.failures.append(
            f"command at {iso_from_ns(source)}: names or length differ from the catalog's controllables"
        )
        return
    bounds = setup.limits.violation(values)
    if bounds:
        report.failures.append(f"command at {iso_from_ns(source)}: outside limits: {bounds}")
        report.commands_outside_limits += 1
    if frame is None:
        report.unexplained(f"command at {iso_from_ns(source)}: answers no recorded frame", source, LOST_FRAME)
        return
    # the limits depend on the frame alone (current values, the signals sums follow), not on the
    # prediction, so a command is checked in full even when its prediction is not in the recording
    why = check.frame_check.why(values, frame, int(msg.mode))
    if why and not bounds:
        report.failures.append(f"command at {iso_from_ns(source)}: outside limits: {why}")
        report.commands_outside_limits += 1
    if solution is None:
        # lost beside a restart (DDS matching anew), the command checked against its frame above
        report.unexplained(
            f"command at {iso_from_ns(source)}: its solution is not in the recording", source, LOST_SOLUTION
        )
    elif not np.array_equal(np.asarray(solution.values, dtype=float), values):
        report.failures.append(f"command at {iso_from_ns(source)}: differs from the solution it answers")
