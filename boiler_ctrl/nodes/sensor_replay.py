"""Sensor replay: a rosbag2 bag or historian CSV to PlantFrame messages (open loop)."""

from __future__ import annotations

from typing import Any

import numpy as np

from boiler_ctrl.core.errors import BoilerCtrlError
from boiler_ctrl.core.history import PlantHistory
from boiler_ctrl.core.tagmap import load_historian_columns
from boiler_ctrl.io.source import load_history
from boiler_ctrl.nodes.common import run
from boiler_ctrl.nodes.parameters import csv_format_of
from boiler_ctrl.nodes.source import FrameSource


class SensorReplayNode(FrameSource):
    def __init__(self, history: PlantHistory | None = None, **kwargs: Any) -> None:
        """``history``: the history to replay when the launcher has it loaded already (in
        process); otherwise it is read from the ``bag`` or ``csv`` parameter."""
        super().__init__("sensor_replay", **kwargs)
        bag, csv = self.params["bag"], self.params["csv"]
        if bool(bag) == bool(csv):
            raise BoilerCtrlError("sensor_replay: set exactly one of the parameters 'bag' and 'csv'")
        if history is None:
            fmt = csv_format_of(self.params, load_historian_columns(self.params["tag_map"], self.catalog.names))
            history = load_history(self.catalog, bag=bag or None, csv=csv or None, csv_format=fmt)
        self.history = history
        self.row = 0

    def next_frame(self) -> tuple[int, np.ndarray, np.ndarray | None] | None:
        if self.row >= len(self.history):
            return None
        row = self.row
        self.row += 1
        return int(self.history.stamps_ns[row]), self.history.values[row], None


def main(args: list[str] | None = None) -> int:
    return run(SensorReplayNode, args)


if __name__ == "__main__":
    import sys

    sys.exit(main())
