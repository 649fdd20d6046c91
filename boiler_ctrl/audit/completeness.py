"""Step 6, completeness: the recording holds every message the graph sent, once and in order.

* frames: each source numbers its frames; a number skipped, repeated or going back is a frame
  missing, duplicated or reordered (a source that restarts begins again at 0);
* every frame the predictor saw has its prediction, solution and decision;
* one setpoint instance per recording segment: the instance that decided (each decision's
  ``header.frame_id``) changes only where a restart is recorded (the new instance's activation on
  /controller/mode, or a recorder that continued in a new file), and each command is exactly its
  decision (the same message, instance and reason included);
* the heartbeat counts the commands: each decision that published carries the next count and has
  exactly one command with it, each that did not carries the count unchanged (a restarted
  setpoint node begins again);
* every mode the decisions are in was announced on /controller/mode;
* within each file the writer's sequence numbers increase and each topic's log times never go
  back (the order the messages came in); when ``metadata.yaml`` exists its
  message counts, in all and per topic, are what the files hold.

Where the frames skip ticks is listed. A lost message is a gap where a disruption of a node that
could lose it reaches (``AuditReport.explained``: a restart, a recorder that went on after a cut
file, the recording's first tick or its cut end; messages are lost there by nature), and a
failure anywhere else. Everything is checked as the recording is read: a few numbers per topic
and per file are kept, never the messages.
"""

from __future__ import annotations

import dataclasses
from collections import Counter
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from boiler_ctrl.audit.report import LOST_DECISION, LOST_FRAME, LOST_PREDICTION, LOST_SOLUTION, AuditReport, Node
from boiler_ctrl.audit.scan import RecordedMessage
from boiler_ctrl.audit.ticks import Tick
from boiler_ctrl.core import topics
from boiler_ctrl.core.documents import load_yaml
from boiler_ctrl.core.errors import RecordingError
from boiler_ctrl.core.gate import Mode
from boiler_ctrl.core.history import NS_PER_S, iso_from_ns
from boiler_ctrl.core.reasons import ReasonCode, code_of

GAP_TICKS = 1.5  # a step of more than this many ticks between frames is a gap


class FrameGap(NamedTuple):
    """Frames missing before a tick the predictor saw: ``what`` in words, and whether the
    predictor may have seen frames the recording does not hold (the replay then cannot follow its
    compensator exactly)."""

    what: str
    unseen: bool


class FrameGaps:
    """Where the frames the predictor saw skip ticks: :meth:`before` each tick in order."""

    def __init__(self, tick_s: float, cut_files: set[int]) -> None:
        self.gap_ns = GAP_TICKS * tick_s * NS_PER_S
        self.cut_files = cut_files  # (filled in as the files end: a file's end is read before the next file's ticks)
        self.latest: int | None = None
        self.latest_file = 0
        self.frames_in_file = 0  # frames of the latest frame's file before this tick
        self.first_sequence: int | None = None  # the number of the recording's first frame

    def before(self, tick: Tick) -> FrameGap | None:
        """The gap ``tick`` follows; None when it follows none (and for a frame the predictor did
        not see). The predictor may have seen frames the recording lost when the recorder
        restarted between after a crash or a write failure cut its file: the file changed, or the
        frames before it in its file are only the tick in flight that a recorder resuming after a
        write failure carries over into its next file (a flush per tick: at most one frame); or
        when the recording begins after the source's first frame (a recorder that could not
        write from the start)."""
        if tick.frame is not None and self.first_sequence is None:
            self.first_sequence = int(tick.frame.sequence)
        if not tick.seen_by_predictor:
            return None
        if tick.frame_file != self.latest_file:
            self.frames_in_file = 0
        gap = None
        if self.latest is None and self.first_sequence:
            gap = FrameGap(
                f"the recording begins with frame {self.first_sequence} of its source ({tick.where}): "
                "the frames before it are not in it",
                True,
            )
        elif self.latest is not None and tick.stamp_ns - self.latest > self.gap_ns:
            carried_over = tick.frame_file > 0 and self.frames_in_file <= 1
            restarted = tick.frame_file != self.latest_file or carried_over
            gap = FrameGap(
                f"{(tick.stamp_ns - self.latest) / NS_PER_S:.0f} s between frames at {iso_from_ns(self.latest)} and "
                f"{tick.where}",
                restarted
                and any(
                    f in self.cut_files for f in range(min(self.latest_file, tick.frame_file - 1), tick.frame_file)
                ),
            )
        self.latest = tick.stamp_ns if self.latest is None else max(tick.stamp_ns, self.latest)
        self.latest_file = tick.frame_file
        self.frames_in_file += 1
        return gap


class Completeness:
    """Fed every message (:meth:`message`) and every tick (:meth:`tick`) in order; :meth:`finish`
    adds what only the end can tell."""

    def __init__(self, report: AuditReport) -> None:
        self.report = report
        self.previous_frame: int | None = None
        self.previous_frame_ns: int | None = None
        # the setpoint instance deciding, and where its last decision was (and the frame it answered)
        self.instance: str | None = None
        self.instance_ns: int | None = None
        self.instance_position, self.instance_file = -1, 0
        self.activations: list[tuple[int, str]] = []  # (position, instance) of each activation announced
        self.expected_heartbeat: int | None = None
        self.heartbeat_file = 0
        self.announced: set[int | None] = set()
        self.in_force: set[int] = set()
        self.counts: Counter[str] = Counter()
        self.file_sequence: dict[int, int] = {}  # file -> the writer's last sequence number
        self.file_messages: dict[int, int] = {}
        self.out_of_order: set[int] = set()  # files whose log times went back (named once)
        self.latest_log: dict[tuple[int, str], int] = {}
        self.reordered_files: set[int] = set()

    # --- every message ----------------------------------------------------------------------
    def message(self, m: RecordedMessage, file_name: str) -> None:
        self.counts[m.topic] += 1
        if m.topic == topics.MODE:
            self.announced.add(_announced_mode(m.msg))
            if _activation(m.msg):
                self.activations.append((m.position, str(getattr(getattr(m.msg, "header", None), "frame_id", ""))))
        self._order(m, file_name)

    def _order(self, m: RecordedMessage, file_name: str) -> None:
        """Within a file the writer numbers its messages upwards, and the messages of one topic
        come in the order they arrived (their log times never go back)."""
        report, f = self.report, m.file_index
        index = self.file_messages.get(f, 0)
        self.file_messages[f] = index + 1
        previous = self.file_sequence.get(f)
        if previous is not None and m.raw.sequence <= previous and f not in self.reordered_files:
            self.reordered_files.add(f)
            report.failures.append(
                f"completeness: {file_name}: message {index} is numbered {m.raw.sequence} after {previous}: "
                "reordered or duplicated"
            )
        self.file_sequence[f] = m.raw.sequence
        latest = self.latest_log.get((f, m.topic))
        if latest is not None and m.log_time_ns < latest and f not in self.out_of_order:
            self.out_of_order.add(f)
            report.failures.append(
                f"completeness: {file_name}: message {index} on {m.topic} was logged before the one ahead of it: reordered"
            )
        self.latest_log[(f, m.topic)] = m.log_time_ns

    # --- every tick -------------------------------------------------------------------------
    def tick(self, tick: Tick, gap: FrameGap | None) -> None:
        if gap is not None:
            self.report.gaps.append(gap.what)
        self._frame_sequence(tick)
        self._answers(tick)
        new_segment = self._setpoint_instance(tick)
        self._heartbeat(tick, new_segment)
        if tick.decision is not None:
            self.in_force.add(int(tick.decision.mode))

    def _finding(self, what: str, tick: Tick, by: frozenset[Node]) -> None:
        self.report.unexplained(f"completeness: {what}", tick.stamp_ns, by)

    def _frame_sequence(self, tick: Tick) -> None:
        if tick.frame is None:
            return
        report = self.report
        number, previous = int(tick.frame.sequence), self.previous_frame
        if previous is not None and number != previous + 1:
            if number == previous:
                report.failures.append(f"completeness: frame {number} ({tick.where}) recorded twice")
            elif number == 0:
                report.restarted(
                    f"the frame source restarted before the frame of {tick.where}",
                    Node.SOURCE,
                    self.previous_frame_ns,
                    tick.stamp_ns,
                )
            elif number < previous:
                report.failures.append(
                    f"completeness: frame {number} ({tick.where}) comes after frame {previous}: reordered"
                )
            else:
                self._finding(
                    f"frames {previous + 1} to {number - 1} missing before the frame of {tick.where}", tick, LOST_FRAME
                )
        self.previous_frame, self.previous_frame_ns = number, tick.stamp_ns

    def _answers(self, tick: Tick) -> None:
        """Every frame the predictor saw has its prediction, solution and decision."""
        if not tick.seen_by_predictor:
            return
        answers = (
            ("prediction", tick.prediction, LOST_PREDICTION),
            ("solution", tick.solution, LOST_SOLUTION),
            ("decision", tick.decision, LOST_DECISION),
        )
        missing = [(what, by) for what, msg, by in answers if msg is None]
        if missing:
            by = frozenset().union(*(b for _, b in missing))
            self._finding(
                f"the frame of {iso_from_ns(tick.stamp_ns)} has no {' and no '.join(w for w, _ in missing)}", tick, by
            )

    def _setpoint_instance(self, tick: Tick) -> bool:
        """Whether this decision begins a new setpoint segment (a recorded restart). An instance
        that changes where no restart is recorded is a failure, and counts on as one segment."""
        decision = tick.decision
        if decision is None:
            return False
        instance = str(decision.header.frame_id)
        previous, since, file, before_ns = self.instance, self.instance_position, self.instance_file, self.instance_ns
        self.instance, self.instance_position, self.instance_file = instance, tick.decision_position, tick.decision_file
        self.instance_ns = tick.stamp_ns
        self.activations = [(p, i) for p, i in self.activations if p > since]
        if previous is None or instance == previous:
            return False
        announced = any(name in ("", instance) for _, name in self.activations)
        if announced or tick.decision_file != file:
            self.report.restarted(f"setpoint restarted ({instance})", Node.SETPOINT, before_ns, tick.stamp_ns)
            return True
        self.report.failures.append(
            f"completeness: the decision of {iso_from_ns(tick.stamp_ns)} is setpoint instance {instance!r}, the one "
            f"before it {previous!r}, and no restart is recorded between them (no activation on {topics.MODE}, no "
            "new recording file): one segment of a recording has one setpoint instance"
        )
        return False

    def _heartbeat(self, tick: Tick, new_segment: bool) -> None:
        report = self.report
        decision = tick.decision
        if decision is None:
            if tick.command is not None:
                self._finding(f"a command for {tick.where} whose decision is not in the recording", tick, LOST_DECISION)
            return
        published = len(decision.values) > 0
        if new_segment:
            self.expected_heartbeat = None  # a restarted setpoint node counts again from 0
        count = int(decision.heartbeat)
        expected = self.expected_heartbeat
        want = None if expected is None else expected + (1 if published else 0)
        if want is not None and count != want:
            what = f"heartbeat {count} at {tick.where}, {want} expected: a command is missing, extra or out of order"
            if tick.decision_file != self.heartbeat_file and self.heartbeat_file in report.cut_files and count > want:
                report.gaps.append(f"completeness: {what} (lost while the recorder restarted)")
            else:
                report.failures.append(f"completeness: {what}")
        self.expected_heartbeat, self.heartbeat_file = count, tick.decision_file
        if published and tick.command is None:
            self._finding(
                f"the decision of {tick.where} published a command (heartbeat {count}) that is not in the recording",
                tick,
                LOST_DECISION,
            )
        elif tick.command is not None and (not published or int(tick.command.heartbeat) != count):
            report.failures.append(
                f"completeness: the command for {tick.where} carries heartbeat {tick.command.heartbeat}, its decision {count}"
            )
        elif tick.command is not None:
            fields = _differing_fields(tick.command, decision)
            if fields:
                report.failures.append(
                    f"completeness: the command for {tick.where} is not its decision (the same message on both topics): "
                    f"its {', '.join(fields)} differ"
                )

    # --- the end ----------------------------------------------------------------------------
    def finish(self, undecoded: Counter[str], run_dir: Path) -> None:
        unannounced = sorted(Mode(m).name for m in self.in_force - self.announced if m in Mode._value2member_map_)
        if unannounced:
            self.report.failures.append(
                f"completeness: mode {', '.join(unannounced)} in force but never announced on {topics.MODE}"
            )
        self._metadata_counts(undecoded, run_dir)

    def _metadata_counts(self, undecoded: Counter[str], run_dir: Path) -> None:
        report = self.report
        path = run_dir / "metadata.yaml"
        if not path.is_file():
            return
        try:
            info: Any = load_yaml(path, "recording metadata", RecordingError)["rosbag2_bagfile_information"]
            stated = Counter(
                {
                    topics.relative(t["topic_metadata"]["name"]): int(t["message_count"])
                    for t in info["topics_with_message_count"]
                }
            )
            total = int(info["message_count"])
        except (RecordingError, KeyError, TypeError, ValueError) as err:
            report.failures.append(f"completeness: metadata.yaml cannot be read: {err}")
            return
        held = self.counts + undecoded
        if total != sum(held.values()):
            report.failures.append(
                f"completeness: metadata.yaml counts {total} messages, the recording holds {sum(held.values())}"
            )
        for topic in sorted(set(stated) | set(held)):
            if stated.get(topic, 0) != held.get(topic, 0):
                report.failures.append(
                    f"completeness: metadata.yaml counts {stated.get(topic, 0)} messages on {topic}, the recording holds {held.get(topic, 0)}"
                )


def _announced_mode(msg: Any) -> int | None:
    """The mode a /controller/mode message states: ModeState, or the name in a std_msgs/String
    (recordings made before ModeState)."""
    if hasattr(msg, "mode"):
        return int(msg.mode)
    name = str(getattr(msg, "data", ""))
    return int(Mode[name]) if name in Mode.__members__ else None


def _activation(msg: Any) -> bool:
    """A setpoint node announcing its activation (a String mode of the first format says no more
    than a mode, so any of them may be one)."""
    if not hasattr(msg, "mode"):
        return True
    return code_of(getattr(msg, "reason_code", 0)) in (ReasonCode.ACTIVATED, ReasonCode.UNSPECIFIED)


def _differing_fields(a: Any, b: Any, prefix: str = "") -> list[str]:
    """The fields (dotted) in which two decoded messages differ."""
    if not (dataclasses.is_dataclass(a) and dataclasses.is_dataclass(b)) or type(a) is not type(b):
        return [] if _equal(a, b) else [prefix.rstrip(".") or "message"]
    differ = []
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if dataclasses.is_dataclass(x):
            differ += _differing_fields(x, y, f"{prefix}{f.name}.")
        elif not _equal(x, y):
            differ.append(f"{prefix}{f.name}")
    return differ


def _equal(x: Any, y: Any) -> bool:
    if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
        return bool(np.array_equal(np.asarray(x), np.asarray(y)))
    return bool(x == y)
