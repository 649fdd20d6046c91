"""The digital twin as a node: takes setpoints, publishes the next frame (closed loop).

It behaves like a DCS in front of the plant: a command is applied from the next tick on and held;
when no command came for ``heartbeat_timeout_ticks`` ticks the DCS sheds to its base control.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from boiler_ctrl_msgs.msg import SetpointCommand

from boiler_ctrl.core import topics
from boiler_ctrl.core.history import NS_PER_S
from boiler_ctrl.nodes.common import TICK_QOS, run
from boiler_ctrl.nodes.convert import msg_to_command
from boiler_ctrl.nodes.source import FrameSource
from boiler_ctrl.twin.plant import BoilerTwin, TwinParams
from boiler_ctrl.twin.simulate import ticks_for_days


class PlantSimNode(FrameSource):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("plant_sim", **kwargs)
        self.heartbeat_timeout_ticks = self.params["heartbeat_timeout_ticks"]
        start_ns = TwinParams().start_ns + round(self.params["start_day"] * 86_400 * NS_PER_S)
        self.twin = BoilerTwin(
            self.catalog,
            ticks_for_days(self.catalog, self.params["days"]),
            self.params["seed"],
            TwinParams(start_ns=start_ns),
        )
        self.command: np.ndarray | None = None
        self.since_command = self.heartbeat_timeout_ticks
        self.applied_commands = 0
        self.create_subscription(SetpointCommand, topics.SETPOINT, self._on_command, TICK_QOS)

    def _on_command(self, msg: SetpointCommand) -> None:
        command = msg_to_command(self.catalog, msg)
        if command is not None:
            self.command, self.since_command = command, 0

    def next_frame(self) -> tuple[int, np.ndarray, np.ndarray | None] | None:
        if self.twin.tick >= self.twin.n_ticks:
            return None
        held = self.command if self.since_command < self.heartbeat_timeout_ticks else None
        if held is not None:
            self.applied_commands += 1
        self.since_command += 1
        stamp, frame = self.twin.step(held)
        return stamp, frame, None


def main(args: list[str] | None = None) -> int:
    return run(PlantSimNode, args)


if __name__ == "__main__":
    import sys

    sys.exit(main())
