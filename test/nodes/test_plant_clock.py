"""A node under sim time takes the plant clock through its guard (``nodes.common.PlantClockSource``):
the predictor's callbacks are called directly, with /clock messages and frames of the twin in the
order a source sends them (the clock edge, then its frame)."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
from rosgraph_msgs.msg import Clock as ClockMsg

from boiler_ctrl.core.reasons import ReasonCode
from boiler_ctrl.core.setup import load_setup
from boiler_ctrl.nodes.convert import frame_to_msg, time_msg
from boiler_ctrl.twin.simulate import simulate_history

DAY_NS = 86400 * 10**9


class Fed:
    def __init__(self, predictor: Any, setup: Any) -> None:
        self.predictor, self.setup = predictor, setup
        history = simulate_history(setup.catalog, 0.2, seed=8)
        self.stamps, self.values = history.stamps_ns, history.values
        self.predictions: list[Any] = []
        self.said: list[Any] = []
        predictor.pub.publish = self.predictions.append
        predictor.diag_pub.publish = lambda d: self.said.append(d.status[0])

    def clock(self, stamp_ns: int) -> None:
        self.predictor.plant_clock.clock_callback(ClockMsg(clock=time_msg(stamp_ns)))

    def frame(self, i: int, shift_ns: int = 0) -> Any:
        """Frame ``i`` (its stamp moved by ``shift_ns``); the prediction it gave."""
        stamp = int(self.stamps[i]) + shift_ns
        self.predictor.on_frame(frame_to_msg(self.setup.catalog, stamp, i, self.values[i]))
        return self.predictions[-1]

    def now_ns(self) -> int:
        return int(self.predictor.get_clock().now().nanoseconds)


@pytest.fixture
def fed(model_file: Any) -> Iterator[Fed]:
    import rclpy
    from rclpy.parameter import Parameter

    from boiler_ctrl.nodes.predictor import PredictorNode

    setup = load_setup(model_file)
    rclpy.init()
    predictor = PredictorNode(setup, None, parameter_overrides=[Parameter("use_sim_time", value=True)])
    try:
        yield Fed(predictor, setup)
    finally:
        predictor.destroy_node()
        rclpy.try_shutdown()


def _code(status: Any) -> ReasonCode | None:
    code = {kv.key: kv.value for kv in status.values}.get("reason_code")
    return ReasonCode(int(code)) if code else None


def _time_faults(prediction: Any) -> bool:
    return " old (" in prediction.reason or " ahead of this node's clock" in prediction.reason


def test_a_forged_edge_moves_no_clock_and_is_named(fed):
    for i in range(4):
        fed.clock(int(fed.stamps[i]))
        assert not _time_faults(fed.frame(i))
    fed.clock(int(fed.stamps[3]) + 10 * DAY_NS)  # someone else's, right after the genuine edge
    assert fed.now_ns() == int(fed.stamps[3])
    fed.clock(int(fed.stamps[4]))  # the genuine one: the forged edge is known not to be the plant's
    assert not _time_faults(fed.frame(4)) and fed.now_ns() == int(fed.stamps[4])
    (word,) = [s for s in fed.said if _code(s) is ReasonCode.CLOCK_REFUSED]
    assert "1 edge not the plant's, the last +864000 s" in word.message and "publishers of /clock" in word.message


def test_a_gap_in_the_plant_time_is_taken_with_its_frame(fed):
    for i in range(4):
        fed.clock(int(fed.stamps[i]))
        fed.frame(i)
    later = int(fed.stamps[4]) + 3 * DAY_NS  # a replay over three days missing from its history
    fed.clock(later)
    assert fed.now_ns() == int(fed.stamps[3])  # not yet: nothing confirms it
    prediction = fed.frame(4, shift_ns=3 * DAY_NS)
    assert fed.now_ns() == later and not _time_faults(prediction), prediction.reason
    assert not [s for s in fed.said if _code(s) is ReasonCode.CLOCK_REFUSED]  # the plant's own jump: no alarm
