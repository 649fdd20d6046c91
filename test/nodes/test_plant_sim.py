"""The twin as a DCS in front of the plant: a signed command is taken only inside bounds and one
move limit of where the plant is. A forged frame can make the controller compute, and sign, a
command for a plant that is not there; without a bridge the twin is the last hop. Its callbacks
are called directly: the commands are the test's."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from boiler_ctrl_msgs.msg import SetpointCommand
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

from boiler_ctrl.core.command_auth import CommandFields, CommandSigner
from boiler_ctrl.nodes.convert import time_msg


@pytest.fixture
def twin(model_file: Any) -> Iterator[tuple[Any, CommandSigner]]:
    import rclpy
    from rclpy.parameter import Parameter

    from boiler_ctrl.nodes.plant_sim import PlantSimNode

    key = Ed25519PrivateKey.generate()
    rclpy.init()
    node = PlantSimNode(key.public_key(), parameter_overrides=[Parameter("model", value=str(model_file))])
    try:
        yield node, CommandSigner(key)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def _command(node: Any, signer: CommandSigner, values: np.ndarray, stamp_ns: int) -> SetpointCommand:
    msg = SetpointCommand(names=list(node.catalog.controllables), values=[float(v) for v in values], mode=2)
    msg.source_stamp = time_msg(stamp_ns)
    msg.heartbeat = 1
    msg.sequence = signer.next_sequence(0)
    fields = CommandFields(
        node.get_namespace(), tuple(msg.names), tuple(msg.values), stamp_ns, msg.heartbeat, 2, msg.sequence
    )
    msg.signature = signer.sign(fields)
    return msg


def test_a_signed_command_far_from_the_plant_is_not_taken(twin):
    node, signer = twin
    stamp, frame, _ = node.next_frame()
    u = np.array(frame[node.u_cols], dtype=float)
    limits = node.catalog.max_move_per_tick
    feeder = node.catalog.controllables.index("coal_feed_01_tph")
    far = u.copy()
    far[feeder] += 7.0 * limits[feeder]  # computed from a forged frame of feeder 1 seven limits higher
    node._on_command(_command(node, signer, far, stamp))
    assert node.command is None and node.refused == 1
    near = u.copy()
    near[feeder] += 0.9 * limits[feeder]
    node._on_command(_command(node, signer, near, stamp))
    assert node.command is not None and node.command[feeder] == pytest.approx(near[feeder])
    outside = u.copy()
    outside[feeder] = node.catalog.controllable_upper[feeder] + 1.0
    node._on_command(_command(node, signer, outside, stamp))
    assert node.refused == 2 and node.command[feeder] == pytest.approx(near[feeder])  # it keeps what it had
