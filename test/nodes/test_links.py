"""The predictor signs its predictions and the optimizer its solutions; the optimizer solves only
what the predictor signed. The nodes' callbacks are called directly, so what each one sees is the
test's: frames of the twin, the predictor's own answers, and forgeries of them."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

from boiler_ctrl.core.link_auth import LinkSigner, LinkVerifier
from boiler_ctrl.core.setup import load_setup
from boiler_ctrl.nodes.convert import frame_to_msg
from boiler_ctrl.twin.simulate import simulate_history


class Chain:
    """A predictor and an optimizer of one key, fed the same frames; what each publishes and says."""

    def __init__(self, predictor: Any, optimizer: Any, setup: Any) -> None:
        self.predictor, self.optimizer, self.setup = predictor, optimizer, setup
        history = simulate_history(setup.catalog, 0.2, seed=8)
        self.stamps, self.values = history.stamps_ns, history.values
        self.predictions: list[Any] = []
        self.solutions: list[Any] = []
        self.said: list[str] = []
        predictor.pub.publish = self.predictions.append
        optimizer.pub.publish = self.solutions.append
        optimizer.diag_pub.publish = lambda d: self.said.append(d.status[0].message)

    def frame(self, i: int) -> Any:
        """Frame ``i`` to both; the prediction it gave (not yet passed on)."""
        from rclpy.time import Time

        msg = frame_to_msg(self.setup.catalog, int(self.stamps[i]), i, self.values[i])
        for node in (self.predictor, self.optimizer):  # plant time: the frame is fresh as it comes
            node.get_clock().set_ros_time_override(Time(nanoseconds=int(self.stamps[i]) + 10**9))
        self.optimizer.on_frame(msg)
        self.predictor.on_frame(msg)
        return self.predictions[-1]

    def first_valid(self) -> tuple[int, Any]:
        for i in range(len(self.stamps)):
            prediction = self.frame(i)
            if prediction.valid:
                return i, prediction
        raise AssertionError(f"no valid prediction from the twin's frames: {self.predictions[-1].reason}")


def _chain(model_file: Any, key: Ed25519PrivateKey | None) -> Iterator[Chain]:
    import rclpy
    from rclpy.parameter import Parameter

    from boiler_ctrl.nodes.optimizer import OptimizerNode
    from boiler_ctrl.nodes.predictor import PredictorNode

    setup = load_setup(model_file)
    rclpy.init()
    sim_time = [Parameter("use_sim_time", value=True)]
    predictor = PredictorNode(setup, key, parameter_overrides=sim_time)
    optimizer = OptimizerNode(setup, key, parameter_overrides=sim_time)
    try:
        yield Chain(predictor, optimizer, setup)
    finally:
        predictor.destroy_node()
        optimizer.destroy_node()
        rclpy.try_shutdown()


@pytest.fixture
def key() -> Ed25519PrivateKey:
    return Ed25519PrivateKey.generate()


@pytest.fixture
def chain(model_file: Any, key: Ed25519PrivateKey) -> Iterator[Chain]:
    yield from _chain(model_file, key)


def test_what_the_predictor_signed_is_solved_and_the_solution_is_signed(chain, key):
    _, prediction = chain.first_valid()
    verifier = LinkVerifier(key.public_key(), chain.optimizer.get_namespace())
    assert verifier.verify(prediction).ok
    chain.optimizer.on_prediction(prediction)
    assert len(chain.solutions) == 1 and chain.solutions[0].accepted
    assert verifier.verify(chain.solutions[0]).ok
    assert chain.optimizer.refusals.total == 0


def test_a_forged_prediction_is_never_solved_and_is_named(chain):
    """Unsigned, signed with another key, or the predictor's own with its offset changed (what
    would steer the QP): none is solved or kept waiting; each is said with who publishes there
    (each at once here: how a flood's are tallied is test_link_auth's)."""
    chain.optimizer.refusals.every_s = 0.0
    i, genuine = chain.first_valid()
    unsigned = chain.frame(i + 1)
    unsigned.signature = []
    other = chain.frame(i + 2)
    other.signature = LinkSigner(Ed25519PrivateKey.generate(), "/").signature(other)
    steered = chain.frame(i + 3)
    steered.offset[0] += 50.0
    for forged in (unsigned, other, steered):
        chain.optimizer.on_prediction(forged)
    assert chain.solutions == [] and chain.optimizer.waiting == {}
    refused = [m for m in chain.said if "not signed by the controller" in m]
    assert len(refused) == 3 and all("publishers of /controller/prediction" in m for m in refused)
    assert chain.optimizer.refusals.total == 3
    chain.optimizer.on_prediction(genuine)  # the predictor's own still is
    assert len(chain.solutions) == 1 and chain.solutions[0].accepted


@pytest.fixture
def unkeyed(model_file: Any) -> Iterator[Chain]:
    yield from _chain(model_file, None)


def test_without_a_key_links_are_unsigned_and_nothing_is_checked(unkeyed):
    _, prediction = unkeyed.first_valid()
    assert len(prediction.signature) == 0
    unkeyed.optimizer.on_prediction(prediction)
    assert len(unkeyed.solutions) == 1 and len(unkeyed.solutions[0].signature) == 0
    assert np.all(np.isfinite(unkeyed.solutions[0].values))
