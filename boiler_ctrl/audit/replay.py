"""Steps 3 and 4: re-derive every prediction and re-solve every tick, each stage from the recorded
input of that stage.

The recorded frames go, in recorded order, through a fresh input validator, predictor and
compensator built from the recorded model and configuration (the recorder's clock standing for
"now"); each recorded prediction must match to ``PREDICTION_TOL`` (relative). Each recorded
solution is re-solved by a fresh OSQP controller from the recorded prediction and frame, with the
recorded solver settings and no wall-clock limit (an iteration limit only), so the verdict is the
same on an idle and a loaded machine: its values must match to ``SOLUTION_TOL_MOVES`` of a move
limit, or be feasible and as good to ``OBJECTIVE_ABS_TOL`` in objective units (flat optima exist).
The controller solves every tick from the same start, so ticks lost in a restart or a cut do not
change how the ticks after them re-solve.

After a predictor restart the compensation came from a state file the recording does not hold,
so from there on only the model part of each prediction is re-derived.
"""

from __future__ import annotations

from collections.abc import Collection, Iterable
from typing import Any

import numpy as np

from boiler_ctrl.audit.report import OBJECTIVE_ABS_TOL, PREDICTION_TOL, SOLUTION_TOL_MOVES, AuditReport
from boiler_ctrl.audit.ticks import Key, Tick
from boiler_ctrl.core.history import iso_from_ns
from boiler_ctrl.core.margins import recorded_context
from boiler_ctrl.core.predictor import AffinePrediction, spread_from
from boiler_ctrl.core.qp import QPBuilder, TickProblem, objective_value
from boiler_ctrl.core.reasons import SOLVER_GAVE_UP, ReasonCode, code_of
from boiler_ctrl.core.setup import ControllerSetup
from boiler_ctrl.core.tick import NO_TIME_LIMIT_S, Observer, ReceivedFrame, TickInput, TickSolver
from boiler_ctrl.core.validation import InputState

# solver statuses of a recorded fallback that a replay may well solve (recordings without codes)
SOLVER_GAVE_UP_STATUS = ("max_iter", "time_limit", "solver_error")
ROUNDING = 1e-9  # relative: the same objective computed two ways


class Replay:
    """Feeds the ticks through the controller's core once; :attr:`frame_values` and the series are
    what the later steps read.

    Args:
        gaps_before: ticks whose frame follows a gap in the frames the predictor saw.
    """

    def __init__(self, report: AuditReport, setup: ControllerSetup, gaps_before: Collection[Key]) -> None:
        self.report, self.setup, self.gaps_before = report, setup, gaps_before
        self.observer = Observer(setup)
        self.solver = TickSolver(setup, time_limit_s=NO_TIME_LIMIT_S)
        self.builder = self.solver.controller.builder
        self.identify_builder = self.solver.identification.controller.builder
        self.u_cols, self.y_cols = setup.u_cols, setup.y_cols
        self.frame_values: dict[Key, np.ndarray] = {}  # validated values as the controller used them
        self.series: dict[str, list[Any]] = {"stamps": [], "predicted": [], "actual": [], "objective": []}
        self._recomputed: dict[Key, AffinePrediction | None] = {}
        self._inputs: dict[Key, TickInput] = {}
        self._pending_offset: np.ndarray | None = None
        self._instances: dict[str, str | None] = {"predictor": None, "optimizer": None}
        self._after_restart = False
        self._codes: dict[Key, ReasonCode] = {}  # the replay's reason code of each prediction

    def run(self, ticks: Iterable[Tick]) -> None:
        for tick in ticks:
            if tick.frame is not None:
                self._frame(tick) if tick.seen_by_predictor else self._unseen_frame(tick)
            if tick.prediction is not None:
                self._prediction(tick)
            if tick.solution is not None:
                self._solution(tick)

    def _frame(self, tick: Tick) -> None:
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
        values = observation.values
        if tick.key in self.gaps_before and self.report.restarts:
            # frames lost while the recorder restarted: the predictor saw them, the replay cannot
            self._after_restart = True
        self.frame_values[tick.key] = values
        if self._pending_offset is not None and np.isfinite(values).all():
            self.series["stamps"].append(tick.stamp_ns)
            self.series["predicted"].append(self.setup.gain @ values[self.u_cols] + self._pending_offset)
            self.series["actual"].append(values[self.y_cols])
        prediction = observation.prediction
        self._recomputed[tick.key] = prediction
        self._codes[tick.key] = observation.code
        self._pending_offset = prediction.offset if prediction is not None else None
        self.report.ticks += 1

    def _unseen_frame(self, tick: Tick) -> None:
        """A frame the predictor never saw: the replay must not see it either, exactly as the
        predictor did not; its values still count for the command checks and the KPIs."""
        self.frame_values[tick.key] = np.asarray(tick.frame.values, dtype=float)
        self.report.ticks += 1

    def _restarted(self, node: str, instance: str) -> bool:
        """Whether a message from ``node`` comes from a new instance (a restarted node)."""
        previous, self._instances[node] = self._instances[node], instance
        return previous is not None and previous != instance

    def _prediction(self, tick: Tick) -> None:
        msg, report = tick.prediction, self.report
        if self._restarted("predictor", msg.header.frame_id):
            self._after_restart = True
            report.restarts.append(
                f"predictor restarted ({msg.header.frame_id}); compensation taken as recorded from there on"
            )
        if tick.key not in self._recomputed:
            if report.interrupted:
                report.gaps.append(f"prediction at {iso_from_ns(tick.stamp_ns)} for a frame lost in a restart or cut")
            else:
                report.differ(tick.stamp_ns, "prediction for a frame that is not in the recording")
            return
        ours = self._recomputed[tick.key]
        recorded_offset = np.asarray(msg.offset, dtype=float)
        if ours is None:
            if msg.valid and not self._after_restart:
                report.differ(
                    tick.stamp_ns, "recorded a prediction where the replay has none (window or unusable frame)"
                )
        elif not msg.valid:
            if not self._after_restart:
                report.differ(tick.stamp_ns, f"recorded no prediction ({msg.reason}) where the replay has one")
        else:
            self._compare_prediction(tick, ours, recorded_offset)
        recorded_code = code_of(getattr(msg, "reason_code", 0))
        replayed_code = self._codes[tick.key]
        if recorded_code not in (ReasonCode.UNSPECIFIED, replayed_code) and not self._after_restart:
            report.differ(
                tick.stamp_ns, f"prediction reason recorded {recorded_code.name}, the replay gives {replayed_code.name}"
            )
        if msg.valid:
            frame = self.frame_values[tick.key]
            # each stage is re-derived from the recorded input of that stage
            spread = spread_from(getattr(msg, "error_spread", None), len(self.setup.catalog.targets))
            compensation = np.asarray(msg.compensation, dtype=float)
            u_now = frame[self.u_cols]
            limits = recorded_context(self.setup.config, spread, *_limit_fields(msg))
            recorded = AffinePrediction(
                tick.stamp_ns, self.setup.gain, recorded_offset, compensation, spread, u_now, limits
            )
            self._inputs[tick.key] = TickInput(tick.stamp_ns, frame, recorded, InputState(int(msg.input_state)))

    def _compare_prediction(self, tick: Tick, ours: AffinePrediction, recorded_offset: np.ndarray) -> None:
        compensation = np.asarray(tick.prediction.compensation)
        if self._after_restart:
            pairs = [("offset", recorded_offset - compensation, ours.model_offset)]
        else:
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
                pairs += [
                    (what, np.asarray(f, dtype=float), mine)
                    for what, f, mine in zip(names, fields, ours.limits.arrays(), strict=True)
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

    def _solution(self, tick: Tick) -> None:
        msg, report, where = tick.solution, self.report, iso_from_ns(tick.stamp_ns)
        if self._restarted("optimizer", msg.header.frame_id):
            report.restarts.append(f"optimizer restarted ({msg.header.frame_id})")
        tick_input = self._inputs.get(tick.key)
        if tick_input is None:
            if msg.accepted and tick.prediction is None:
                # the recorder missed the prediction (a node restarting and DDS matching anew):
                # this tick cannot be re-derived, but its command is still checked
                report.gaps.append(f"solution at {where} whose prediction is not in the recording")
            elif msg.accepted and report.restarts:
                report.gaps.append(f"solution at {where} whose prediction was lost in a restart")
            elif msg.accepted:
                report.differ(tick.stamp_ns, "an accepted solution without a valid prediction")
            return
        test_move = np.asarray(getattr(msg, "test_move", ()), dtype=float)  # none before the field existed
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
                report.gaps.append(f"solver fallback at {where} ({msg.reason}) where a replay solves")
            else:
                report.differ(
                    tick.stamp_ns,
                    f"solution accepted={msg.accepted} ({msg.reason}), replay accepted={ours.accepted} ({ours.reason})",
                )
        elif ours.accepted:
            self._compare_solution(tick, problem, ours.values, ours.objective, builder)
            self.series["objective"].append((tick.stamp_ns, float(msg.objective)))
        elif recorded_code is not ReasonCode.UNSPECIFIED and recorded_code is not ours.code and not gave_up:
            report.differ(
                tick.stamp_ns, f"solution reason recorded {recorded_code.name}, the replay gives {ours.code.name}"
            )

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


def _close(a: np.ndarray, b: np.ndarray, rel: float) -> bool:
    return bool(np.all(np.abs(a - b) <= rel * np.maximum(1.0, np.abs(b))))
