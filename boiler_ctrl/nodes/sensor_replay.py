"""Sensor replay: a rosbag2 bag or historian CSV to PlantFrame messages (open loop)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from boiler_ctrl.core.errors import BoilerCtrlError
from boiler_ctrl.core.tagmap import load_historian_columns
from boiler_ctrl.io.historian_csv import CsvFormat
from boiler_ctrl.io.source import load_history
from boiler_ctrl.nodes.common import run
from boiler_ctrl.nodes.source import FrameSource


class SensorReplayNode(FrameSource):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("sensor_replay", **kwargs)
        bag, csv = self.params["bag"], self.params["csv"]
        if bool(bag) == bool(csv):
            raise BoilerCtrlError("sensor_replay: set exactly one of the parameters 'bag' and 'csv'")
        fmt = csv_format_of(self.params, load_historian_columns(self.params["tag_map"], self.catalog.names))
        self.history = load_history(self.catalog, bag=bag or None, csv=csv or None, csv_format=fmt)
        self.row = 0

    def next_frame(self) -> tuple[int, np.ndarray, np.ndarray | None] | None:
        if self.row >= len(self.history):
            return None
        row = self.row
        self.row += 1
        return int(self.history.stamps_ns[row]), self.history.values[row], None


def csv_parameters(fmt: CsvFormat) -> dict[str, str]:
    """The node's parameters for a CSV written as ``fmt`` (its columns come from the tag map)."""
    return {
        "csv_time_column": fmt.time_column,
        "csv_time_format": fmt.time_format,
        "csv_timezone": fmt.timezone,
        "csv_delimiter": fmt.delimiter or "",
        "csv_decimal": fmt.decimal or "",
    }


def csv_format_of(params: Mapping[str, Any], columns: Mapping[str, str]) -> CsvFormat:
    return CsvFormat(
        time_column=str(params["csv_time_column"]),
        time_format=str(params["csv_time_format"]),
        timezone=str(params["csv_timezone"]),
        delimiter=str(params["csv_delimiter"]) or None,
        decimal=str(params["csv_decimal"]) or None,
        columns=columns,
    )


def main(args: list[str] | None = None) -> int:
    return run(SensorReplayNode, args)


if __name__ == "__main__":
    import sys

    sys.exit(main())
