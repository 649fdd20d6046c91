"""Step 6, completeness: the recording holds every message the graph sent, once and in order.

* frames: each source numbers its frames; a number skipped, repeated or going back is a frame
  missing, duplicated or reordered (a source that restarts begins again at 0);
* every frame the predictor saw has its prediction, solution and decision;
* the heartbeat counts the commands: each decision that published carries the next count and has
  exactly one command with it, each that did not carries the count unchanged (a restarted
  setpoint node, with a new instance id, begins again);
* every mode the decisions are in was announced on /controller/mode;
* within each file the writer's sequence numbers increase and each topic's log times never go
  back (the order the messages came in); when ``metadata.yaml`` exists its
  message counts, in all and per topic, are what the files hold.

Where the frames skip ticks is listed. A finding is a gap when nodes restarted or the recording
was cut (messages are lost there by nature), and a failure otherwise.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from boiler_ctrl.audit.report import AuditReport
from boiler_ctrl.audit.scan import Recording
from boiler_ctrl.audit.ticks import Key, Tick
from boiler_ctrl.core import topics
from boiler_ctrl.core.documents import load_yaml
from boiler_ctrl.core.errors import RecordingError
from boiler_ctrl.core.gate import Mode
from boiler_ctrl.core.history import NS_PER_S, iso_from_ns

GAP_TICKS = 1.5  # a step of more than this many ticks between frames is a gap


def frame_gaps(ticks: Sequence[Tick], tick_s: float) -> dict[Key, int]:
    """``{tick after a gap: stamp of the latest frame before it}``, over the frames the predictor saw."""
    gaps: dict[Key, int] = {}
    latest: int | None = None
    for tick in ticks:
        if not tick.seen_by_predictor:
            continue
        if latest is not None and tick.stamp_ns - latest > GAP_TICKS * tick_s * NS_PER_S:
            gaps[tick.key] = latest
        latest = tick.stamp_ns if latest is None else max(tick.stamp_ns, latest)
    return gaps


def check_completeness(
    report: AuditReport, recording: Recording, ticks: Sequence[Tick], gaps: dict[Key, int], run_dir: Path
) -> None:
    for (stamp, _), before in gaps.items():
        report.gaps.append(
            f"{(stamp - before) / NS_PER_S:.0f} s between frames at {iso_from_ns(before)} and {iso_from_ns(stamp)}"
        )
    _frame_sequence(report, ticks)
    _setpoint_restarts(report, ticks)
    _answers(report, ticks)
    _heartbeats(report, ticks)
    _modes(report, recording, ticks)
    _order(report, recording)
    _metadata_counts(report, recording, run_dir)


def _finding(report: AuditReport, what: str) -> None:
    (report.gaps if report.interrupted else report.failures).append(f"completeness: {what}")


def _frame_sequence(report: AuditReport, ticks: Sequence[Tick]) -> None:
    previous: int | None = None
    for tick in ticks:
        if tick.frame is None:
            continue
        number, where = int(tick.frame.sequence), iso_from_ns(tick.stamp_ns)
        if previous is not None and number != previous + 1:
            if number == previous:
                report.failures.append(f"completeness: frame {number} ({where}) recorded twice")
            elif number == 0:
                report.restarts.append(f"the frame source restarted before the frame of {where}")
            elif number < previous:
                report.failures.append(
                    f"completeness: frame {number} ({where}) comes after frame {previous}: reordered"
                )
            else:
                _finding(report, f"frames {previous + 1} to {number - 1} missing before the frame of {where}")
        previous = number


def _setpoint_restarts(report: AuditReport, ticks: Sequence[Tick]) -> None:
    """A new setpoint instance on the decisions is a restart of that node (the tick it died in
    has no decision)."""
    instance: str | None = None
    for tick in ticks:
        if tick.decision is None:
            continue
        if instance is not None and tick.decision.header.frame_id != instance:
            report.restarts.append(f"setpoint restarted ({tick.decision.header.frame_id})")
        instance = tick.decision.header.frame_id


def _answers(report: AuditReport, ticks: Sequence[Tick]) -> None:
    """Every frame the predictor saw has its prediction, solution and decision."""
    for tick in ticks:
        if not tick.seen_by_predictor:
            continue
        missing = [
            what
            for what, msg in (("prediction", tick.prediction), ("solution", tick.solution), ("decision", tick.decision))
            if msg is None
        ]
        if missing:
            _finding(report, f"the frame of {iso_from_ns(tick.stamp_ns)} has no {' and no '.join(missing)}")


def _heartbeats(report: AuditReport, ticks: Sequence[Tick]) -> None:
    expected: int | None = None
    instance: str | None = None
    file_index = 0
    for tick in ticks:
        decision, where = tick.decision, iso_from_ns(tick.stamp_ns)
        if decision is None:
            if tick.command is not None:
                _finding(report, f"a command for {where} whose decision is not in the recording")
            continue
        published = len(decision.values) > 0
        if instance is not None and decision.header.frame_id != instance:
            expected = None  # a restarted setpoint node counts again from 0
        instance = decision.header.frame_id
        count = int(decision.heartbeat)
        want = None if expected is None else expected + (1 if published else 0)
        if want is not None and count != want:
            what = f"heartbeat {count} at {where}, {want} expected: a command is missing, extra or out of order"
            if tick.decision_file != file_index and count > want:
                report.gaps.append(f"completeness: {what} (lost while the recorder restarted)")
            else:
                report.failures.append(f"completeness: {what}")
        expected, file_index = count, tick.decision_file
        if published and tick.command is None:
            _finding(
                report, f"the decision of {where} published a command (heartbeat {count}) that is not in the recording"
            )
        elif tick.command is not None and (not published or int(tick.command.heartbeat) != count):
            report.failures.append(
                f"completeness: the command for {where} carries heartbeat {tick.command.heartbeat}, its decision {count}"
            )


def _announced_mode(msg: Any) -> int | None:
    """The mode a /controller/mode message states: ModeState, or the name in a std_msgs/String
    (recordings made before ModeState)."""
    if hasattr(msg, "mode"):
        return int(msg.mode)
    name = str(getattr(msg, "data", ""))
    return int(Mode[name]) if name in Mode.__members__ else None


def _modes(report: AuditReport, recording: Recording, ticks: Sequence[Tick]) -> None:
    announced = {_announced_mode(m.msg) for m in recording.messages if m.topic == topics.MODE}
    in_force = {int(t.decision.mode) for t in ticks if t.decision is not None}
    unannounced = sorted(Mode(m).name for m in in_force - announced)
    if unannounced:
        report.failures.append(
            f"completeness: mode {', '.join(unannounced)} in force but never announced on {topics.MODE}"
        )


def _order(report: AuditReport, recording: Recording) -> None:
    """Within a file the writer numbers its messages upwards, and the messages of one topic come
    in the order they arrived (their log times never go back)."""
    for file in recording.files:
        numbers = [m.sequence for m in file.messages]
        back = next((i for i in range(1, len(numbers)) if numbers[i] <= numbers[i - 1]), None)
        if back is not None:
            report.failures.append(
                f"completeness: {file.name}: message {back} is numbered {numbers[back]} after {numbers[back - 1]}: "
                "reordered or duplicated"
            )
        latest: dict[str, int] = {}
        for i, m in enumerate(file.messages):
            if m.log_time_ns < latest.get(m.topic, m.log_time_ns):
                report.failures.append(
                    f"completeness: {file.name}: message {i} on {m.topic} was logged before the one ahead of it: reordered"
                )
                break
            latest[m.topic] = m.log_time_ns


def _metadata_counts(report: AuditReport, recording: Recording, run_dir: Path) -> None:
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
    held = Counter(m.topic for m in recording.messages) + Counter(recording.undecoded)
    if total != sum(held.values()):
        report.failures.append(
            f"completeness: metadata.yaml counts {total} messages, the recording holds {sum(held.values())}"
        )
    for topic in sorted(set(stated) | set(held)):
        if stated.get(topic, 0) != held.get(topic, 0):
            report.failures.append(
                f"completeness: metadata.yaml counts {stated.get(topic, 0)} messages on {topic}, the recording holds {held.get(topic, 0)}"
            )
