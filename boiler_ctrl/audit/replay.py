"""Steps 3 and 4: re-derive every prediction and re-solve every tick, each stage from the recorded
input of that stage, one tick at a time as the recording is read.

The recorded frames go, in recorded order, through a fresh input validator, predictor and
compensator built from the recorded model and configuration (the recorder's clock standing for
"now"); each recorded prediction must match to ``PREDICTION_TOL`` (relative), and its reason:
the code, and for a tick without a prediction the prose the validation gives. A predictor that
started from a restored compensator state announced that state on /controller/run_info, so the
replay starts that predictor's ticks from the same state. Each recorded solution is re-solved by
a fresh OSQP controller from the recorded prediction and frame, with the recorded solver settings
and no wall-clock limit (an iteration limit only), so the verdict is the same on an idle and a
loaded machine: its values must match to ``SOLUTION_TOL_MOVES`` of a move limit, or be feasible
and as good to ``OBJECTIVE_ABS_TOL`` in objective units (flat optima exist); its reason must be
the one the re-solve gives (the limits' notes word for word; how far an output limit was
softened is the solver's number, so only which limit). The controller solves every tick from the
same start, so ticks lost in a restart or a cut do not change how the ticks after them re-solve.

Where a predictor restart or the recorder's cannot be followed exactly (frames the restarted
predictor saw but the recording lost), or the recording begins after its source's first frames
(a recorder that could not write from the start), only the model part of each prediction is
re-derived at first, the rest again as the replay's own windows come to hold only recorded
frames (:class:`Resync`; a gap names the ticks). A restarted predictor's announced state must be
what the replay's compensator held at the tick the state names.
"""

from __future__ import annotations

import copy
from collections import deque
from typing import Any

import numpy as np

from boiler_ctrl.audit.completeness import FrameGap
from boiler_ctrl.audit.report import (
    LOST_FRAME,
    LOST_PREDICTION,
    OBJECTIVE_ABS_TOL,
    PREDICTION_TOL,
    SOLUTION_TOL_MOVES,
    AuditReport,
    Node,
)
from boiler_ctrl.audit.series import Decimated
from boiler_ctrl.audit.ticks import Tick
from boiler_ctrl.core.compensator import ErrorCompensator, restored_compensator
from boiler_ctrl.core.errors import BoilerCtrlError
from boiler_ctrl.core.features import usable_mask
from boiler_ctrl.core.gate import Mode, mode_name
from boiler_ctrl.core.history import NS_PER_S, iso_from_ns
from boiler_ctrl.core.margins import recorded_context
from boiler_ctrl.core.predictor import AffinePrediction, spread_from
from boiler_ctrl.core.qp import QPBuilder, TickProblem, objective_value
from boiler_ctrl.core.reasons import SOLVER_GAVE_UP, ReasonCode, code_of
from boiler_ctrl.core.setup import ControllerSetup
from boiler_ctrl.core.tick import NO_TIME_LIMIT_S, Observation, Observer, ReceivedFrame, TickInput, TickSolver
from boiler_ctrl.core.validation import InputState, received_input_state

# solver statuses of a recorded fallback that a replay may well solve (recordings without codes)
SOLVER_GAVE_UP_STATUS = ("max_iter", "time_limit", "solver_error")
ROUNDING = 1e-9  # relative: the same objective computed two ways
SOFTENED = "output limit on "  # a solution's note whose number is the solver's, not the limits'
# fallbacks whose prose comes from the tick's inputs alone (the others name solver numbers)
INPUT_DERIVED = frozenset({ReasonCode.NO_PREDICTION, ReasonCode.NO_FRAME, ReasonCode.INVALID_INPUT, ReasonCode.NO_ROOM})
# the replay's compensator after each of this many recent ticks: what a restarted predictor's
# announced state (saved every state_every_ticks) is checked against
STATES_KEPT = 64
FRAMES_UNSEEN = "the predictor saw frames the recording lacks"
STATE_UNCHECKED = "the predictor started from a compensator state the recording cannot vouch for"


class PredictorStates:
    """What each predictor instance announced on /controller/run_info: the compensator state it
    restored (its document; None: it started empty)."""

    def __init__(self) -> None:
        self.states: dict[str, dict[str, Any] | None] = {}

    def announce(self, instance: str, state: dict[str, Any] | None) -> None:
        self.states[instance] = state  # the latest announcement of an instance is its decision

    def announced(self, instance: str) -> bool:
        return instance in self.states or "" in self.states  # recordings before instances were named


class Resync:
    """Where the replay cannot follow the predictor exactly (the predictor saw frames the
    recording lacks, or started from a state the recording cannot vouch for: one restored at the
    start, or one the replay does not hold): which parts of a prediction it derives exactly again, as each windowed
    state of its own observer comes to hold only what both saw since. The compensation and the
    error spread once the compensator took a whole window of errors without a reset; the
    margins once the margin window then took a whole window of compensated errors; the rolling
    windows once they took a whole window of values. Until then only the model part of each
    prediction is compared (the frames and the model alone give it)."""

    def __init__(self, observer: Observer, stamp_ns: int, why: str) -> None:
        self.observer, self.since_ns, self.why = observer, stamp_ns, why
        compensator, limits = observer.compensator, observer.limits
        self.resets, self.updates = compensator.resets, compensator.updates
        self.values = limits.values_seen
        self.errors: int | None = None  # margin errors seen when the compensation became exact
        self.exact_from: dict[str, int] = {}  # part -> the first frame it was derived exactly again

    def advance(self, stamp_ns: int) -> None:
        """After each frame the observer took."""
        compensator, limits = self.observer.compensator, self.observer.limits
        if compensator.resets != self.resets:  # the window begins again: count from here
            self.resets, self.updates, self.errors = compensator.resets, compensator.updates, None
            self.exact_from = {}
        if self.errors is None and self.compensation:
            self.errors = limits.errors_seen
        for part, exact in (("compensation and error spread", self.compensation), ("margins", self.margins)):
            if exact:
                self.exact_from.setdefault(part, stamp_ns)
        if self.windows:
            self.exact_from.setdefault("rolling windows", stamp_ns)

    def gap(self, until: str) -> str:
        """The ticks derived in part, in words."""
        parts = ("compensation and error spread", "margins", "rolling windows")
        exact = "; ".join(
            f"{part} from {iso_from_ns(self.exact_from[part])}" if part in self.exact_from else f"{part} never"
            for part in parts
        )
        return (
            f"predictions from {iso_from_ns(self.since_ns)} to {until} re-derived in part ({self.why}): the model "
            f"part throughout; {exact} (once the replay's windows held only recorded frames)"
        )

    @property
    def compensation(self) -> bool:
        compensator = self.observer.compensator
        return compensator.updates - self.updates >= compensator.window

    @property
    def margins(self) -> bool:
        limits = self.observer.limits
        return self.errors is not None and limits.errors_seen - self.errors >= (limits.errors.maxlen or 0)

    @property
    def windows(self) -> bool:
        limits = self.observer.limits
        return limits.values_seen - self.values >= (limits.values.maxlen or 0)

    @property
    def done(self) -> bool:
        return self.compensation and self.margins and self.windows


class Replay:
    """Feeds the ticks through the controller's core; :meth:`tick` returns the values the
    controller used (what the later steps check the commands against)."""

    def __init__(self, report: AuditReport, setup: ControllerSetup, predictors: PredictorStates) -> None:
        self.report, self.setup, self.predictors = report, setup, predictors
        self.observer: Observer | None = None
        self.solver = TickSolver(setup, time_limit_s=NO_TIME_LIMIT_S)
        self.builder = self.solver.controller.builder
        self.identify_builder = self.solver.identification.controller.builder
        self.u_cols, self.y_cols = setup.u_cols, setup.y_cols
        self.series: dict[str, Decimated] = {
            "stamps": Decimated(),
            "predicted": Decimated(),
            "actual": Decimated(),
            "objective": Decimated(),
        }
        self._pending_offset: np.ndarray | None = None
        self._instance: str | None = None  # the predictor instance of the last recorded prediction
        self._optimizer: str | None = None
        self._retired: set[str] = set()  # optimizer instances another took over from
        # the test moves each optimizer instance draws, from the design's seed (mode IDENTIFY)
        self._draws = self.solver.identification.fresh_sequence()
        self._draws_of: str | None = None
        self._move_ns = 0  # the tick of the last recorded test move of that instance
        self._holds_since_move = 0  # its solutions since then without a move (no draw)
        self._last_mode: int | None = None  # of the last recorded decision
        # the frames the last recorded prediction and solution answered (where a restart begins)
        self._predicted_ns: int | None = None
        self._solved_ns: int | None = None
        self._unannounced: set[str] = set()  # predictor instances named without an announcement
        self._last_seen_predicted = True  # the last tick the predictor saw has its prediction recorded
        self._resync: Resync | None = None  # None: the replay follows the predictor exactly
        self._held: deque[tuple[int, np.ndarray]] = deque(maxlen=STATES_KEPT)  # (stamp, errors) while exact
        self._frame_stamps: deque[int] = deque(maxlen=2 * STATES_KEPT)  # of every recent frame, seen or not
        # this tick's: the replay's observation, and the input of stage 2 from the recorded prediction
        self._observation: Observation | None = None
        self._input: TickInput | None = None

    def tick(self, tick: Tick, gap: FrameGap | None) -> tuple[np.ndarray | None, bool]:
        """``(values, running)``: the frame's values as the controller used them (None: no frame)
        and whether the unit ran (what the KPIs are computed over)."""
        self._observation, self._input, values, running = None, None, None, False
        if tick.frame is not None:
            self._frame_stamps.append(tick.stamp_ns)
            if tick.seen_by_predictor:
                values = self._frame(tick, gap)
                observation = self._observation
                assert observation is not None
                # the validation tells a good frame of a running unit; only a bad frame is looked at again
                running = observation.input_state is InputState.GOOD or (
                    observation.code is not ReasonCode.UNIT_NOT_RUNNING
                    and bool(usable_mask(values, self.setup.catalog)[0])
                )
            else:
                values = np.asarray(tick.frame.values, dtype=float)
                running = bool(usable_mask(values, self.setup.catalog)[0])
            self.report.ticks += 1
        if tick.prediction is not None:
            self._prediction(tick)
            self._predicted_ns = tick.stamp_ns
        if tick.solution is not None:
            self._solution(tick)
            self._solved_ns = tick.stamp_ns
        return values, running

    # --- stage 1 ------------------------------------------------------------------------------
    def _follow_predictor(self, tick: Tick) -> None:
        """Before the frame goes in: the predictor instance that answered it. An instance that
        announced itself on /controller/run_info starts from what it announced (an empty
        compensator, or the state it restored); one that never did is no restart."""
        instance = str(tick.prediction.header.frame_id) if tick.prediction is not None else None
        if self.observer is not None and (instance is None or instance == self._instance):
            return
        if self.observer is not None and self._instance is None:
            # the first prediction recorded after ticks whose predictions were not: the replay
            # began without knowing what this instance restored
            self._instance = instance
            if self.predictors.states.get(instance or "") is not None:
                self._inexact(tick, STATE_UNCHECKED)
            return
        if instance is not None and not self.predictors.announced(instance):
            if instance not in self._unannounced:
                self._unannounced.add(instance)
                self.report.failures.append(
                    f"predictor instance {instance!r} predicted at {iso_from_ns(tick.stamp_ns)} but never announced "
                    f"itself on /controller/run_info (one segment of a recording has one predictor instance)"
                )
            if self.observer is not None:
                return  # no restart: the replay goes on as the instance before
        state = self.predictors.states.get(instance) if instance is not None else None
        compensator = self._compensator(state, tick)
        restarted = self.observer is not None
        vouched = restarted and state is not None and self._check_announced(instance, state, compensator, tick)
        if restarted:
            self.report.restarted(
                f"predictor restarted ({instance})"
                + (f", from the compensator state it announced ({compensator.filled} errors)" if compensator else ""),
                Node.PREDICTOR,
                self._predicted_ns,
                tick.stamp_ns,
            )
        self.observer = Observer(self.setup, compensator)
        self._pending_offset = None
        self._instance = instance
        self._exact(tick)
        # exact from the start when no tick the new instance may have seen lacks its prediction,
        # and its state (if any) is one the replay held
        if restarted and not self._last_seen_predicted:
            self._inexact(tick, FRAMES_UNSEEN)
        elif compensator is not None and not vouched:
            self._inexact(tick, STATE_UNCHECKED)

    def _inexact(self, tick: Tick, why: str) -> None:
        """From this tick the predictor's windows hold what the replay has not seen (``why``)."""
        assert self.observer is not None
        self._exact(tick)
        self._resync = Resync(self.observer, tick.stamp_ns, why)

    def _exact(self, tick: Tick) -> None:
        """The replay follows the predictor exactly again (from the next tick): the gap says
        which ticks were derived in part."""
        if self._resync is not None:
            self.report.gaps.append(self._resync.gap(iso_from_ns(tick.stamp_ns)))
        self._resync = None

    @property
    def _unfollowed(self) -> bool:
        """Whether the predictor could predict cannot be told yet: its windows may hold frames
        the replay has not seen."""
        return self._resync is not None and not self._resync.compensation

    def finish(self) -> None:
        """At the end of the recording: the ticks still derived in part."""
        if self._resync is not None:
            self.report.gaps.append(self._resync.gap("the end"))
            self._resync = None

    def _check_announced(
        self, instance: str | None, state: dict[str, Any], announced: ErrorCompensator | None, tick: Tick
    ) -> bool:
        """Whether a restarted predictor's restored state is what the instance before it held at
        the tick the state names (it saves every few ticks): the errors the replay derived from
        the recorded frames. One that differs, or names a tick inside those the replay holds that
        no predictor saw, or one after its restart, fails: the compensation the run acted on would
        be the announcer's, not the plant's. One the replay cannot vouch for (older than the
        ticks it keeps, or from ticks it followed in part) is a gap, and the replay then derives
        the predictions in part until its own windows refilled."""
        last = state.get("last_stamp_ns")
        last_ns = last if isinstance(last, int) else None
        kept = dict(self._held)
        held = kept.get(last_ns) if last_ns is not None else None
        where = f"predictor {instance!r} at {tick.where}"
        if announced is None:
            return False  # the state itself was refused (a failure already)
        # (a tick whose prediction and solution the recorder both lost is no tick the replay held)
        no_frame = held is None and last_ns not in self._frame_stamps
        if last_ns is not None and (last_ns > tick.stamp_ns or (kept and min(kept) < last_ns < max(kept) and no_frame)):
            self.report.failures.append(
                f"{where} announced a compensator state ending at {last_ns}, which is no tick the predictor before "
                "it saw"
            )
            return False
        if last_ns is None or held is None:
            self.report.gaps.append(
                f"{where} announced a compensator state ending at {last!r} that the replay cannot check (not among "
                f"the last {STATES_KEPT} ticks it followed exactly)"
            )
            return False
        if announced.held.shape != held.shape or not _close(announced.held, held, PREDICTION_TOL):
            self.report.failures.append(
                f"{where} announced a compensator state of {announced.filled} errors ending at "
                f"{iso_from_ns(last_ns)} that is not what the predictor held then ({held.shape[0]} errors the "
                "recorded frames give)"
            )
            return False
        return True

    def _compensator(self, state: dict[str, Any] | None, tick: Tick) -> ErrorCompensator | None:
        if state is None:
            return None
        try:
            return restored_compensator(state, self.setup.model_sha256, len(self.setup.catalog.targets))
        except BoilerCtrlError as err:
            self.report.failures.append(
                f"a predictor announced a compensator state the model cannot take ({err}); ticks from "
                f"{iso_from_ns(tick.stamp_ns)} cannot be re-derived"
            )
            return None

    def _frame(self, tick: Tick, gap: FrameGap | None) -> np.ndarray:
        self._follow_predictor(tick)
        assert self.observer is not None
        msg = tick.frame
        # the same stage the predictor ran, with the recorder's clock as "now"
        observation = self.observer.observe(
            ReceivedFrame(
                tick.stamp_ns,
                tuple(msg.names),
                np.asarray(msg.values, dtype=float),
                np.frombuffer(bytes(msg.quality), dtype=np.uint8),
                np.asarray(getattr(msg, "age_s", ())),
                tick.frame_log_ns,
            )
        )
        if gap is not None and gap.unseen:
            # frames the predictor saw and the recording lost: the replay cannot follow them
            self._inexact(tick, FRAMES_UNSEEN)
        elif self._resync is not None:
            self._resync.advance(tick.stamp_ns)
            if self._resync.done:
                self._exact(tick)
        if self._resync is None:
            self._held.append((tick.stamp_ns, self.observer.compensator.held))
        else:
            self._held.clear()
        values = observation.values
        if self._pending_offset is not None and np.isfinite(values).all():
            self.series["stamps"].append(tick.stamp_ns)
            self.series["predicted"].append(self.setup.gain @ values[self.u_cols] + self._pending_offset)
            self.series["actual"].append(values[self.y_cols])
        prediction = observation.prediction
        self._observation = observation
        self._pending_offset = prediction.offset if prediction is not None else None
        self._last_seen_predicted = tick.prediction is not None
        return values

    def _prediction(self, tick: Tick) -> None:
        msg, report = tick.prediction, self.report
        ours = self._observation
        if ours is None:
            report.unexplained(
                "prediction for a frame that is not in the recording",
                tick.stamp_ns,
                LOST_FRAME,
                f"prediction at {iso_from_ns(tick.stamp_ns)} for a frame lost in a restart or cut",
                difference=True,
            )
            return
        recorded_offset = np.asarray(msg.offset, dtype=float)
        if ours.prediction is None:
            if msg.valid and not self._unfollowed:
                report.differ(
                    tick.stamp_ns, "recorded a prediction where the replay has none (window or unusable frame)"
                )
        elif not msg.valid:
            if not self._unfollowed:
                report.differ(tick.stamp_ns, f"recorded no prediction ({msg.reason}) where the replay has one")
        else:
            self._compare_prediction(tick, ours.prediction, recorded_offset)
        recorded_code = code_of(getattr(msg, "reason_code", 0))
        if not self._unfollowed and recorded_code is not ReasonCode.UNSPECIFIED:
            if recorded_code is not ours.code:
                report.differ(
                    tick.stamp_ns, f"prediction reason recorded {recorded_code.name}, the replay gives {ours.code.name}"
                )
            elif not msg.valid and msg.reason != ours.reason:
                report.differ(
                    tick.stamp_ns, f"prediction reason recorded {msg.reason!r}, the replay gives {ours.reason!r}"
                )
        if msg.valid:
            frame = ours.values
            # each stage is re-derived from the recorded input of that stage
            spread = spread_from(getattr(msg, "error_spread", None), len(self.setup.catalog.targets))
            compensation = np.asarray(msg.compensation, dtype=float)
            u_now = frame[self.u_cols]
            limits = recorded_context(self.setup.config, spread, *_limit_fields(msg))
            recorded = AffinePrediction(
                tick.stamp_ns, self.setup.gain, recorded_offset, compensation, spread, u_now, limits
            )
            state, problem = received_input_state(msg.input_state)
            if problem:
                self.report.failures.append(f"tick {tick.where}: prediction {problem}")
            self._input = TickInput(tick.stamp_ns, frame, recorded, state)

    def _compare_prediction(self, tick: Tick, ours: AffinePrediction, recorded_offset: np.ndarray) -> None:
        compensation = np.asarray(tick.prediction.compensation)
        resync = self._resync
        pairs = [("offset", recorded_offset - compensation, ours.model_offset)]
        if resync is None or resync.compensation:
            pairs = [
                ("offset", recorded_offset, ours.offset),
                ("compensation", compensation, ours.compensation),
                (
                    "error spread",
                    spread_from(getattr(tick.prediction, "error_spread", None), compensation.size),
                    ours.error_spread,
                ),
            ]
        fields = _limit_fields(tick.prediction)
        if ours.limits is not None and all(len(f) for f in fields):  # recorded since the fields exist
            names = ("floor margin", "ceiling margin", "rolling window sum", "rolling window count")
            exact = (resync is None or resync.margins,) * 2 + (resync is None or resync.windows,) * 2
            pairs += [
                (what, np.asarray(f, dtype=float), mine)
                for what, f, mine, compared in zip(names, fields, ours.limits.arrays(), exact, strict=True)
                if compared
            ]
        for what, recorded, replay in pairs:
            if not _close(recorded, replay, PREDICTION_TOL):
                worst = int(np.argmax(np.abs(recorded - replay)))
                self.report.differ(
                    tick.stamp_ns,
                    f"prediction of {self.setup.catalog.targets[worst]}: recorded {what} {recorded[worst]:.9g}, "
                    f"replay {replay[worst]:.9g}",
                )
                return

    # --- stage 2 ------------------------------------------------------------------------------
    def _solution(self, tick: Tick) -> None:
        msg, report = tick.solution, self.report
        instance = str(msg.header.frame_id)
        if self._optimizer is not None and instance != self._optimizer:
            if instance in self._retired:
                # a restart makes a new instance, which never gives way to an old one again: two
                # writers of solutions at once (a forger on the topic, or a second optimizer)
                report.failures.append(
                    f"tick {tick.where}: solution of optimizer instance {instance!r} again, after "
                    f"{self._optimizer!r} took over: two writers of solutions at once"
                )
            else:
                report.restarted(f"optimizer restarted ({instance})", Node.OPTIMIZER, self._solved_ns, tick.stamp_ns)
            self._retired.add(self._optimizer)
        self._optimizer = instance
        test_move = np.asarray(getattr(msg, "test_move", ()), dtype=float)  # none before the field existed
        # every recorded move is checked, and takes its draw, whether or not this tick can be re-derived
        if test_move.size:
            if beyond := self._beyond_design(test_move):
                report.differ(tick.stamp_ns, beyond)
                return  # nothing to re-solve with: a move that cannot be superimposed
            if off := self._off_sequence(instance, test_move, tick) or self._outside_identify(tick):
                report.differ(tick.stamp_ns, off)
        elif self._draws_of == instance:  # a hold: no draw
            self._holds_since_move += 1
        self._last_mode = getattr(tick.decision, "mode", self._last_mode)
        tick_input = self._input
        if tick_input is None:
            if msg.accepted and tick.prediction is None:
                # the recorder missed the prediction (a node restarting and DDS matching anew):
                # this tick cannot be re-derived, but its command is still checked
                report.gaps.append(f"solution at {tick.where} whose prediction is not in the recording")
            elif msg.accepted:
                report.unexplained(
                    "an accepted solution without a valid prediction",
                    tick.stamp_ns,
                    LOST_PREDICTION,
                    f"solution at {tick.where} whose prediction was lost in a restart",
                    difference=True,
                )
            return
        # mode IDENTIFY: the same recorded test move on the re-solved tick
        ours = self.solver.solve(tick_input, test_move=test_move if test_move.size else None)
        builder = self.identify_builder if test_move.size else self.builder
        assert tick_input.prediction is not None and tick_input.frame is not None  # kept only for valid ones
        problem = TickProblem.of(tick_input.prediction, tick_input.frame)
        recorded_code = code_of(getattr(msg, "reason_code", 0))
        gave_up = recorded_code in SOLVER_GAVE_UP or (
            recorded_code is ReasonCode.UNSPECIFIED and msg.status in SOLVER_GAVE_UP_STATUS
        )
        if bool(msg.accepted) != ours.accepted:
            if ours.accepted and gave_up:
                report.gaps.append(f"solver fallback at {tick.where} ({msg.reason}) where a replay solves")
            else:
                report.differ(
                    tick.stamp_ns,
                    f"solution accepted={msg.accepted} ({msg.reason}), replay accepted={ours.accepted} ({ours.reason})",
                )
        elif ours.accepted:
            self._compare_solution(tick, problem, ours.values, ours.objective, builder)
            if recorded_code is not ReasonCode.UNSPECIFIED and _notes(msg.reason) != _notes(ours.reason):
                report.differ(
                    tick.stamp_ns, f"solution reason recorded {msg.reason!r}, the re-solve gives {ours.reason!r}"
                )
            self.series["objective"].append((tick.stamp_ns, float(msg.objective)))
        elif recorded_code is not ReasonCode.UNSPECIFIED and not gave_up:
            if recorded_code is not ours.code:
                report.differ(
                    tick.stamp_ns, f"solution reason recorded {recorded_code.name}, the replay gives {ours.code.name}"
                )
            elif recorded_code in INPUT_DERIVED and msg.reason != ours.reason:
                report.differ(
                    tick.stamp_ns, f"solution reason recorded {msg.reason!r}, the replay gives {ours.reason!r}"
                )
            elif not str(msg.reason).startswith(recorded_code.text):
                report.differ(tick.stamp_ns, f"solution reason {msg.reason!r} is not the prose of {recorded_code.name}")

    def _beyond_design(self, move: np.ndarray) -> str:
        """Why a recorded test move is not one the identification design draws ("" when it is):
        a command passed off as a test move would otherwise be re-derived as the solution plus it."""
        catalog, config = self.setup.catalog, self.setup.config
        if move.shape != config.move_limits.shape or not np.isfinite(move).all():
            return f"recorded test move of {move.size} values, not {config.move_limits.size} finite ones"
        largest = self.solver.identification.sequence.largest_moves(config.move_limits)
        j = int(np.argmax(np.abs(move) / largest))
        if abs(move[j]) > largest[j] * (1 + 1e-9):
            return (
                f"recorded test move of {catalog.controllables[j]} is {abs(move[j]) / config.move_limits[j]:.3g} "
                f"move limits; the design (identification.amplitude_moves "
                f"{config.identification.amplitude_moves:g}) draws at most {largest[j] / config.move_limits[j]:.3g}"
            )
        return ""

    def _off_sequence(self, instance: str, move: np.ndarray, tick: Tick) -> str:
        """Why a recorded test move is not the optimizer's next draw ("" when it is). Each optimizer
        instance draws one move per tick it solves in mode IDENTIFY, from the design's seed, and
        each such solution carries its move; a move within the design's size but of the forger's
        choosing (a damper pushed one way every tick) is a command no controller drew. A draw is
        looked past only for a tick whose solution the recording lacks (a finding of its own), so
        a forger cannot pick among the next draws."""
        max_move = self.setup.config.move_limits
        if instance != self._draws_of:
            self._draws, self._draws_of = self.solver.identification.fresh_sequence(), instance
            lost = 0
        else:
            ticks = round((tick.stamp_ns - self._move_ns) / (self.setup.catalog.tick_s * NS_PER_S))
            lost = max(0, ticks - 1 - self._holds_since_move)
        self._move_ns, self._holds_since_move = tick.stamp_ns, 0
        for skipped in range(lost + 1):
            trial = copy.deepcopy(self._draws)
            for _ in range(skipped + 1):
                drawn = trial.next_move(max_move)
            if np.allclose(drawn, move, rtol=0.0, atol=1e-9 * float(max_move.min())):
                self._draws = trial
                return ""
        self._draws.next_move(max_move)  # the forged tick took a draw: the genuine ones after it still match
        return (
            f"recorded test move is not the next one the design's sequence draws (identification.seed "
            f"{self.setup.config.identification.seed}; {lost} solutions lost since the last move)"
        )

    def _outside_identify(self, tick: Tick) -> str:
        """A test move on a tick of another mode ("" in IDENTIFY): the optimizer draws only in mode
        IDENTIFY, as the setpoint announced it (its decision of this tick or of the one before, the
        announcement reaching the optimizer a tick late at a switch)."""
        modes = {int(m) for m in (getattr(tick.decision, "mode", None), self._last_mode) if m is not None}
        if not modes or Mode.IDENTIFY in modes:
            return ""
        return f"a test move on a tick in mode {mode_name(min(modes))}: the optimizer draws them only in IDENTIFY"

    def _compare_solution(
        self, tick: Tick, problem: TickProblem, values: np.ndarray, objective: float, builder: QPBuilder
    ) -> None:
        msg, config, limits = tick.solution, self.setup.config, self.setup.limits
        recorded_u = np.asarray(msg.values, dtype=float)
        moves = np.abs(recorded_u - values) / limits.move_scale
        recorded_objective = objective_value(
            config, limits, builder.gain @ recorded_u + problem.offset, recorded_u, problem.u_now
        )
        feasible = builder.verify(recorded_u, problem, builder.bounds(problem)) == ""
        as_good = feasible and abs(recorded_objective - objective) <= OBJECTIVE_ABS_TOL
        if moves.max() > SOLUTION_TOL_MOVES and not as_good:
            j = int(np.argmax(moves))
            self.report.differ(
                tick.stamp_ns,
                f"solution {self.setup.catalog.controllables[j]}: recorded {msg.values[j]:.9g}, replay {values[j]:.9g}",
            )
        elif abs(msg.objective - recorded_objective) > ROUNDING * max(1.0, abs(recorded_objective)):
            self.report.differ(
                tick.stamp_ns,
                f"objective recorded {msg.objective:.9g}, the recorded values give {recorded_objective:.9g}",
            )


def _limit_fields(msg: Any) -> tuple[Any, Any, Any, Any]:
    """A recorded prediction's margins and windows (empty in recordings made before they existed)."""
    return tuple(getattr(msg, name, ()) for name in ("margin_low", "margin_high", "window_sum", "window_count"))  # type: ignore[return-value]


def _notes(reason: str) -> tuple[str, ...]:
    """A solution's reason as the limits give it: each note word for word, except how far an
    output limit was softened (the solver's number), of which only the limit is kept."""
    return tuple(
        note.split(" softened by ")[0] + " softened" if note.startswith(SOFTENED) and " softened by " in note else note
        for note in str(reason).split("; ")
    )


def _close(a: np.ndarray, b: np.ndarray, rel: float) -> bool:
    return bool(np.all(np.abs(a - b) <= rel * np.maximum(1.0, np.abs(b))))
