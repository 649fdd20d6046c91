"""Messages to core records and back: the only place that knows both sides."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from boiler_ctrl_msgs.msg import PlantFrame, Prediction, SetpointCommand, Solution
from builtin_interfaces.msg import Time

from boiler_ctrl.core.catalog import Catalog
from boiler_ctrl.core.errors import DataError
from boiler_ctrl.core.gate import Decision, GateInput, Readback, solution_input
from boiler_ctrl.core.history import NS_PER_S
from boiler_ctrl.core.margins import recorded_context
from boiler_ctrl.core.names import name_list
from boiler_ctrl.core.predictor import AffinePrediction, spread_from
from boiler_ctrl.core.qp import QPSolution
from boiler_ctrl.core.reasons import code_of
from boiler_ctrl.core.setup import ControllerSetup
from boiler_ctrl.core.tick import Observation, ReceivedFrame, TickInput
from boiler_ctrl.core.validation import InputState, received_input_state


def time_msg(stamp_ns: int) -> Time:
    return Time(sec=int(stamp_ns // NS_PER_S), nanosec=int(stamp_ns % NS_PER_S))


def stamp_ns(stamp: Time) -> int:
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


@dataclass(frozen=True)
class FrameRecord:
    stamp_ns: int
    sequence: int
    values: np.ndarray  # catalog order
    quality: np.ndarray  # uint8, catalog order


def frame_to_msg(
    catalog: Catalog,
    stamp: int,
    sequence: int,
    values: np.ndarray,
    quality: np.ndarray | None = None,
    age_s: np.ndarray | None = None,
    names: tuple[str, ...] | None = None,
) -> PlantFrame:
    """A PlantFrame of every catalog signal (or of ``names``, e.g. the controllables' read-back)."""
    msg = PlantFrame()
    msg.header.stamp = time_msg(stamp)
    msg.header.frame_id = "plant"
    msg.sequence = int(sequence)
    msg.names = list(catalog.names if names is None else names)
    msg.values = [float(v) for v in values]
    msg.quality = bytes(
        np.zeros(len(values), dtype=np.uint8) if quality is None else np.asarray(quality, dtype=np.uint8)
    )
    if age_s is not None:
        msg.age_s = [float(v) for v in age_s]
    return msg


def msg_to_readback(catalog: Catalog, msg: PlantFrame) -> Readback:
    """The DCS's read-back of the controllables; a value not fresh in its scan is NaN. Raises DataError."""
    if tuple(msg.names) != catalog.controllables or len(msg.values) != len(msg.names):
        raise DataError("read-back names differ from the catalog's controllables")
    quality = np.frombuffer(bytes(msg.quality), dtype=np.uint8) if len(msg.quality) else None
    return Readback.of(stamp_ns(msg.header.stamp), np.asarray(msg.values, dtype=float), quality)


def msg_to_frame(catalog: Catalog, msg: PlantFrame) -> FrameRecord:
    """Raises DataError when the frame does not carry exactly the catalog's signals."""
    if len(msg.values) != len(msg.names) or len(msg.quality) not in (0, len(msg.names)):
        raise DataError(
            f"frame {msg.sequence}: {len(msg.names)} names, {len(msg.values)} values, {len(msg.quality)} qualities"
        )
    names = tuple(msg.names)
    values = np.asarray(msg.values, dtype=float)
    quality = (
        np.frombuffer(bytes(msg.quality), dtype=np.uint8) if len(msg.quality) else np.zeros(len(names), dtype=np.uint8)
    )
    if names != catalog.names:
        index = {n: i for i, n in enumerate(names)}
        missing = [n for n in catalog.names if n not in index]
        if missing or len(set(names)) != len(names):
            raise DataError(f"frame {msg.sequence}: missing signals {name_list(missing)}")
        order = np.array([index[n] for n in catalog.names])
        values, quality = values[order], quality[order]
    return FrameRecord(stamp_ns(msg.header.stamp), int(msg.sequence), values, quality.copy())


def msg_to_received(msg: PlantFrame, received_ns: int) -> ReceivedFrame:
    """A frame as it arrived (the sender's order; validation sorts it out)."""
    return ReceivedFrame(
        stamp_ns(msg.header.stamp),
        tuple(msg.names),
        np.asarray(msg.values, dtype=float),
        np.frombuffer(bytes(msg.quality), dtype=np.uint8),
        np.asarray(msg.age_s, dtype=float),
        received_ns,
    )


def observation_to_msg(catalog: Catalog, observation: Observation, model_sha256: str, now_ns: int) -> Prediction:
    """The predictor's answer to a frame: its prediction, or ``valid=False`` with the reason."""
    msg = Prediction()
    msg.header.stamp = time_msg(now_ns)
    msg.source_stamp = time_msg(observation.stamp_ns)
    msg.model_sha256 = model_sha256
    msg.input_state = int(observation.input_state)
    msg.reason_code = int(observation.code)
    prediction = observation.prediction
    if prediction is None:
        msg.valid = False
        msg.reason = observation.reason
        return msg
    msg.target_names = list(catalog.targets)
    msg.controllable_names = list(catalog.controllables)
    msg.predicted = [float(v) for v in prediction.predicted]
    msg.compensation = [float(v) for v in prediction.compensation]
    msg.error_spread = [float(v) for v in prediction.error_spread]
    if prediction.limits is not None:
        low, high, window_sum, window_count = prediction.limits.arrays()
        msg.margin_low, msg.margin_high = [float(v) for v in low], [float(v) for v in high]
        msg.window_sum, msg.window_count = [float(v) for v in window_sum], [float(v) for v in window_count]
    msg.gain = [float(v) for v in prediction.gain.ravel()]
    msg.offset = [float(v) for v in prediction.offset]
    msg.valid = True
    return msg


def msg_to_tick_input(setup: ControllerSetup, msg: Prediction, frame: np.ndarray | None) -> TickInput:
    """A prediction and the values of the frame it answers (None: not received), as the
    optimizer's stage takes them. Raises DataError for a prediction of another catalog."""
    catalog, u_cols = setup.catalog, setup.u_cols
    source, (state, problem) = stamp_ns(msg.source_stamp), received_input_state(msg.input_state)
    if problem:
        raise DataError(f"prediction {problem}")
    if not msg.valid:
        return TickInput(source, frame, None, state, code_of(getattr(msg, "reason_code", 0)), msg.reason)
    n_y, n_u = len(catalog.targets), len(catalog.controllables)
    if tuple(msg.target_names) != catalog.targets or tuple(msg.controllable_names) != catalog.controllables:
        raise DataError("prediction names differ from the catalog")
    gain = np.asarray(msg.gain, dtype=float)
    if gain.size != n_y * n_u or len(msg.offset) != n_y:
        raise DataError(f"prediction gain has {gain.size} values, expected {n_y * n_u}")
    u_now = frame[u_cols] if frame is not None else np.full(n_u, np.nan)
    spread = spread_from(getattr(msg, "error_spread", None), n_y)
    prediction = AffinePrediction(
        source_stamp_ns=source,
        gain=gain.reshape(n_y, n_u),
        offset=np.asarray(msg.offset, dtype=float),
        compensation=np.asarray(msg.compensation, dtype=float),
        error_spread=spread,
        u_now=u_now,
        limits=recorded_context(
            setup.config, spread, msg.margin_low, msg.margin_high, msg.window_sum, msg.window_count
        ),
    )
    return TickInput(source, frame, prediction, state)


def solution_to_msg(
    catalog: Catalog, solution: QPSolution, source_ns: int, now_ns: int, input_state: InputState
) -> Solution:
    msg = Solution()
    msg.header.stamp = time_msg(now_ns)
    msg.source_stamp = time_msg(source_ns)
    msg.names = list(catalog.controllables)
    msg.values = [float(v) for v in solution.values]
    msg.objective = float(solution.objective)
    msg.status = solution.status.value
    msg.status_code = 0 if solution.accepted else 1
    msg.iterations = int(solution.iterations)
    msg.solve_time_s = float(solution.solve_time_s)
    msg.accepted = bool(solution.accepted)
    msg.reason = solution.reason
    msg.reason_code = int(solution.code)
    msg.input_state = int(input_state)
    msg.test_move = [] if solution.test_move is None else [float(v) for v in solution.test_move]
    return msg


def msg_to_gate_input(
    catalog: Catalog, msg: Solution, latest_frame_ns: int, u_now: np.ndarray | None, readback: Readback | None
) -> GateInput:
    """A solution as the gate decides it (``core.gate.solution_input``)."""
    return solution_input(catalog.controllables, msg, stamp_ns(msg.source_stamp), latest_frame_ns, u_now, readback)


def decision_to_msg(catalog: Catalog, decision: Decision, source_ns: int, now_ns: int) -> SetpointCommand:
    msg = SetpointCommand()
    msg.header.stamp = time_msg(now_ns)
    msg.source_stamp = time_msg(source_ns)
    if decision.publish and decision.values is not None:
        msg.names = list(catalog.controllables)
        msg.values = [float(v) for v in decision.values]
    msg.mode = int(decision.mode)
    msg.reason = decision.reason
    msg.reason_code = int(decision.code)
    msg.heartbeat = int(decision.heartbeat)
    return msg


def msg_to_command(catalog: Catalog, msg: SetpointCommand) -> np.ndarray | None:
    """A command's values in catalog order; None when its names are not the controllables."""
    if tuple(msg.names) != catalog.controllables or len(msg.values) != len(msg.names):
        return None
    return np.asarray(msg.values, dtype=float)
