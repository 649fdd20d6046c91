"""The setpoint node decides a solution against the frame it answers, in whatever order the two
topics deliver them, and no message makes it command what the frame does not allow, wait without
end or raise. Its callbacks are called directly, so the order is the test's, not the network's."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

from boiler_ctrl.core.history import NS_PER_S
from boiler_ctrl.core.link_auth import LinkSigner
from boiler_ctrl.core.qp import QPSolution, SolveStatus
from boiler_ctrl.core.reasons import ReasonCode
from boiler_ctrl.core.setup import ControllerSetup, load_setup
from boiler_ctrl.core.validation import InputState
from boiler_ctrl.nodes.convert import frame_to_msg, solution_to_msg
from boiler_ctrl.twin.simulate import simulate_history


class Harness:
    """A setpoint node in mode ON, frames of the twin under base control, and what it decides."""

    def __init__(self, node: Any, setup: ControllerSetup, key: Ed25519PrivateKey) -> None:
        self.node, self.setup = node, setup
        self.signer = LinkSigner(key, node.get_namespace())  # the optimizer's half
        catalog = setup.catalog
        self.tick_ns = round(catalog.tick_s * NS_PER_S)
        history = simulate_history(catalog, 0.2, seed=5)
        self.stamps, self.values = history.stamps_ns, history.values
        self.u_cols = np.asarray(setup.u_cols)
        self.limit = catalog.max_move_per_tick
        self.throttle = catalog.controllables.index("air_throttle_01_pct")
        self.demand = catalog.index["coal_demand_tph"]
        self.feeders = catalog.columns(catalog.group("coal_feeders").members)
        self.decisions: list[Any] = []
        node.decision_pub.publish = self.decisions.append  # what the node decides, as it leaves it
        self.said: list[Any] = []
        node.diag_pub.publish = self.said.append

    def frame(self, i: int, u: np.ndarray | None = None) -> None:
        """Frame ``i`` (with controllables ``u``); its master demand is what the feeders add up to,
        so that holding them is a command the sums allow."""
        values = self.values[i].copy()
        if u is not None:
            values[self.u_cols] = u
        values[self.demand] = values[self.feeders].sum()
        self.node.on_frame(frame_to_msg(self.setup.catalog, int(self.stamps[i]), i, values))

    def u(self, i: int) -> np.ndarray:
        return np.array(self.values[i][self.u_cols], dtype=float)

    def solution_msg(self, stamp_ns: int, values: np.ndarray, input_state: int = InputState.GOOD) -> Any:
        """The optimizer's answer for the scan at ``stamp_ns``, signed as it signs it."""
        solution = QPSolution(values, True, SolveStatus.SOLVED, "solved", 0.0, 10, 0.001, ReasonCode.OPTIMUM, "optimum")
        msg = solution_to_msg(self.setup.catalog, solution, stamp_ns, 0, InputState.GOOD)
        msg.input_state = input_state
        msg.signature = self.signer.signature(msg)
        return msg

    def solution(self, i: int, values: np.ndarray, input_state: int = InputState.GOOD) -> None:
        self.node.on_solution(self.solution_msg(int(self.stamps[i]), values, input_state))

    def codes(self) -> list[ReasonCode]:
        return [ReasonCode(d.reason_code) for d in self.decisions]


@pytest.fixture
def harness(model_file: Any) -> Iterator[Harness]:
    import rclpy
    from rclpy.parameter import Parameter

    from boiler_ctrl.nodes.setpoint import SetpointNode

    setup = load_setup(model_file)
    rclpy.init()
    key = Ed25519PrivateKey.generate()
    # a namespace no other test's graph uses: the node's DDS participant can outlive the test by a
    # lease (its removal is a message that may be lost), and a later graph's launcher looking for
    # an occupied namespace would find this setpoint there
    node = SetpointNode(
        setup, key, namespace="/setpoint_order_test", parameter_overrides=[Parameter("mode", value="ON")]
    )
    node.trigger_configure()
    node.trigger_activate()
    try:
        yield Harness(node, setup, key)
    finally:
        node.trigger_deactivate()
        node.trigger_cleanup()
        node.destroy_node()
        rclpy.try_shutdown()


def test_a_solution_that_overtakes_its_frame_is_decided_from_that_frame(harness):
    h = harness
    h.frame(0)
    h.solution(0, h.u(0))
    assert h.codes() == [ReasonCode.COMMANDED]
    # the plant moved a damper by 0.9 of its move limit on its own, and the optimizer moves it
    # another 0.9 from there: 1.8 from the frame before, 0.9 from the frame it answers
    u1 = h.u(0)
    u1[h.throttle] += 0.9 * h.limit[h.throttle]
    u2 = u1.copy()
    u2[h.throttle] += 0.9 * h.limit[h.throttle]
    h.solution(1, u2)  # before its frame
    assert len(h.decisions) == 1  # it waits for the frame it answers
    h.frame(1, u1)
    assert h.codes() == [ReasonCode.COMMANDED, ReasonCode.COMMANDED]
    assert h.decisions[-1].values[h.throttle] == pytest.approx(u2[h.throttle])


def test_a_solution_whose_frame_never_comes_is_refused_when_it_is_deactivated(harness):
    h = harness
    h.frame(0)
    h.solution(1, h.u(0))
    assert h.decisions == [] and not h.node.settled()
    h.node.trigger_deactivate()  # nothing waiting is lost without a word
    assert h.codes() == [ReasonCode.NO_FRAME_SEEN]
    assert not h.decisions[0].values and "has not arrived" in h.decisions[0].reason
    h.node.trigger_activate()


def test_another_solution_does_not_push_a_waiting_one_out(harness):
    """A second solution for the same scan, or for an older one, is decided on its own; the one
    that waits still gets its frame."""
    h = harness
    h.frame(0)
    h.solution(1, h.u(1))
    h.solution(1, h.u(1))  # the same scan again (a copy, or a forgery): at once, not in its place
    h.solution(0, h.u(0))  # an older scan: decided at once on the frame it answers
    assert h.codes() == [ReasonCode.NO_FRAME_SEEN, ReasonCode.COMMANDED]
    h.frame(1)
    assert h.codes()[-1] is ReasonCode.COMMANDED and len(h.decisions) == 3
    assert h.node.settled() and h.node.ticks == 2  # the copy decided, no tick served by it


def test_a_stamp_far_ahead_is_refused_at_once_and_settles_nothing(harness):
    h = harness
    h.frame(0)
    h.solution(0, h.u(0))
    h.node.on_solution(h.solution_msg(int(h.stamps[0]) + 10**6 * h.tick_ns, h.u(0)))  # years ahead
    assert h.codes() == [ReasonCode.COMMANDED, ReasonCode.NO_FRAME_SEEN]  # no wait for it
    h.frame(1)
    assert not h.node.settled()  # frame 1 has no decision, whatever the stamp far ahead says
    h.solution(1, h.u(1))
    assert h.node.settled()
    assert h.node.ticks == 2  # frames decided: the stamp far ahead served no tick (nor ends a --ticks run)


def test_an_input_state_that_is_none_is_a_fallback_not_an_exception(harness):
    h = harness
    h.frame(0)
    h.solution(0, h.u(0), input_state=99)
    assert h.codes() == [ReasonCode.FALLBACK] and "input state 99" in h.decisions[0].reason
    h.frame(1)
    h.solution(1, h.u(1))
    assert h.codes()[-1] is ReasonCode.COMMANDED


def test_a_solution_that_breaks_a_sum_of_its_frame_is_never_commanded(harness):
    """Inside bounds and move limits, but the feeders no longer add up to the master's demand:
    without a bridge the setpoint node is the last hop, and checks the sums as the bridge would."""
    h = harness
    h.frame(0)
    u = h.u(0)
    u[0] += 0.5 * h.limit[0]  # feeder 1 alone: the total moves off the demand
    h.solution(0, u)
    assert h.codes() == [ReasonCode.FINAL_CHECK_FAILED]
    assert "sum of coal_feeders" in h.decisions[0].reason


def test_a_solution_not_signed_by_the_controller_is_never_decided_and_is_named(harness):
    """A forger's solution for the next scan, first to arrive and inside bounds, moves and sums:
    unsigned, signed with another key, or the optimizer's own with a value changed. None of them
    decides (nor waits, nor takes the scan's one command); each is said; the optimizer's answer,
    coming after them, is commanded (each said at once here: a flood's are tallied, test_link_auth)."""
    h = harness
    h.node.refusals.every_s = 0.0
    h.frame(0)
    h.solution(0, h.u(0))
    forged_u = h.u(0)
    forged_u[h.throttle] += 0.9 * h.limit[h.throttle]
    stamp = int(h.stamps[1])
    unsigned = h.solution_msg(stamp, forged_u)
    unsigned.signature = []
    other_key = h.solution_msg(stamp, forged_u)
    other_key.signature = LinkSigner(Ed25519PrivateKey.generate(), h.node.get_namespace()).signature(other_key)
    altered = h.solution_msg(stamp, h.u(1))
    altered.values[h.throttle] = float(forged_u[h.throttle])
    for forged in (unsigned, other_key, altered):
        h.node.on_solution(forged)
    h.frame(1)
    assert h.codes() == [ReasonCode.COMMANDED]  # nothing decided for the three
    told = [s.status[0].message for s in h.said if "not signed by the controller" in s.status[0].message]
    topic = f"{h.node.get_namespace()}/controller/solution"
    assert len(told) == 3 and all(f"publishers of {topic}" in t for t in told)
    assert "is not signed (" in told[0] and "is not signed by key" in told[1] and "is not signed by key" in told[2]
    assert h.node.refusals.total == 3
    h.solution(1, h.u(1))
    assert h.codes() == [ReasonCode.COMMANDED, ReasonCode.COMMANDED]
    assert list(h.decisions[-1].values) == pytest.approx(list(h.u(1)))


def test_a_test_move_in_mode_on_is_refused_and_the_mode_said_again(harness):
    """The optimizer believed IDENTIFY (a forged or replayed mode message): its solution is
    refused, and the node says its mode again so that the optimizer follows the real one."""
    h = harness
    said: list[Any] = []
    h.node.mode_pub.publish = said.append
    h.frame(0)
    msg = h.solution_msg(int(h.stamps[0]), h.u(0))
    msg.test_move = [0.0] * len(msg.values)
    msg.signature = h.signer.signature(msg)  # the optimizer's own: it was misled, not forged
    h.node.on_solution(msg)
    assert h.codes() == [ReasonCode.TEST_MOVE_OUT_OF_MODE]
    assert said and said[-1].name == "ON" and ReasonCode(said[-1].reason_code) is ReasonCode.TEST_MOVE_OUT_OF_MODE
    h.frame(1)
    h.solution(1, h.u(1))
    assert h.codes()[-1] is ReasonCode.COMMANDED


def test_a_frame_stamped_far_ahead_is_not_the_plant_s_present(harness):
    """Taken as the newest frame (or read-back) it would make every genuine solution late, for good."""
    h = harness
    h.frame(0)
    h.solution(0, h.u(0))
    far = int(h.stamps[0]) + 10**6 * h.tick_ns
    h.node.on_frame(frame_to_msg(h.setup.catalog, far, 999, h.values[1]))
    h.node.on_readback(frame_to_msg(h.setup.catalog, far, 999, h.values[1]))
    h.frame(1)
    h.solution(1, h.u(1))
    assert h.codes() == [ReasonCode.COMMANDED, ReasonCode.COMMANDED]
    assert any("ahead of this node's clock" in s.status[0].message for s in h.said)


def test_another_writer_of_solutions_or_frames_holds_and_is_named(harness):
    """Frames are not signed, a forged solution that is refused is still a forger on the topic,
    and the optimizer follows the mode topic: anyone else writing on any of them is seen, named,
    and holds the gate while there; it resumes when they are gone."""
    import time

    from boiler_ctrl_msgs.msg import ModeState, PlantFrame, Solution
    from rclpy.node import Node

    from boiler_ctrl.core import topics

    h = harness
    for message, topic in ((Solution, topics.SOLUTION), (PlantFrame, topics.PLANT_FRAME), (ModeState, topics.MODE)):
        own = h.node.count_publishers(topic)  # the node may write there itself (the mode topic)
        stranger = Node("stranger", namespace=h.node.get_namespace(), context=h.node.context)
        publisher = stranger.create_publisher(message, topic, 10)
        deadline = time.monotonic() + 30
        while h.node.count_publishers(topic) <= own and time.monotonic() < deadline:
            time.sleep(0.05)
        i = len(h.decisions)
        h.frame(i)
        h.solution(i, h.u(i))
        held = h.decisions[-1]
        assert ReasonCode(held.reason_code) is ReasonCode.FOREIGN_PUBLISHER and not held.values
        assert f"{h.node.get_namespace()}/stranger publishes there" in held.reason and topic in held.reason
        stranger.destroy_publisher(publisher)
        stranger.destroy_node()
        while h.node.count_publishers(topic) > own and time.monotonic() < deadline:
            time.sleep(0.05)
        h.frame(i + 1)
        h.solution(i + 1, h.u(i + 1))
        assert h.codes()[-1] is ReasonCode.COMMANDED
