"""Messages to core records and back: the only place that knows both sides."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from boiler_ctrl_msgs.msg import PlantFrame, Prediction, SetpointCommand, Solution
from builtin_interfaces.msg import Time

from boiler_ctrl.core.catalog import Catalog
from boiler_ctrl.core.errors import DataError
from boiler_ctrl.core.gate import Decision, Readback
from boiler_ctrl.core.history import NS_PER_S
from boiler_ctrl.core.names import name_list
from boiler_ctrl.core.predictor import AffinePrediction, spread_from
from boiler_ctrl.core.qp import QPSolution

QUALITY_GOOD = PlantFrame.QUALITY_GOOD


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
    values = np.asarray(msg.values, dtype=float)
    quality = np.frombuffer(bytes(msg.quality), dtype=np.uint8) if len(msg.quality) else np.zeros(len(values))
    return Readback(stamp_ns(msg.header.stamp), np.where(quality == QUALITY_GOOD, values, np.nan))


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


def prediction_to_msg(catalog: Catalog, prediction: AffinePrediction, model_sha256: str, now_ns: int) -> Prediction:
    msg = Prediction()
    msg.header.stamp = time_msg(now_ns)
    msg.source_stamp = time_msg(prediction.source_stamp_ns)
    msg.target_names = list(catalog.targets)
    msg.controllable_names = list(catalog.controllables)
    msg.predicted = [float(v) for v in prediction.predicted]
    msg.compensation = [float(v) for v in prediction.compensation]
    msg.error_spread = [float(v) for v in prediction.error_spread]
    msg.gain = [float(v) for v in prediction.gain.ravel()]
    msg.offset = [float(v) for v in prediction.offset]
    msg.model_sha256 = model_sha256
    msg.valid = True
    return msg


def msg_to_prediction(catalog: Catalog, msg: Prediction, u_now: np.ndarray) -> AffinePrediction:
    n_y, n_u = len(catalog.targets), len(catalog.controllables)
    if tuple(msg.target_names) != catalog.targets or tuple(msg.controllable_names) != catalog.controllables:
        raise DataError("prediction names differ from the catalog")
    gain = np.asarray(msg.gain, dtype=float)
    if gain.size != n_y * n_u or len(msg.offset) != n_y:
        raise DataError(f"prediction gain has {gain.size} values, expected {n_y * n_u}")
    return AffinePrediction(
        source_stamp_ns=stamp_ns(msg.source_stamp),
        gain=gain.reshape(n_y, n_u),
        offset=np.asarray(msg.offset, dtype=float),
        compensation=np.asarray(msg.compensation, dtype=float),
        error_spread=spread_from(getattr(msg, "error_spread", None), n_y),
        u_now=u_now,
    )


def solution_to_msg(catalog: Catalog, solution: QPSolution, source_ns: int, now_ns: int) -> Solution:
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
    return msg


def decision_to_msg(catalog: Catalog, decision: Decision, source_ns: int, now_ns: int) -> SetpointCommand:
    msg = SetpointCommand()
    msg.header.stamp = time_msg(now_ns)
    msg.source_stamp = time_msg(source_ns)
    if decision.publish and decision.values is not None:
        msg.names = list(catalog.controllables)
        msg.values = [float(v) for v in decision.values]
    msg.mode = int(decision.mode)
    msg.reason = decision.reason
    msg.heartbeat = int(decision.heartbeat)
    return msg
