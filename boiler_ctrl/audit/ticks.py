"""The recording regrouped by tick: each frame with the prediction, solution, decision and command
that answer it.

Frames come from one publisher, so their recorded order is the order the predictor saw them. Every
other message is attached to the frame it answers by ``(source stamp, occurrence)``, because across
processes a prediction may be recorded before its frame, and a repeated or backwards stamp must be
told apart from the tick it copies.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from boiler_ctrl.audit.scan import RecordedMessage
from boiler_ctrl.core import topics
from boiler_ctrl.core.history import NS_PER_S

ANSWERS = (topics.PREDICTION, topics.SOLUTION, topics.DECISION, topics.SETPOINT)
Key = tuple[int, int]  # (stamp of the frame answered, occurrence of that stamp)


@dataclass
class Tick:
    key: Key
    frame: Any = None  # PlantFrame; None when the recording lost it
    frame_log_ns: int = 0
    prediction: Any = None
    solution: Any = None
    decision: Any = None
    command: Any = None
    decision_file: int = 0  # the file of the run that holds the decision

    @property
    def stamp_ns(self) -> int:
        return self.key[0]

    @property
    def seen_by_predictor(self) -> bool:
        """A frame with no prediction at all never reached the predictor (down, not yet up); a
        solution proves the predictor answered it even when the recorder missed the prediction."""
        return self.frame is not None and (self.prediction is not None or self.solution is not None)


def stamp_ns(stamp: Any) -> int:
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def group_ticks(messages: Iterable[RecordedMessage]) -> list[Tick]:
    """Ticks in the order of their frames; answers to frames the recording lost come last, in
    recorded order."""
    occurrences: dict[tuple[str, int], int] = {}

    def key(topic: str, stamp: int) -> Key:
        n = occurrences.get((topic, stamp), 0)
        occurrences[(topic, stamp)] = n + 1
        return stamp, n

    ticks: dict[Key, Tick] = {}
    answers: list[tuple[str, Key, RecordedMessage]] = []
    for m in messages:
        if m.topic == topics.PLANT_FRAME:
            k = key(m.topic, stamp_ns(m.msg.header.stamp))
            ticks[k] = Tick(k, frame=m.msg, frame_log_ns=m.log_time_ns)
        elif m.topic in ANSWERS:
            answers.append((m.topic, key(m.topic, stamp_ns(m.msg.source_stamp)), m))
    for topic, k, m in answers:
        tick = ticks.setdefault(k, Tick(k))
        setattr(tick, _FIELD[topic], m.msg)
        if topic == topics.DECISION:
            tick.decision_file = m.file_index
    return list(ticks.values())


_FIELD = {
    topics.PREDICTION: "prediction",
    topics.SOLUTION: "solution",
    topics.DECISION: "decision",
    topics.SETPOINT: "command",
}
