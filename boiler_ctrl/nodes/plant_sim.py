"""The digital twin as a node: takes setpoints, publishes the next frame (closed loop).

It behaves like a DCS in front of the plant: a command is applied from the next tick on and held;
when no command came for ``heartbeat_timeout_ticks`` ticks the DCS sheds to its base control. With
a verify key (the launcher always gives one) it takes only commands signed by the controller, each
once and in order (``core.command_auth``), as a DCS that checks the whole command does; and,
signed or not, only a command inside the controllables' bounds and one move limit of where the
plant is (the last frame it published): a forged frame can make the controller sign a command
computed from a plant that is not there (no bridge sits between). A refused one is logged and
counted, and the plant keeps what it had.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from boiler_ctrl_msgs.msg import SetpointCommand
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PublicKey

from boiler_ctrl.core import topics
from boiler_ctrl.core.command_auth import CommandVerifier
from boiler_ctrl.core.command_check import beyond_the_plant
from boiler_ctrl.core.history import NS_PER_S
from boiler_ctrl.io.command_keys import load_verify_key
from boiler_ctrl.nodes.common import TICK_QOS, run
from boiler_ctrl.nodes.convert import msg_to_command, stamp_ns
from boiler_ctrl.nodes.source import FrameSource
from boiler_ctrl.twin.plant import BoilerTwin, TwinParams
from boiler_ctrl.twin.simulate import ticks_for_days


class PlantSimNode(FrameSource):
    def __init__(self, verify_key: Ed25519PublicKey | None = None, **kwargs: Any) -> None:
        super().__init__("plant_sim", **kwargs)
        path = self.params["command_verify_key"]
        key = verify_key or (load_verify_key(path) if path else None)
        self.verifier = CommandVerifier(key, self.get_namespace()) if key is not None else None
        if self.verifier is None:
            self.get_logger().warning("no command verify key: commands are taken unverified")
        self.refused = 0
        self.verify_s: list[float] = []  # wall seconds to verify each command
        self.heartbeat_timeout_ticks = self.params["heartbeat_timeout_ticks"]
        start_ns = TwinParams().start_ns + round(self.params["start_day"] * 86_400 * NS_PER_S)
        self.twin = BoilerTwin(
            self.catalog,
            ticks_for_days(self.catalog, self.params["days"]),
            self.params["seed"],
            TwinParams(start_ns=start_ns),
        )
        self.command: np.ndarray | None = None
        self.u_cols = self.catalog.columns(self.catalog.controllables)
        self.u_plant: np.ndarray | None = None  # the controllables of the last frame published
        self.since_command = self.heartbeat_timeout_ticks
        self.applied_commands = 0
        self.create_subscription(SetpointCommand, topics.SETPOINT, self._on_command, TICK_QOS)

    def _on_command(self, msg: SetpointCommand) -> None:
        command = msg_to_command(self.catalog, msg)
        if command is None:
            return
        if self.verifier is not None:
            started = time.perf_counter()
            verdict = self.verifier.verify(
                tuple(msg.names),
                tuple(msg.values),
                stamp_ns(msg.source_stamp),
                int(msg.heartbeat),
                int(msg.mode),
                int(msg.sequence),
                bytes(msg.signature),
            )
            self.verify_s.append(time.perf_counter() - started)
            if not verdict.ok:
                self.refused += 1
                self.get_logger().error(f"command {msg.heartbeat} not taken: {verdict.code.text} ({verdict.detail})")
                return
        problem = beyond_the_plant(self.catalog, command, self.u_plant)
        if problem:
            self.refused += 1
            self.get_logger().error(f"command {msg.heartbeat} not taken: {problem}")
            return
        self.command, self.since_command = command, 0

    def next_frame(self) -> tuple[int, np.ndarray, np.ndarray | None] | None:
        if self.twin.tick >= self.twin.n_ticks:
            return None
        held = self.command if self.since_command < self.heartbeat_timeout_ticks else None
        if held is not None:
            self.applied_commands += 1
        self.since_command += 1
        stamp, frame = self.twin.step(held)
        self.u_plant = frame[self.u_cols].copy()
        return stamp, frame, None


def main(args: list[str] | None = None) -> int:
    return run(PlantSimNode, args)


if __name__ == "__main__":
    import sys

    sys.exit(main())
