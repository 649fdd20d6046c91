"""Frame sources (the twin, a bag or CSV replay): pacing, /clock, and tick latency.

Paced (``speed > 0``): one frame every ``tick_s / speed`` wall seconds, whatever the graph does.
Lockstep (``speed = 0``): the next frame goes out as soon as the decision answering the previous
one arrives (or after ``decision_timeout_s`` wall seconds without one), so the graph runs as fast
as it can and no tick is skipped; after a time-out it also waits until every frame subscriber is
back (a node being restarted), so frames do not go into a graph that cannot answer them. Sources are the plant side: they read the wall clock to pace;
the control path never does. With ``publish_clock`` the frame's plant stamp goes out on /clock
first, so nodes with ``use_sim_time`` live in plant time.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from boiler_ctrl_msgs.msg import ModeState, PlantFrame, RecorderState, SetpointCommand
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from boiler_ctrl.core import topics
from boiler_ctrl.core.errors import ConfigError
from boiler_ctrl.core.participants import foreign_writers, full_name
from boiler_ctrl.nodes.common import CLOCK_QOS, OK, STATE_QOS, TICK_QOS, catalog_of, declare_parameters, diagnostics
from boiler_ctrl.nodes.convert import frame_to_msg, stamp_ns, time_msg

FAULT_KINDS = (
    "nan",
    "inf",
    "out_of_range",
    "stuck",
    "missing",
    "extra",
    "short",
    "repeat_stamp",
    "backwards_stamp",
    "old_stamp",
    "flagged",
)


AWAITED_FRAMES = 64  # frames whose decision may still come (paced faster than the graph decides)


@dataclass
class Fault:
    """Bad input injected into published frames (the plant itself is untouched)."""

    kind: str
    signal: str
    start: int
    ticks: int
    stuck_value: float | None = None

    def active(self, tick: int) -> bool:
        return self.start <= tick < self.start + self.ticks

    def apply(self, msg: PlantFrame, previous_ns: int, tick_s: float) -> None:
        index = list(msg.names).index(self.signal)
        values = list(msg.values)
        if self.kind == "nan":
            values[index] = float("nan")
        elif self.kind == "inf":
            values[index] = float("inf")
        elif self.kind == "out_of_range":
            values[index] = 1e9
        elif self.kind == "stuck":
            if self.stuck_value is None:
                self.stuck_value = values[index]
            values[index] = self.stuck_value
        elif self.kind == "missing":
            del values[index]
            msg.names = [n for n in msg.names if n != self.signal]
            msg.quality = bytes(len(values))
        elif self.kind == "extra":
            values.append(1.0)
            msg.names = [*msg.names, "unknown_extra_tag"]
            msg.quality = bytes(len(values))
        elif self.kind == "short":
            values = values[:-3]
        elif self.kind == "flagged":
            quality = bytearray(msg.quality)
            quality[index] = PlantFrame.QUALITY_BAD
            msg.quality = bytes(quality)
        elif self.kind in ("repeat_stamp", "backwards_stamp", "old_stamp"):
            shift = {"repeat_stamp": 0, "backwards_stamp": -tick_s, "old_stamp": -10 * tick_s}[self.kind]
            base = previous_ns if self.kind != "old_stamp" else stamp_ns(msg.header.stamp)
            msg.header.stamp = time_msg(int(base + shift * 1e9))
        msg.values = values


def parse_fault(text: str, names: tuple[str, ...]) -> Fault | None:
    """``KIND:SIGNAL:START_TICK:TICKS`` or empty. Raises ConfigError."""
    if not text:
        return None
    try:
        kind, signal, start, ticks = text.split(":")
        fault = Fault(kind, signal, int(start), int(ticks))
    except ValueError as err:
        raise ConfigError(f"fault {text!r}: expected KIND:SIGNAL:START_TICK:TICKS") from err
    if kind not in FAULT_KINDS or signal not in names:
        raise ConfigError(f"fault {text!r}: kind must be one of {FAULT_KINDS} and signal a catalog signal")
    return fault


class FrameSource(Node):
    """Subclasses implement :meth:`next_frame`; ``finished`` turns True after the last frame."""

    def __init__(self, name: str, **kwargs: Any) -> None:
        super().__init__(name, **kwargs)
        self.params = declare_parameters(self, name)
        self.catalog = catalog_of(self.params)
        self.speed = self.params["speed"]
        self.publish_clock = self.params["publish_clock"]
        self.decision_timeout_s = self.params["decision_timeout_s"]
        self.subscribers = self.params["wait_for_subscribers"]
        self.exit_when_done = self.params["exit_when_done"]
        self.fault = parse_fault(self.params["fault"], self.catalog.names)
        self.stats_file = self.params["stats_file"]
        self.frame_pub = self.create_publisher(PlantFrame, topics.PLANT_FRAME, TICK_QOS)
        self.clock_pub = self.create_publisher(Clock, topics.CLOCK, CLOCK_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, TICK_QOS)
        self.create_subscription(SetpointCommand, topics.DECISION, self._on_decision, TICK_QOS)
        # lockstep with a recorder: the next frame waits until the last one is on disk too, so a
        # recorder in its own process never falls behind the graph (and its queue never drops)
        self.wait_for_recorder = self.params["wait_for_recorder"]
        self.decided_ns: int | None = None  # the pending frame's decision came
        self.recorded_ns = -1  # the newest frame the recorder has on disk; -1: the recorder is not ready
        if self.wait_for_recorder:
            # transient local, as the recorder publishes it: its "ready" reaches a source that
            # matched after it was said (one process per node), instead of the start waiting forever
            self.create_subscription(RecorderState, topics.RECORDED, self._on_recorded, STATE_QOS)
        # the setpoint node announces its mode once active: a launch file or lifecycle manager
        # configures before it activates, and a frame sent between the two goes undecided
        self.setpoint_active = False
        self.create_subscription(ModeState, topics.MODE, self._on_mode, STATE_QOS)
        self.sequence = 0
        self.finished = False
        self.stopped = False  # stop_frames(): the run is ending, no frame goes out any more
        self.pending_ns: int | None = None
        self.sent_at = 0.0
        self.latencies_s: list[float] = []  # frame published -> decision answering it (wall)
        # paced, a decision can come after the next frame went out: each frame's send time is kept
        # until its decision comes (AWAITED_FRAMES at most), so the late ones are measured too
        self.awaiting: dict[int, float] = {}
        self.timeouts = 0
        self.started = False
        self.first_sent_at = 0.0
        self.last_published_ns = 0
        self.last_answer_at = 0.0
        period = self.catalog.tick_s / self.speed if self.speed > 0 else 0.01
        self.timer = self.create_timer(period, self._on_timer)

    def done(self) -> bool:
        """True when the process should end (``exit_when_done`` and the last frame is out)."""
        return bool(self.exit_when_done and self.finished)

    def stats(self) -> dict[str, Any]:
        """Ticks, answered ticks per wall second (first frame to last answer), latencies (s)."""
        span = self.last_answer_at - self.first_sent_at
        return {
            "ticks": self.sequence,
            "answered": len(self.latencies_s),
            "timeouts": self.timeouts,
            "ticks_per_s": (len(self.latencies_s) - 1) / span if span > 0 and len(self.latencies_s) > 1 else 0.0,
            "latencies_s": self.latencies_s,
        }

    def next_frame(self) -> tuple[int, np.ndarray, np.ndarray | None] | None:
        """``(stamp_ns, values, quality)`` of the next frame, or None when there are no more."""
        raise NotImplementedError

    def stop_frames(self) -> None:
        """Publish no more frames: the first step of a clean stop, so that what is in flight can be
        decided and recorded before the recording closes."""
        self.stopped = True

    def _on_timer(self) -> None:
        if self.finished:
            return
        if not self.started:
            if self.frame_pub.get_subscription_count() < self.subscribers or not self._graph_connected():
                return
            if self.subscribers and not self.setpoint_active:
                return  # the graph is there, but the setpoint node does not decide yet
            if self.wait_for_recorder and self.recorded_ns < 0:
                return  # the recorder has not heard every publisher yet
            self.started = True
            self._publish_next()
            return
        if self.speed > 0:
            self._publish_next()
        elif self.pending_ns is not None and time.monotonic() - self.sent_at > self.decision_timeout_s:
            if self.frame_pub.get_subscription_count() < self.subscribers:
                return
            self.timeouts += 1
            self._publish_next()

    def _graph_connected(self) -> bool:
        """Every hop of a tick has its publisher and its subscribers (the recorder's too), so the
        first frame is not lost on an edge still being discovered (one process per node)."""
        recorder = int(self.wait_for_recorder)
        hops = ((topics.PREDICTION, 1 + recorder), (topics.SOLUTION, 1 + recorder), (topics.DECISION, 1 + recorder))
        return all(self.count_publishers(t) >= 1 and self.count_subscribers(t) >= n for t, n in hops)

    def _foreign(self, topic: str, writer: str) -> bool:
        """Someone but ``writer`` (of the graph's namespace) publishes on ``topic``: what it says
        there cannot be told from the graph's own, so a lockstep source takes none of it and goes
        on at its decision timeout instead (the setpoint node holds and names the writer)."""
        full = self.resolve_topic_name(topic)
        if self.count_publishers(full) <= 1:
            return False
        writers = [full_name(i.node_namespace, i.node_name) for i in self.get_publishers_info_by_topic(full)]
        found = foreign_writers(full, writers, full_name(self.get_namespace(), writer), restarts_linger=True)
        if found:
            text = "; ".join(f.text for f in found)
            self.get_logger().warning(f"not paced by {full}: {text}", throttle_duration_sec=5.0)
        return bool(found)

    def _on_decision(self, msg: SetpointCommand) -> None:
        if self._foreign(topics.DECISION, "setpoint"):
            return
        source = stamp_ns(msg.source_stamp)
        sent_at = self.awaiting.pop(source, None)
        if sent_at is None:
            return  # not a frame of ours, or already answered
        self.last_answer_at = time.monotonic()
        self.latencies_s.append(self.last_answer_at - sent_at)
        if source == self.pending_ns:
            self.decided_ns = source
            self._next_in_lockstep()

    def _on_mode(self, _msg: ModeState) -> None:
        self.setpoint_active = True

    def _on_recorded(self, msg: RecorderState) -> None:
        if self._foreign(topics.RECORDED, "recorder"):
            return
        self.recorded_ns = max(self.recorded_ns, stamp_ns(msg.decided_stamp))
        self._next_in_lockstep()

    def _next_in_lockstep(self) -> None:
        """Lockstep: the next frame once the pending one is decided (and recorded, with a recorder)."""
        pending = self.pending_ns
        if self.speed > 0 or pending is None or self.decided_ns != pending:
            return
        if not self.wait_for_recorder or self.recorded_ns >= pending:
            self._publish_next()

    def _publish_next(self) -> None:
        if self.stopped:
            return
        item = self.next_frame()
        if item is None:
            self.finished = True
            self.pending_ns = None
            if self.stats_file:
                Path(self.stats_file).write_text(json.dumps(self.stats()))
            return
        stamp, values, quality = item
        if self.publish_clock:
            self.clock_pub.publish(Clock(clock=time_msg(stamp)))
        msg = frame_to_msg(self.catalog, stamp, self.sequence, values, quality)
        if self.fault is not None and self.fault.active(self.sequence):
            self.fault.apply(msg, self.last_published_ns, self.catalog.tick_s)
        self.last_published_ns = stamp_ns(msg.header.stamp)
        self.pending_ns, self.decided_ns = self.last_published_ns, None
        self.sent_at = time.monotonic()
        self.awaiting[self.last_published_ns] = self.sent_at
        if len(self.awaiting) > AWAITED_FRAMES:  # never decided (a node restarting): no latency
            del self.awaiting[next(iter(self.awaiting))]
        if self.sequence == 0:
            self.first_sent_at = self.sent_at
        self.frame_pub.publish(msg)
        self.diag_pub.publish(
            diagnostics(
                self, OK, "frames published", self.last_published_ns, frames=self.sequence + 1, timeouts=self.timeouts
            )
        )
        self.sequence += 1
        if self.stats_file and self.sequence % 10 == 0:
            Path(self.stats_file).write_text(json.dumps({"ticks": self.sequence, "running": True}))
