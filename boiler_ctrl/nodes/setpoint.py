"""Setpoint node (managed): the final gate before the DCS, the heartbeat, diagnostics, the recorder.

Lifecycle: ``configure`` loads the catalog and configuration, opens the recording and creates the
publishers; ``activate`` starts deciding; ``deactivate`` stops every command (the DCS keeps its
base control); ``cleanup`` closes the recording. Commands go out on /controller/setpoint only in
mode ON; every tick's decision, with its reason, goes out on /controller/decision.
"""

from __future__ import annotations

import json
import os
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
from boiler_ctrl_msgs.msg import ModeState, PlantFrame, Prediction, RunInfo, SetpointCommand, Solution
from boiler_ctrl_msgs.srv import SetMode
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from boiler_ctrl.core import topics
from boiler_ctrl.core.config import load_config
from boiler_ctrl.core.errors import BoilerCtrlError
from boiler_ctrl.core.gate import COMMANDING, Mode, Readback, SetpointGate
from boiler_ctrl.io.recording import Recorder, run_attachments
from boiler_ctrl.io.signing import load_private_key
from boiler_ctrl.nodes.common import (
    ERROR,
    OK,
    STATE_QOS,
    TICK_QOS,
    WARN,
    catalog_of,
    declare_parameters,
    diagnostics,
    now_ns,
    run,
)
from boiler_ctrl.nodes.convert import decision_to_msg, msg_to_frame, msg_to_readback, stamp_ns, time_msg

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


class SetpointNode(LifecycleNode):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("setpoint", **kwargs)
        self.params = declare_parameters(self, "setpoint")
        self.model_path, self.record_dir = self.params["model"], self.params["record_dir"]
        self.initial_mode, self.autostart = self.params["mode"], self.params["autostart"]
        self.watchdog_s, self.hold_ticks = self.params["watchdog_s"], self.params["command_hold_ticks"]
        self.record_append, self.stats_file = self.params["record_append"], self.params["stats_file"]
        self.sign_key = self.params["sign_key"]
        # which setpoint instance decided: a new id in a recording is a restart (the heartbeat begins again)
        self.instance = f"setpoint pid {os.getpid()} started {time.time_ns()}"
        self.recorder: Recorder | None = None
        self.gate: SetpointGate | None = None
        self.active = False
        self.latest_frame_ns = -1
        self.u_now: np.ndarray | None = None
        self.readback: Readback | None = None
        self.published_mode: tuple[Mode, str] | None = None
        self.ticks, self.commands = self._served_before()
        # what this node took in and sent out, and what its recorder has written, per relative topic
        self.handled: Counter[str] = Counter()
        self.recorded: Counter[str] = Counter()
        self.latest_decided_ns = -1
        self.before_clock: list[tuple[str, str, bytes]] = []  # (topic, type, data) recorded at time 0
        if self.autostart:
            if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
                raise BoilerCtrlError("setpoint: configure failed (see the log above)")
            self.trigger_activate()

    def _served_before(self) -> tuple[int, int]:
        """A restarted node goes on counting where the one before it stopped."""
        try:
            previous = json.loads(Path(self.stats_file).read_text()) if self.stats_file and self.record_append else {}
            return int(previous.get("ticks", 0)), int(previous.get("commands", 0))
        except (OSError, ValueError):
            return 0, 0

    def _write_stats(self) -> None:
        if self.stats_file:
            tmp = Path(f"{self.stats_file}.partial")
            tmp.write_text(json.dumps({"ticks": self.ticks, "commands": self.commands}))
            tmp.replace(self.stats_file)

    # --- lifecycle ---------------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self.catalog = catalog_of(self.params)
            self.config = load_config(self.catalog, self.params["config"] or None)
            mode = Mode[str(self.initial_mode).upper()]
            if mode is Mode.HOLD:
                raise BoilerCtrlError("mode HOLD cannot be requested")
            if self.record_dir:
                model_text = Path(self.model_path).read_text(encoding="utf-8") if self.model_path else "{}"
                attachments = run_attachments(model_text, self.config.document, dict(self.catalog.document))
                key = load_private_key(self.sign_key) if self.sign_key else None
                self.recorder = Recorder(
                    Path(self.record_dir), attachments, now_ns(self), append=self.record_append, signing_key=key
                )
        except (BoilerCtrlError, KeyError, OSError) as err:
            self.get_logger().error(f"configure failed: {err}")
            return TransitionCallbackReturn.FAILURE
        self.gate = SetpointGate(self.catalog, self.config.max_move_per_tick, mode, self.hold_ticks)
        self.u_cols = self.catalog.columns(self.catalog.controllables)
        self.command_pub = self.create_lifecycle_publisher(SetpointCommand, topics.SETPOINT, TICK_QOS)
        self.decision_pub = self.create_lifecycle_publisher(SetpointCommand, topics.DECISION, TICK_QOS)
        self.mode_pub = self.create_lifecycle_publisher(ModeState, topics.MODE, STATE_QOS)
        self.diag_pub = self.create_lifecycle_publisher(DiagnosticArray, topics.DIAGNOSTICS, TICK_QOS)
        self.frame_sub = self.create_subscription(PlantFrame, topics.PLANT_FRAME, self.on_frame, TICK_QOS)
        self.solution_sub = self.create_subscription(Solution, topics.SOLUTION, self.on_solution, TICK_QOS)
        self.readback_sub = self.create_subscription(PlantFrame, topics.READBACK, self.on_readback, TICK_QOS)
        self.mode_srv = self.create_service(SetMode, topics.SET_MODE, self.on_set_mode)
        self.last_solution_ns = now_ns(self)
        self.watchdog = self.create_timer(min(self.watchdog_s / 4, 10.0), self.on_watchdog)
        self.raw_subs = []
        if self.recorder is not None:
            for topic, msg_type, type_name in RECORDED:
                qos = STATE_QOS if topic in (topics.RUN_INFO, topics.MODE) else TICK_QOS
                # recorded under the full name (namespace included): a recording says which unit it is of
                full_name = self.resolve_topic_name(topic)
                self.raw_subs.append(
                    self.create_subscription(
                        msg_type,
                        topic,
                        lambda data, r=topic, t=full_name, n=type_name: self._record(r, t, n, data),
                        qos,
                        raw=True,
                    )
                )
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = True
        result = super().on_activate(state)
        self._publish_mode("at activation")
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._close_recorder()
        for sub in [self.frame_sub, self.solution_sub, self.readback_sub, *self.raw_subs]:
            self.destroy_subscription(sub)
        self.destroy_timer(self.watchdog)
        self.raw_subs = []
        self.destroy_service(self.mode_srv)
        for pub in (self.command_pub, self.decision_pub, self.mode_pub, self.diag_pub):
            self.destroy_lifecycle_publisher(pub)
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._close_recorder()
        return TransitionCallbackReturn.SUCCESS

    def destroy_node(self) -> None:
        self._close_recorder()
        self._write_stats()
        super().destroy_node()

    def _close_recorder(self) -> None:
        if self.recorder is not None:
            self._write_before_clock(0)  # the clock never started: kept at 0 rather than lost
            self.recorder.close()
            self.recorder = None

    def settled(self) -> bool:
        """True when the latest frame has its decision and the recorder has written everything
        this node took in or sent out (and a prediction for each solution): what a clean stop
        waits for, once the source has stopped, before the recording closes."""
        if self.recorder is None:
            return True
        return (
            self.latest_decided_ns >= self.latest_frame_ns
            and all(self.recorded[topic] >= count for topic, count in self.handled.items())
            and self.recorded[topics.PREDICTION] >= self.recorded[topics.SOLUTION]
        )

    # --- callbacks ---------------------------------------------------------------------------
    def _record(self, relative: str, topic: str, type_name: str, data: bytes) -> None:
        if self.recorder is None:
            return
        self.recorded[relative] += 1
        now = now_ns(self)
        if now == 0:  # sim time before the first /clock: logged at the plant's first time instead
            self.before_clock.append((topic, type_name, data))
            return
        self._write_before_clock(now)
        self.recorder.write(topic, type_name, now, data)

    def _write_before_clock(self, log_time_ns: int) -> None:
        if self.recorder is not None:
            for topic, type_name, data in self.before_clock:
                self.recorder.write(topic, type_name, log_time_ns, data)
        self.before_clock = []

    def on_frame(self, msg: PlantFrame) -> None:
        self.handled[topics.PLANT_FRAME] += 1
        try:
            frame = msg_to_frame(self.catalog, msg)
        except BoilerCtrlError:
            return
        if frame.stamp_ns >= self.latest_frame_ns:  # a late, older frame is not the plant's present
            self.latest_frame_ns = frame.stamp_ns
            self.u_now = frame.values[self.u_cols]

    def on_readback(self, msg: PlantFrame) -> None:
        try:
            readback = msg_to_readback(self.catalog, msg)
        except BoilerCtrlError:
            return
        if self.readback is None or readback.stamp_ns >= self.readback.stamp_ns:
            self.readback = readback

    def on_watchdog(self) -> None:
        """The heartbeat only counts published commands, so it has stopped already when solutions
        stop; this says so on /diagnostics, once per watchdog period."""
        silent_s = (now_ns(self) - self.last_solution_ns) / 1e9
        if self.active and silent_s > self.watchdog_s:
            message = f"no fresh solution for {silent_s:.0f} s; no commands, heartbeat stopped"
            self.diag_pub.publish(diagnostics(self, ERROR, message, now_ns(self)))

    def on_solution(self, msg: Solution) -> None:
        self.last_solution_ns = now_ns(self)
        self.handled[topics.SOLUTION] += 1
        if not self.active or self.gate is None:
            return
        source = stamp_ns(msg.source_stamp)
        values = np.asarray(msg.values, dtype=float)
        # shed on bad critical input; resume only when the predictor says the input is good again
        if msg.input_state == Prediction.INPUT_SHED:
            self.gate.shed(msg.reason.removeprefix("no prediction: "))
        elif msg.input_state == Prediction.INPUT_GOOD:
            self.gate.resume()
        self._publish_mode(self.gate.hold_reason or "inputs good again")
        if self.u_now is None or tuple(msg.names) != self.catalog.controllables:
            decision = self.gate.decide(
                values, False, "no frame seen yet or names differ", source, self.latest_frame_ns, values
            )
        else:
            decision = self.gate.decide(
                values, bool(msg.accepted), msg.reason, source, self.latest_frame_ns, self.u_now, self.readback
            )
        now = now_ns(self)
        out = decision_to_msg(self.catalog, decision, source, now)
        out.header.frame_id = self.instance
        if decision.publish:
            self.command_pub.publish(out)
            self.commands += 1
            self.handled[topics.SETPOINT] += 1
        self.decision_pub.publish(out)
        self.handled[topics.DECISION] += 1
        self.latest_decided_ns = max(self.latest_decided_ns, source)
        self._publish_diagnostics(decision.publish, decision.reason, decision.heartbeat, msg, now)
        self.ticks += 1
        if self.recorder is not None:
            self.recorder.flush()
        if self.ticks % 10 == 0:
            self._write_stats()

    def on_set_mode(self, request: SetMode.Request, response: SetMode.Response) -> SetMode.Response:
        assert self.gate is not None
        try:
            mode = Mode(request.mode)
        except ValueError:
            response.accepted, response.message = False, f"unknown mode {request.mode}"
        else:
            response.accepted, response.message = self.gate.request_mode(mode)
        response.mode = int(self.gate.mode)
        self.get_logger().info(f"mode request {request.mode} by {request.requested_by!r}: {response.message}")
        self._publish_mode(f"requested by {request.requested_by or 'an operator'}: {response.message}")
        return response

    def _publish_mode(self, reason: str) -> None:
        """On every change of mode (and at activation): the mode is what this topic says it is."""
        if self.gate is None or (self.published_mode is not None and self.published_mode[0] is self.gate.mode):
            return
        self.published_mode = (self.gate.mode, reason)
        msg = ModeState(mode=int(self.gate.mode), name=self.gate.mode.name, reason=reason)
        msg.header.stamp = time_msg(now_ns(self))
        self.mode_pub.publish(msg)
        self.get_logger().info(f"mode {self.gate.mode.name}: {reason}")

    def _publish_diagnostics(self, published: bool, reason: str, heartbeat: int, solution: Solution, now: int) -> None:
        assert self.gate is not None
        level = OK if published or self.gate.mode not in COMMANDING else WARN
        self.diag_pub.publish(
            diagnostics(
                self,
                level,
                reason,
                now,
                mode=self.gate.mode.name,
                heartbeat=heartbeat,
                solver_status=solution.status,
                solve_time_s=f"{solution.solve_time_s:.6f}",
            )
        )


def main(args: list[str] | None = None) -> int:
    return run(SetpointNode, args)


if __name__ == "__main__":
    import sys

    sys.exit(main())
