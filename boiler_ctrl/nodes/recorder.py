"""Recorder node (managed): every topic of the graph, as received, into a rosbag2/MCAP recording.

The controller's setup goes in as attachments when the recording opens (the model file as it was
read, the configuration and the catalog), so the recording alone can be audited. Messages are
stored as their CDR bytes under their full names (a recording says which unit it is of); the
chunk in progress is written at the end of each tick (each decision), and with a signing key
every flush also signs the chain of messages (``io.signing``).

A recorder that cannot write (the disk full) does not stop: it says so on /controller/recorded
(``recording`` false, with the reason: the setpoint node holds, so nothing is commanded that is not
recorded), on the console and on /diagnostics, and tries again at the end of every tick; when
writing works again the recording goes on in the next file (``NAME_1.mcap``, ...) from the next
tick's frame, after a gap the audit sees, and says so: the next file begins with the tick that was
in flight when writing failed (its command is never lost) and the mode announced meanwhile. A restarted recorder (``record_append``) that finds the disk full
starts in that state rather than refusing; never is an empty file left.

A message larger than its topic's bound (``MAX_MESSAGE_BYTES``: a thousand times the largest the
graph sends, the run info with its model file aside) is not the graph's: it is not written, and
is counted and said on the console and /diagnostics (at once, then at most every 5 s), so a
participant flooding a topic with huge messages cannot fill the disk at the disk's speed.

Lifecycle: ``configure`` opens the recording and subscribes; ``activate``/``deactivate`` start and
stop writing; ``cleanup`` closes the recording (``metadata.yaml``) and unsubscribes. As for the
setpoint node, the transitions come from outside (run, a launch file, a lifecycle manager, or
the console script's main with ``autostart``).
"""

from __future__ import annotations

import time
from collections import Counter
from pathlib import Path
from typing import Any

from boiler_ctrl_msgs.msg import (
    CommandPath,
    ModeState,
    PlantFrame,
    Prediction,
    RecorderState,
    RunInfo,
    SetpointCommand,
    Solution,
)
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message

from boiler_ctrl.core import topics
from boiler_ctrl.core.errors import BoilerCtrlError, RecordingError
from boiler_ctrl.core.history import iso_from_ns
from boiler_ctrl.core.reasons import ReasonCode
from boiler_ctrl.core.setup import ControllerSetup
from boiler_ctrl.io.recording import FileSummary, OfferedQos, Recorder, RecordingWriteError, run_attachments
from boiler_ctrl.io.signing import load_private_key
from boiler_ctrl.nodes.common import (
    ERROR,
    STATE_QOS,
    TICK_QOS,
    WARN,
    PlantClockSource,
    declare_parameters,
    diagnostics,
    follow_plant_clock,
    now_ns,
    publishers_of,
    run,
    setup_of_params,
)
from boiler_ctrl.nodes.convert import stamp_ns, time_msg

# Every topic of the graph, recorded as received.
RECORDED = (
    (topics.PLANT_FRAME, PlantFrame, topics.PLANT_FRAME_TYPE),
    (topics.READBACK, PlantFrame, topics.PLANT_FRAME_TYPE),
    (topics.PREDICTION, Prediction, topics.PREDICTION_TYPE),
    (topics.SOLUTION, Solution, topics.SOLUTION_TYPE),
    (topics.SETPOINT, SetpointCommand, topics.SETPOINT_TYPE),
    (topics.DECISION, SetpointCommand, topics.SETPOINT_TYPE),
    (topics.RUN_INFO, RunInfo, topics.RUN_INFO_TYPE),
    (topics.MODE, ModeState, topics.MODE_TYPE),
    (topics.COMMAND_PATH, CommandPath, topics.COMMAND_PATH_TYPE),
    (topics.DIAGNOSTICS, DiagnosticArray, "diagnostic_msgs/msg/DiagnosticArray"),
)
STATE_TOPICS = (topics.RUN_INFO, topics.MODE)  # transient local: a late joiner gets the last one
# a tick's messages: the recorder says it is ready only once it hears each of their publishers
TICK_TOPICS = (topics.PLANT_FRAME, topics.PREDICTION, topics.SOLUTION, topics.DECISION, topics.SETPOINT)
CONNECT_POLL_S = 0.05
# bytes (CDR): what the graph sends is at most a few kB a message (a frame of 49 signals 1.6 kB, a
# prediction 4 kB), the run info carries the model file; anything beyond these is not the graph's
MAX_MESSAGE_BYTES = 1 << 20
MAX_RUN_INFO_BYTES = 8 << 20  # the twin's run info, model file and all, is 86 kB
OVERSIZE_SAID_EVERY_S = 5.0  # wall


class RecorderNode(LifecycleNode):
    def __init__(self, setup: ControllerSetup | None = None, **kwargs: Any) -> None:
        super().__init__("recorder", **kwargs)
        self.params = declare_parameters(self, "recorder")
        self.given_setup = setup
        self.plant_clock: PlantClockSource | None = None  # under sim time: /clock, guarded
        self.recorder: Recorder | None = None
        self.raw_subs: list[Any] = []
        self.recorded: Counter[str] = Counter()  # messages written, per relative topic
        self.latest_frame_ns = -1  # the newest frame recorded
        self.latest_decided_ns = -1  # the newest frame whose decision is recorded
        self.published_decisions = 0  # decisions recorded that carry a command
        self.before_clock: list[tuple[str, str, bytes]] = []  # (topic, type, data) until the plant's clock starts
        # a write failed: the reason, what the files hold, the tick in flight then (kept for the next
        # file, so no command goes unrecorded), and what was not recorded since
        self.failure: str = ""
        self.files: list[FileSummary] | None = None
        self.unflushed: list[tuple[str, str, int, bytes]] = []
        self.state_in_outage: dict[str, tuple[str, bytes]] = {}  # the latest mode and run info meanwhile
        self.lost = 0
        self.lost_since_ns = 0
        self.oversize: Counter[str] = Counter()  # messages over their bound, not recorded, per topic
        self.oversize_largest = 0
        self.oversize_said_at = -OVERSIZE_SAID_EVERY_S
        # transitions from outside, as for the setpoint node (``autostart``: nodes.common.run)

    # --- lifecycle ---------------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        params = self.params
        try:
            setup = self.given_setup or setup_of_params(self, params)
            self.signing_key = load_private_key(params["sign_key"]) if params["sign_key"] else None
            self.attachments = run_attachments(setup.model_text, setup.config.document, dict(setup.catalog.document))
            self.run_dir = Path(params["record_dir"])
            self.recorder = Recorder(
                self.run_dir,
                self.attachments,
                now_ns(self),
                append=params["record_append"],
                signing_key=self.signing_key,
                offered_qos=OFFERED_QOS,
            )
        except RecordingWriteError as err:
            if not params["record_append"]:  # a new recording that cannot start: nothing ran yet
                self.get_logger().error(f"configure failed: {err}")
                return TransitionCallbackReturn.FAILURE
            self._failed(str(err), 0)  # a restart on a full disk: hold the graph and keep trying
        except (BoilerCtrlError, OSError) as err:
            self.get_logger().error(f"configure failed: {err}")
            return TransitionCallbackReturn.FAILURE
        # transient local: a setpoint node that joins later still learns whether the recording runs
        self.state_pub = self.create_lifecycle_publisher(RecorderState, topics.RECORDED, STATE_QOS)
        self.diag_pub = self.create_lifecycle_publisher(DiagnosticArray, topics.DIAGNOSTICS, TICK_QOS)
        if self.plant_clock is None:  # once per node: a second configure keeps the first's guard
            self.plant_clock = follow_plant_clock(self, setup, self.diag_pub)
        self.plant_clock.diag_pub = self.diag_pub
        self.tick_subs = []
        for topic, msg_type, type_name in RECORDED:
            qos = _qos_of(topic)
            # recorded under the full name (namespace included): a recording says which unit it is of
            full_name = self.resolve_topic_name(topic)
            sub = self.create_subscription(
                msg_type,
                topic,
                lambda data, r=topic, t=full_name, n=type_name: self._record(r, t, n, data),
                qos,
                raw=True,
            )
            self.raw_subs.append(sub)
            if topic in TICK_TOPICS:
                self.tick_subs.append(sub)
        # wall time: under sim time the plant clock stands still until the first frame
        self.connect_timer = self.create_timer(
            CONNECT_POLL_S, self._on_connect_poll, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )
        return TransitionCallbackReturn.SUCCESS

    def _on_connect_poll(self) -> None:
        """Ready once every tick topic's publisher is matched: a lockstep source sends its first
        frame only then, so no message of the first ticks goes unrecorded."""
        if all(sub.get_publisher_count() >= 1 for sub in self.tick_subs):
            self.destroy_timer(self.connect_timer)
            self._announce(now_ns(self))

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._close()
        # the connect poll first: it reads the subscriptions released below (cleaned up before
        # anything published, it would still fire)
        self.destroy_timer(self.connect_timer)
        for sub in self.raw_subs:
            self.destroy_subscription(sub)
        self.raw_subs, self.tick_subs = [], []
        self.destroy_lifecycle_publisher(self.state_pub)
        self.destroy_lifecycle_publisher(self.diag_pub)
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._close()
        return TransitionCallbackReturn.SUCCESS

    def destroy_node(self) -> None:
        self._close()
        super().destroy_node()

    def _close(self) -> None:
        if self.recorder is not None:
            try:
                self._write_before_clock(0)  # the clock never started: kept at 0 rather than lost
                self.recorder.close()
            except RecordingWriteError as err:
                self.get_logger().error(f"{err}: the recording ends at its last complete tick, without metadata.yaml")
            self.recorder = None

    def settled(self) -> bool:
        """True when the latest frame recorded has its decision recorded, every published
        decision its command, and every solution its prediction: what a clean stop waits for
        before the recording closes."""
        return (
            self.recorder is None
            or bool(self.failure)
            or (
                self.latest_decided_ns >= self.latest_frame_ns
                and self.recorded[topics.SETPOINT] >= self.published_decisions
                and self.recorded[topics.PREDICTION] >= self.recorded[topics.SOLUTION]
            )
        )

    # --- recording ---------------------------------------------------------------------------
    def _record(self, relative: str, topic: str, type_name: str, data: bytes) -> None:
        if self.recorder is None and not self.failure:
            return
        if len(data) > (MAX_RUN_INFO_BYTES if relative == topics.RUN_INFO else MAX_MESSAGE_BYTES):
            self._oversize(topic, len(data))
            return
        end_of_tick = relative == topics.DECISION
        if relative == topics.PLANT_FRAME:
            frame = deserialize_message(data, PlantFrame)
            if self.plant_clock is not None:  # log times follow the clock the frames agree with
                self.plant_clock.frame(stamp_ns(frame.header.stamp))
            self.latest_frame_ns = max(self.latest_frame_ns, stamp_ns(frame.header.stamp))
        elif end_of_tick:
            decision = deserialize_message(data, SetpointCommand)
            self.latest_decided_ns = max(self.latest_decided_ns, stamp_ns(decision.source_stamp))
            self.published_decisions += len(decision.values) > 0
        now = now_ns(self)
        self.recorded[relative] += 1  # (handled: written, or lost while writing fails)
        if self.failure:
            if relative in STATE_TOPICS:
                self.state_in_outage[topic] = (type_name, data)
            # a tick begins with its frame: the recording goes on from a whole tick
            if not (relative == topics.PLANT_FRAME and self._reopen(now)):
                self.lost += 1
                if end_of_tick:
                    self._announce(now)  # not recorded, and said so: the source goes on, the setpoint holds
                return
        assert self.recorder is not None
        if now == 0:  # sim time before the first /clock: logged at the plant's first time instead
            self.before_clock.append((topic, type_name, data))
            return
        try:
            self._write_before_clock(now)
            self.recorder.write(topic, type_name, now, data)
            if end_of_tick:
                self.recorder.flush()  # a crash loses at most the tick in flight
        except RecordingWriteError as err:
            self.files, self.unflushed = self.recorder.files(), self.recorder.unflushed
            self.recorder = None
            self._failed(str(err), now)
        if end_of_tick:
            self._announce(now)

    def _oversize(self, topic: str, size: int) -> None:
        """Not written: said at once, then at most every ``OVERSIZE_SAID_EVERY_S`` with the count."""
        self.oversize[topic] += 1
        self.oversize_largest = max(self.oversize_largest, size)
        if time.monotonic() - self.oversize_said_at < OVERSIZE_SAID_EVERY_S:
            return
        self.oversize_said_at = time.monotonic()
        counts = ", ".join(f"{n} on {t}" for t, n in sorted(self.oversize.items()))
        text = (
            f"messages larger than any of the graph's not recorded: {counts} so far (largest {self.oversize_largest} "
            f"bytes; bounds {MAX_MESSAGE_BYTES}, run info {MAX_RUN_INFO_BYTES}); "
            f"{publishers_of(self, topic)}"
        )
        self.get_logger().warning(text)
        self.diag_pub.publish(diagnostics(self, WARN, text, now_ns(self), not_recorded=sum(self.oversize.values())))

    def _failed(self, reason: str, now: int) -> None:
        """Writing failed: hold the graph (``recording`` false), say so once, try again each tick."""
        self.failure, self.lost, self.lost_since_ns = reason, 0, now
        self.get_logger().error(f"{reason}; the controller holds (no command unrecorded); trying again every tick")
        if hasattr(self, "diag_pub"):
            self.diag_pub.publish(diagnostics(self, ERROR, reason, now, reason_code=int(ReasonCode.RECORDING_FAILED)))

    def _reopen(self, now: int) -> bool:
        """Try to go on in the next file; True when writing works again."""
        try:
            self.recorder = Recorder(
                self.run_dir,
                self.attachments,
                now,
                append=True,
                signing_key=self.signing_key,
                previous=self.files,
                offered_qos=OFFERED_QOS,
            )
        except RecordingWriteError:
            return False
        try:
            for topic, type_name, log_time_ns, data in self.unflushed:  # the tick in flight at the failure
                self.recorder.write(topic, type_name, log_time_ns, data)
            for topic, (type_name, data) in self.state_in_outage.items():  # what a late joiner gets: the mode in force
                self.recorder.write(topic, type_name, now, data)
        except RecordingError:
            return False
        kept, self.unflushed, self.state_in_outage = len(self.unflushed), [], {}
        # 0: writing failed before the plant's clock started (a restart or a start on a full disk)
        since = iso_from_ns(self.lost_since_ns) if self.lost_since_ns else "the start"
        text = (
            f"recording resumed in {self.recorder.path.name} after a write failure ({self.failure}): "
            f"{self.lost} messages not recorded since {since}; the {kept} of the tick in flight then recorded here"
        )
        self.failure, self.files = "", None
        self.get_logger().warning(text)
        self.diag_pub.publish(diagnostics(self, WARN, text, now, not_recorded=self.lost))  # recorded: the gap says why
        return True

    def _announce(self, now: int) -> None:
        """What is on disk now (the newest decided frame): a lockstep source waits for it. While
        writing fails, the decided frame with ``recording`` false: passed, not recorded."""
        recording = self.recorder is not None and not self.failure
        msg = RecorderState(
            messages=self.recorder.message_count if self.recorder is not None else 0,
            recording=recording,
            reason_code=int(ReasonCode.UNSPECIFIED if recording else ReasonCode.RECORDING_FAILED),
            reason="" if recording else self.failure,
        )
        msg.header.stamp = time_msg(now)
        msg.decided_stamp = time_msg(max(self.latest_decided_ns, 0))
        self.state_pub.publish(msg)

    def _write_before_clock(self, log_time_ns: int) -> None:
        if self.recorder is not None:
            waiting, self.before_clock = self.before_clock, []
            for topic, type_name, data in waiting:
                self.recorder.write(topic, type_name, log_time_ns, data)


def _qos_of(topic: str) -> QoSProfile:
    """What the graph's publishers of ``topic`` offer, and so what the recorder subscribes with."""
    return STATE_QOS if topic in STATE_TOPICS else TICK_QOS


def _offered(qos: QoSProfile) -> OfferedQos:
    return OfferedQos(
        int(qos.depth),
        reliable=qos.reliability == ReliabilityPolicy.RELIABLE,
        transient_local=qos.durability == DurabilityPolicy.TRANSIENT_LOCAL,
    )


OFFERED_QOS = {topic: _offered(_qos_of(topic)) for topic, _, _ in RECORDED}  # for metadata.yaml


def main(args: list[str] | None = None) -> int:
    return run(RecorderNode, args)


if __name__ == "__main__":
    import sys

    sys.exit(main())
