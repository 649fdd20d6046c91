"""The tick: three stages that the node graph, the twin and the audit all compose.

1. :class:`Observer` (the predictor node): a frame as received -> its validation (bad, stuck,
   missing signals; shedding and recovery), whether the unit runs, and the next tick's affine
   prediction with its error compensation;
2. :class:`TickSolver` (the optimizer node): a prediction and the frame it answers -> the verified
   OSQP optimum (in mode IDENTIFY with its test move), or a hold with its reason;
3. :class:`~boiler_ctrl.core.gate.SetpointGate` (the setpoint node): a solution -> a command or
   nothing, with its reason.

Each stage takes and returns typed records and does no I/O; what state a stage keeps (the lag
window, the compensator, bad-read counts, the test-move sequence, the heartbeat) is the state the
controller has to keep, so a replay that feeds the same records gets the same answers.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from boiler_ctrl.core.catalog import Catalog
from boiler_ctrl.core.compensator import ErrorCompensator
from boiler_ctrl.core.config import InputPolicy
from boiler_ctrl.core.features import usable_mask
from boiler_ctrl.core.identification import IdentificationSolver
from boiler_ctrl.core.margins import LimitTracker
from boiler_ctrl.core.predictor import AffinePrediction, OnlinePredictor, cold_start_rmse, new_compensator
from boiler_ctrl.core.qp import OsqpController, QPSolution, SolveStatus, TickProblem
from boiler_ctrl.core.reasons import ReasonCode
from boiler_ctrl.core.setup import ControllerSetup
from boiler_ctrl.core.validation import FrameValidator, InputState

NO_TIME_LIMIT_S = 1e10  # OSQP's own "no limit": an audit's replay must not depend on the machine's speed


@dataclass(frozen=True)
class ReceivedFrame:
    """A frame as it arrived: names, values, quality and ``age_s`` in the sender's order;
    ``received_ns`` the receiver's clock when it came (what "too old" is measured against)."""

    stamp_ns: int
    names: tuple[str, ...]
    values: np.ndarray
    quality: np.ndarray | None = None
    age_s: np.ndarray | None = None
    received_ns: int | None = None


@dataclass(frozen=True)
class Observation:
    """What stage 1 made of a frame: the values as the controller uses them (catalog order,
    non-critical bad signals held), how good the input is, and the prediction (None: with
    ``code`` and ``reason`` saying why not)."""

    stamp_ns: int
    values: np.ndarray
    input_state: InputState
    code: ReasonCode
    reason: str
    prediction: AffinePrediction | None


class InputCheck:
    """The first half of stage 1: a frame's validation (``core.validation``) and whether the unit
    runs (controllables inside their operating envelope). Used alone where there is no model to
    predict with (the twin's true-gain yardstick)."""

    def __init__(self, catalog: Catalog, policy: InputPolicy) -> None:
        self.catalog = catalog
        self.validator = FrameValidator(catalog, policy)

    def check(self, frame: ReceivedFrame) -> Observation:
        """The observation without a prediction (``code`` UNSPECIFIED when the frame is good)."""
        checked = self.validator.check(
            frame.names, frame.values, frame.quality, frame.stamp_ns, frame.received_ns, frame.age_s
        )
        state, code, reason = checked.state, checked.code, checked.reason
        if state is InputState.GOOD and not bool(usable_mask(checked.values, self.catalog)[0]):
            state, code, reason = InputState.DEGRADED, ReasonCode.UNIT_NOT_RUNNING, ReasonCode.UNIT_NOT_RUNNING.text
        return Observation(frame.stamp_ns, checked.values, state, code, reason, None)


class Observer:
    """Stage 1: input validation and prediction, one frame at a time, in order; each prediction
    carries the margins and rolling windows its output limits are held with (``core.margins``)."""

    def __init__(self, setup: ControllerSetup, compensator: ErrorCompensator | None = None) -> None:
        self.setup = setup
        self.input = InputCheck(setup.catalog, setup.config.inputs)
        fresh = new_compensator(setup.model, setup.config.compensation_window)
        self.predictor = OnlinePredictor(
            setup.model, setup.catalog, compensator=fresh if compensator is None else compensator.like(fresh)
        )
        self.limits = LimitTracker(setup.config, cold_start_rmse(setup.model))

    @property
    def compensator(self) -> ErrorCompensator:
        return self.predictor.compensator

    def observe(self, frame: ReceivedFrame) -> Observation:
        checked = self.input.check(frame)
        good = checked.input_state is InputState.GOOD
        # a frame that cannot be used breaks the lag window and the compensation: neither applies after it
        prediction = self.predictor.observe(frame.stamp_ns, checked.values, good)
        self.limits.observe(checked.values[self.setup.y_cols], self.predictor.last_compensated_error)
        if prediction is not None:
            prediction = replace(prediction, limits=self.limits.context(prediction.error_spread))
            return replace(checked, code=ReasonCode.PREDICTED, prediction=prediction)
        if good:
            return replace(checked, code=ReasonCode.WINDOW_FILLING, reason=ReasonCode.WINDOW_FILLING.text)
        return checked


@dataclass(frozen=True)
class TickInput:
    """What stage 2 has for a tick: the frame's values (catalog order; None: not received), the
    prediction (None: the predictor could not form one, ``code``/``reason`` say why) and how
    good the input behind it was."""

    stamp_ns: int
    frame: np.ndarray | None
    prediction: AffinePrediction | None
    input_state: InputState
    code: ReasonCode = ReasonCode.PREDICTED
    reason: str = ""


class TickSolver:
    """Stage 2: the QP of the tick, solved by OSQP and verified, or a recorded hold.

    Args:
        time_limit_s: OSQP's wall-clock limit per pass (None: the configuration's;
            :data:`NO_TIME_LIMIT_S` for an audit's replay).
    """

    def __init__(self, setup: ControllerSetup, time_limit_s: float | None = None) -> None:
        self.setup = setup
        self.controller = OsqpController(setup.catalog, setup.config, setup.gain, setup.validity)
        self.identification = IdentificationSolver(setup.catalog, setup.config, setup.gain, setup.validity)
        if time_limit_s is not None:
            for controller in (self.controller, self.identification.controller):
                controller.update_settings(time_limit=time_limit_s)

    def hold(self, frame: np.ndarray | None, code: ReasonCode, detail: str = "") -> QPSolution:
        """A hold without a solve: the frame's controllables (NaN when there is no frame)."""
        u_now = frame[self.setup.u_cols] if frame is not None else np.full(len(self.setup.u_cols), np.nan)
        return QPSolution.hold(u_now, SolveStatus.INVALID_INPUT, code, detail)

    def solve(self, tick: TickInput, identifying: bool = False, test_move: np.ndarray | None = None) -> QPSolution:
        """In mode IDENTIFY (``identifying``) the solution carries the sequence's next test move,
        or ``test_move`` when one is given (a recorded one, replayed)."""
        if tick.frame is None:
            return self.hold(None, ReasonCode.NO_FRAME if tick.prediction else ReasonCode.NO_PREDICTION, tick.reason)
        if tick.prediction is None:
            return self.hold(tick.frame, ReasonCode.NO_PREDICTION, tick.reason)
        problem = TickProblem.of(tick.prediction, tick.frame)
        if identifying or test_move is not None:
            return self.identification.solve(problem, test_move)
        return self.controller.solve(problem)
