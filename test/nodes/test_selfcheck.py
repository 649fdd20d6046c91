"""Two rclpy nodes exchange every custom message type (and the SetMode service) over loopback."""

from __future__ import annotations

import rclpy

from boiler_ctrl.core.paths import msg_defs_dirs
from boiler_ctrl.nodes.selfcheck import run_round_trip, sample_messages


def test_every_custom_message_round_trips():
    rclpy.init()
    try:
        assert run_round_trip(timeout_s=20.0) == []
    finally:
        rclpy.try_shutdown()
    defined = {path.stem for path in (msg_defs_dirs()[0] / "msg").glob("*.msg")}
    assert {type(m).__name__ for m in sample_messages().values()} == defined
