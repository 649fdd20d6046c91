"""DCS bridge: plant tags as ``std_msgs/Float64`` topics in, commands as Float64 topics out.

Each catalog signal arrives on its own topic (default ``/dcs/in/<signal>``; a tag map renames any,
see ``core.tagmap``). Frames are assembled one per DCS scan, never from two (``core.assembly``):
under sim time a scan is the time between two /clock edges, otherwise it begins with its first
tag; a frame goes out as soon as every tag arrived in its scan, or when the scan ends (next scan,
``settle_s`` wall seconds) with what did not arrive flagged STALE with its age, or MISSING. No frame
before every tag was seen once, unless ``frame_timeout_s`` of plant time passed since the first.

The controllables as the plant reports them now go out on /plant/readback when a new scan begins
(the plant moved on) and when all of them arrived in it, so the setpoint gate checks each move
against what the plant holds, not only against the frame. A command goes out on ``/dcs/out/<signal>``, with
the heartbeat and the stamp of the scan it answers, only while the plant is still in that scan: a
command for a scan the plant has left would land a tick late, so it is dropped (and said so).
"""

from __future__ import annotations

import time
from typing import Any

from boiler_ctrl_msgs.msg import PlantFrame, SetpointCommand
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Float64

from boiler_ctrl.core import topics
from boiler_ctrl.core.assembly import AssembledFrame, FrameAssembler
from boiler_ctrl.core.history import NS_PER_S, iso_from_ns
from boiler_ctrl.core.tagmap import load_tag_map
from boiler_ctrl.nodes.common import (
    CLOCK_QOS,
    TAG_QOS,
    TICK_QOS,
    WARN,
    catalog_of,
    declare_parameters,
    diagnostics,
    now_ns,
    run,
)
from boiler_ctrl.nodes.convert import frame_to_msg, stamp_ns

TIMER_PERIOD_S = 0.05  # how often (wall) a scan's settle time is looked at


class DcsBridgeNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("dcs_bridge", **kwargs)
        params = declare_parameters(self, "dcs_bridge")
        self.catalog = catalog_of(params)
        tag_map, startup_timeout_s, settle_s = params["tag_map"], params["frame_timeout_s"], params["settle_s"]
        self.use_clock = bool(self.get_parameter("use_sim_time").value)
        tags = load_tag_map(tag_map, self.catalog.names, self.catalog.controllables)
        self.assembler = FrameAssembler(
            len(self.catalog.names), use_clock=self.use_clock, settle_s=settle_s, startup_timeout_s=startup_timeout_s
        )
        self.u_cols = self.catalog.columns(self.catalog.controllables)
        self.is_controllable = {int(c) for c in self.u_cols}
        self.sequence = 0
        self.frame_pub = self.create_publisher(PlantFrame, topics.PLANT_FRAME, TICK_QOS)
        self.readback_pub = self.create_publisher(PlantFrame, topics.READBACK, TICK_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, TICK_QOS)
        for i, name in enumerate(self.catalog.names):
            self.create_subscription(Float64, tags.inputs[name], lambda msg, k=i: self._on_tag(k, msg.data), TAG_QOS)
        if self.use_clock:
            self.create_subscription(ClockMsg, topics.CLOCK, self._on_clock, CLOCK_QOS)
        self.out_pubs = [
            self.create_publisher(Float64, tags.outputs[name], TAG_QOS) for name in self.catalog.controllables
        ]
        self.heartbeat_pub = self.create_publisher(Float64, tags.heartbeat, TAG_QOS)
        self.answers_pub = self.create_publisher(Float64, tags.answers, TAG_QOS)
        self.create_subscription(SetpointCommand, topics.SETPOINT, self._on_command, TICK_QOS)
        # wall time: under sim time the plant clock stands still within a scan
        self.create_timer(TIMER_PERIOD_S, self._on_timer, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.dropped_commands = 0
        self.readback_state: tuple[int, bool] | None = None
        self.stopped = False

    def stop_frames(self) -> None:
        """Assemble no more frames (the run is ending); commands answering frames already out are
        still forwarded."""
        self.stopped = True

    def _on_clock(self, msg: ClockMsg) -> None:
        self._emit(self.assembler.on_clock(stamp_ns(msg.clock), time.monotonic()))
        self._readback_if_changed()

    def _on_tag(self, index: int, value: float) -> None:
        self._emit(self.assembler.on_tag(index, value, now_ns(self), time.monotonic()))
        if index in self.is_controllable:
            self._readback_if_changed()

    def _on_timer(self) -> None:
        self._emit(self.assembler.on_timer(now_ns(self), time.monotonic()))

    def _emit(self, frames: list[AssembledFrame]) -> None:
        if self.stopped:
            return
        for frame in frames:
            msg = frame_to_msg(self.catalog, frame.stamp_ns, self.sequence, frame.values, frame.quality, frame.age_s)
            self.frame_pub.publish(msg)
            self.sequence += 1

    def _readback_if_changed(self) -> None:
        """Once when a scan begins, once when its controllables are all in."""
        readback = self.assembler.readback(self.u_cols)
        if readback is None:
            return
        state = (readback.stamp_ns, readback.complete)
        if state == self.readback_state:
            return
        self.readback_state = state
        msg = frame_to_msg(
            self.catalog,
            readback.stamp_ns,
            self.sequence,
            readback.values,
            readback.quality,
            names=self.catalog.controllables,
        )
        self.readback_pub.publish(msg)

    def _on_command(self, msg: SetpointCommand) -> None:
        if tuple(msg.names) != self.catalog.controllables or len(msg.values) != len(msg.names):
            self.get_logger().error("command names do not match the catalog's controllables; not forwarded")
            return
        answers, current = stamp_ns(msg.source_stamp), self.assembler.current_scan_ns
        if current is not None and answers < current:
            self.dropped_commands += 1
            self._report_dropped(msg, answers, current)
            return
        self.answers_pub.publish(Float64(data=answers / NS_PER_S))  # first: it tells what the values answer
        for pub, value in zip(self.out_pubs, msg.values, strict=True):
            pub.publish(Float64(data=float(value)))
        self.heartbeat_pub.publish(Float64(data=float(msg.heartbeat)))

    def _report_dropped(self, msg: SetpointCommand, answers: int, current: int) -> None:
        text = f"command {msg.heartbeat} for the scan of {iso_from_ns(answers)} not forwarded: the plant is at {iso_from_ns(current)}"
        self.get_logger().warning(text)
        self.diag_pub.publish(
            diagnostics(self, WARN, text, now_ns(self), heartbeat=msg.heartbeat, dropped=self.dropped_commands)
        )


def main(args: list[str] | None = None) -> int:
    return run(DcsBridgeNode, args)


if __name__ == "__main__":
    import sys

    sys.exit(main())
