"""The setpoint node decides a solution against the frame it answers, in whatever order the two
topics deliver them. Its callbacks are called directly, so the order is the test's, not the network's."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

from boiler_ctrl.core.history import NS_PER_S
from boiler_ctrl.core.qp import QPSolution, SolveStatus
from boiler_ctrl.core.reasons import ReasonCode
from boiler_ctrl.core.setup import ControllerSetup, load_setup
from boiler_ctrl.core.validation import InputState
from boiler_ctrl.nodes.convert import frame_to_msg, solution_to_msg

START_NS = 1_767_225_600 * NS_PER_S


@pytest.fixture
def setpoint(model_file: Any) -> Iterator[tuple[Any, ControllerSetup, list[Any]]]:
    import rclpy
    from rclpy.parameter import Parameter

    from boiler_ctrl.nodes.setpoint import SetpointNode

    setup = load_setup(model_file)
    rclpy.init()
    node = SetpointNode(setup, Ed25519PrivateKey.generate(), parameter_overrides=[Parameter("mode", value="ON")])
    node.trigger_configure()
    node.trigger_activate()
    decisions: list[Any] = []
    node.decision_pub.publish = decisions.append  # what the node decides, as it leaves the node
    try:
        yield node, setup, decisions
    finally:
        node.trigger_deactivate()
        node.trigger_cleanup()
        node.destroy_node()
        rclpy.try_shutdown()


def _frame(setup: ControllerSetup, stamp: int, u: np.ndarray) -> Any:
    catalog = setup.catalog
    values = np.array((catalog.valid_min + catalog.valid_max) / 2, dtype=float)
    values[list(setup.u_cols)] = u
    return frame_to_msg(catalog, stamp, stamp // NS_PER_S, values)


def _solution(setup: ControllerSetup, stamp: int, values: np.ndarray) -> Any:
    solution = QPSolution(values, True, SolveStatus.SOLVED, "solved", 0.0, 10, 0.001, ReasonCode.OPTIMUM, "optimum")
    return solution_to_msg(setup.catalog, solution, stamp, stamp, InputState.GOOD)


def test_a_solution_that_overtakes_its_frame_is_decided_from_that_frame(setpoint):
    node, setup, decisions = setpoint
    catalog, tick_ns = setup.catalog, round(setup.catalog.tick_s * NS_PER_S)
    u0 = (catalog.controllable_lower + catalog.controllable_upper) / 2
    node.on_frame(_frame(setup, START_NS, u0))
    node.on_solution(_solution(setup, START_NS, u0))
    assert [d.reason_code for d in decisions] == [ReasonCode.COMMANDED]
    # the plant moved feeder 1 by 0.9 of a move limit on its own, and the optimizer moves it
    # another 0.9 from there: 1.8 from the frame before, 0.9 from the frame it answers
    u1 = u0.copy()
    u1[0] += 0.9 * catalog.max_move_per_tick[0]
    u2 = u1.copy()
    u2[0] += 0.9 * catalog.max_move_per_tick[0]
    node.on_solution(_solution(setup, START_NS + tick_ns, u2))  # before its frame
    assert len(decisions) == 1  # it waits for the frame it answers
    node.on_frame(_frame(setup, START_NS + tick_ns, u1))
    assert [d.reason_code for d in decisions] == [ReasonCode.COMMANDED, ReasonCode.COMMANDED]
    assert decisions[-1].values[0] == pytest.approx(u2[0])


def test_a_solution_whose_frame_never_comes_is_refused_when_the_next_one_arrives(setpoint):
    node, setup, decisions = setpoint
    catalog, tick_ns = setup.catalog, round(setup.catalog.tick_s * NS_PER_S)
    u0 = (catalog.controllable_lower + catalog.controllable_upper) / 2
    node.on_frame(_frame(setup, START_NS, u0))
    node.on_solution(_solution(setup, START_NS + tick_ns, u0))
    node.on_solution(_solution(setup, START_NS + 2 * tick_ns, u0))
    assert [d.reason_code for d in decisions] == [ReasonCode.NO_FRAME_SEEN]
    assert not decisions[0].values and "has not arrived" in decisions[0].reason
    node.on_frame(_frame(setup, START_NS + 2 * tick_ns, u0))
    assert [d.reason_code for d in decisions] == [ReasonCode.NO_FRAME_SEEN, ReasonCode.COMMANDED]
    assert node.settled()
