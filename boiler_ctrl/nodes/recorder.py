"""Recorder node (managed): every topic of the graph, as received, into a rosbag2/MCAP recording.

The controller's setup goes in as attachments when the recording opens (the model file as it was
read, the configuration and the catalog), so the recording alone can be audited. Messages are
stored as their CDR bytes under their full names (a recording says which unit it is of); the
chunk in progress is written at the end of each tick (each decision), and with a signing key
every flush also signs the chain of messages (``io.signing``).

Lifecycle: ``configure`` opens the recording and subscribes; ``activate``/``deactivate`` start and
stop writing; ``cleanup`` closes the recording (``metadata.yaml``) and unsubscribes.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

from boiler_ctrl_msgs.msg import ModeState, PlantFrame, Prediction, RecorderState, RunInfo, SetpointCommand, Solution
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message

from boiler_ctrl.core import topics
from boiler_ctrl.core.errors import BoilerCtrlError
from boiler_ctrl.core.setup import ControllerSetup
from boiler_ctrl.io.recording import OfferedQos, Recorder, run_attachments
from boiler_ctrl.io.signing import load_private_key
from boiler_ctrl.nodes.common import STATE_QOS, TICK_QOS, declare_parameters, now_ns, run, setup_of_params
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
    (topics.DIAGNOSTICS, DiagnosticArray, "diagnostic_msgs/msg/DiagnosticArray"),
)
STATE_TOPICS = (topics.RUN_INFO, topics.MODE)  # transient local: a late joiner gets the last one
# a tick's messages: the recorder says it is ready only once it hears each of their publishers
TICK_TOPICS = (topics.PLANT_FRAME, topics.PREDICTION, topics.SOLUTION, topics.DECISION, topics.SETPOINT)
CONNECT_POLL_S = 0.05


class RecorderNode(LifecycleNode):
    def __init__(self, setup: ControllerSetup | None = None, **kwargs: Any) -> None:
        super().__init__("recorder", **kwargs)
        self.params = declare_parameters(self, "recorder")
        self.given_setup = setup
        self.recorder: Recorder | None = None
        self.raw_subs: list[Any] = []
        self.recorded: Counter[str] = Counter()  # messages written, per relative topic
        self.latest_frame_ns = -1  # the newest frame recorded
        self.latest_decided_ns = -1  # the newest frame whose decision is recorded
        self.published_decisions = 0  # decisions recorded that carry a command
        self.before_clock: list[tuple[str, str, bytes]] = []  # (topic, type, data) until the plant's clock starts
        if self.params["autostart"]:
            if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
                raise BoilerCtrlError("recorder: configure failed (see the log above)")
            self.trigger_activate()

    # --- lifecycle ---------------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        params = self.params
        try:
            setup = self.given_setup or setup_of_params(self, params)
            key = load_private_key(params["sign_key"]) if params["sign_key"] else None
            attachments = run_attachments(setup.model_text, setup.config.document, dict(setup.catalog.document))
            self.recorder = Recorder(
                Path(params["record_dir"]),
                attachments,
                now_ns(self),
                append=params["record_append"],
                signing_key=key,
                offered_qos={topic: _offered(_qos_of(topic)) for topic, _, _ in RECORDED},
            )
        except (BoilerCtrlError, OSError) as err:
            self.get_logger().error(f"configure failed: {err}")
            return TransitionCallbackReturn.FAILURE
        self.state_pub = self.create_lifecycle_publisher(RecorderState, topics.RECORDED, TICK_QOS)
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
        if self.recorder is not None and all(sub.get_publisher_count() >= 1 for sub in self.tick_subs):
            self.destroy_timer(self.connect_timer)
            self._announce(now_ns(self))

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._close()
        for sub in self.raw_subs:
            self.destroy_subscription(sub)
        self.raw_subs = []
        self.destroy_lifecycle_publisher(self.state_pub)
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._close()
        return TransitionCallbackReturn.SUCCESS

    def destroy_node(self) -> None:
        self._close()
        super().destroy_node()

    def _close(self) -> None:
        if self.recorder is not None:
            self._write_before_clock(0)  # the clock never started: kept at 0 rather than lost
            self.recorder.close()
            self.recorder = None

    def settled(self) -> bool:
        """True when the latest frame recorded has its decision recorded, every published
        decision its command, and every solution its prediction: what a clean stop waits for
        before the recording closes."""
        return self.recorder is None or (
            self.latest_decided_ns >= self.latest_frame_ns
            and self.recorded[topics.SETPOINT] >= self.published_decisions
            and self.recorded[topics.PREDICTION] >= self.recorded[topics.SOLUTION]
        )

    # --- recording ---------------------------------------------------------------------------
    def _record(self, relative: str, topic: str, type_name: str, data: bytes) -> None:
        if self.recorder is None:
            return
        self.recorded[relative] += 1
        end_of_tick = relative == topics.DECISION
        if relative == topics.PLANT_FRAME:
            frame = deserialize_message(data, PlantFrame)
            self.latest_frame_ns = max(self.latest_frame_ns, stamp_ns(frame.header.stamp))
        elif end_of_tick:
            decision = deserialize_message(data, SetpointCommand)
            self.latest_decided_ns = max(self.latest_decided_ns, stamp_ns(decision.source_stamp))
            self.published_decisions += len(decision.values) > 0
        now = now_ns(self)
        if now == 0:  # sim time before the first /clock: logged at the plant's first time instead
            self.before_clock.append((topic, type_name, data))
            return
        self._write_before_clock(now)
        self.recorder.write(topic, type_name, now, data)
        if end_of_tick:
            self.recorder.flush()  # a crash loses at most the tick in flight
            self._announce(now)

    def _announce(self, now: int) -> None:
        """What is on disk now (the newest decided frame): a lockstep source waits for it."""
        assert self.recorder is not None
        msg = RecorderState(messages=self.recorder.message_count, recording=True)
        msg.header.stamp = time_msg(now)
        msg.decided_stamp = time_msg(max(self.latest_decided_ns, 0))
        self.state_pub.publish(msg)

    def _write_before_clock(self, log_time_ns: int) -> None:
        if self.recorder is not None:
            for topic, type_name, data in self.before_clock:
                self.recorder.write(topic, type_name, log_time_ns, data)
        self.before_clock = []


def _qos_of(topic: str) -> QoSProfile:
    """What the graph's publishers of ``topic`` offer, and so what the recorder subscribes with."""
    return STATE_QOS if topic in STATE_TOPICS else TICK_QOS


def _offered(qos: QoSProfile) -> OfferedQos:
    return OfferedQos(
        int(qos.depth),
        reliable=qos.reliability == ReliabilityPolicy.RELIABLE,
        transient_local=qos.durability == DurabilityPolicy.TRANSIENT_LOCAL,
    )


def main(args: list[str] | None = None) -> int:
    return run(RecorderNode, args)


if __name__ == "__main__":
    import sys

    sys.exit(main())
