"""The recording regrouped by tick as it is read: each frame with the prediction, solution,
decision and command that answer it.

Every message is attached to the frame it answers by ``(source stamp, occurrence)``, because a
repeated or backwards stamp must be told apart from the tick it copies. Across processes a
prediction may be recorded before its frame, so a tick is held in a window of the
:data:`REORDER_TICKS` most recent ticks and handed on, in the order its first message was
recorded, once that many newer ticks have begun (or the recording ends): memory does not grow
with the recording. An answer recorded later than that is named, never attached to a tick
already checked.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from functools import cached_property
from typing import Any

from boiler_ctrl.audit.scan import RecordedMessage
from boiler_ctrl.core import topics
from boiler_ctrl.core.history import NS_PER_S, iso_from_ns

ANSWERS = (topics.PREDICTION, topics.SOLUTION, topics.DECISION, topics.SETPOINT)
TICK_TOPICS = (topics.PLANT_FRAME, *ANSWERS)
REORDER_TICKS = 64  # a tick's messages are recorded within this many ticks of each other
Key = tuple[int, int]  # (stamp of the frame answered, occurrence of that stamp)


@dataclass
class Tick:
    key: Key
    frame: Any = None  # PlantFrame; None when the recording lost it
    frame_log_ns: int = 0
    frame_file: int = 0  # the file of the run that holds the frame
    prediction: Any = None
    solution: Any = None
    decision: Any = None
    command: Any = None
    decision_file: int = 0  # the file of the run that holds the decision
    decision_position: int = -1  # the decision's place among the run's messages

    @property
    def stamp_ns(self) -> int:
        return self.key[0]

    @cached_property
    def where(self) -> str:
        """The frame's time in words (made when a finding first names it)."""
        return iso_from_ns(self.key[0])

    @property
    def seen_by_predictor(self) -> bool:
        """A frame with no prediction at all never reached the predictor (down, not yet up); a
        solution proves the predictor answered it even when the recorder missed the prediction."""
        return self.frame is not None and (self.prediction is not None or self.solution is not None)


def stamp_ns(stamp: Any) -> int:
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


class TickWindow:
    """Feed the recorded messages in order (:meth:`add`); ticks come out in order,
    :data:`REORDER_TICKS` behind; :meth:`drain` hands on the rest at the end."""

    def __init__(self, window: int = REORDER_TICKS) -> None:
        self.window = window
        self.pending: OrderedDict[Key, Tick] = OrderedDict()
        self.occurrences: dict[tuple[str, int], int] = {}  # (topic, stamp) -> messages so far, for pending stamps

    def add(self, m: RecordedMessage) -> list[Tick]:
        """The message into its tick (other topics are no tick's); returns the ticks handed on
        now, oldest first."""
        if m.topic == topics.PLANT_FRAME:
            stamp = stamp_ns(m.msg.header.stamp)
        elif m.topic in ANSWERS:
            stamp = stamp_ns(m.msg.source_stamp)
        else:
            return []
        n = self.occurrences.get((m.topic, stamp), 0)
        self.occurrences[(m.topic, stamp)] = n + 1
        key = (stamp, n)
        tick = self.pending.get(key)
        if tick is None:
            tick = self.pending[key] = Tick(key)
        setattr(tick, _FIELD[m.topic], m.msg)
        if m.topic == topics.PLANT_FRAME:
            tick.frame_log_ns, tick.frame_file = m.log_time_ns, m.file_index
        elif m.topic == topics.DECISION:
            tick.decision_file, tick.decision_position = m.file_index, m.position
        out = []
        while len(self.pending) > self.window:
            out.append(self._release())
        return out

    def drain(self) -> list[Tick]:
        return [self._release() for _ in range(len(self.pending))]

    def _release(self) -> Tick:
        key, tick = self.pending.popitem(last=False)
        # a stamp no longer pending: later messages with it begin a tick of their own
        stamp = key[0]
        if not any(k[0] == stamp for k in self.pending):
            for topic in TICK_TOPICS:
                self.occurrences.pop((topic, stamp), None)
        return tick


_FIELD = {
    topics.PLANT_FRAME: "frame",
    topics.PREDICTION: "prediction",
    topics.SOLUTION: "solution",
    topics.DECISION: "decision",
    topics.SETPOINT: "command",
}
