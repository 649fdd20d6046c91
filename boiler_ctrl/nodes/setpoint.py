"""Setpoint node (managed): the final gate before the DCS, with its heartbeat, mode and watchdog.

Transport around the tick's third stage (``core.gate.SetpointGate``): each Solution, with the
latest frame's controllables and the DCS's freshest read-back, becomes a gate input; the
decision goes out on /controller/decision every tick, and as a command on /controller/setpoint
in the commanding modes (ON, IDENTIFY) only. The mode is announced on /controller/mode on every
change and can be requested on /controller/set_mode.

Lifecycle: ``configure`` loads the setup and creates publishers, subscriptions and the service;
``activate`` starts deciding; ``deactivate`` stops every command (the DCS keeps its base
control); ``cleanup`` releases what ``configure`` made. The recording is the recorder node's.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
from boiler_ctrl_msgs.msg import ModeState, PlantFrame, SetpointCommand, Solution
from boiler_ctrl_msgs.srv import SetMode
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from boiler_ctrl.core import topics
from boiler_ctrl.core.errors import BoilerCtrlError
from boiler_ctrl.core.gate import COMMANDING, Mode, Readback, SetpointGate
from boiler_ctrl.core.reasons import ReasonCode
from boiler_ctrl.core.setup import ControllerSetup
from boiler_ctrl.nodes.common import (
    ERROR,
    OK,
    STATE_QOS,
    TICK_QOS,
    WARN,
    declare_parameters,
    diagnostics,
    now_ns,
    run,
    setup_of_params,
)
from boiler_ctrl.nodes.convert import decision_to_msg, msg_to_frame, msg_to_gate_input, msg_to_readback, time_msg


class SetpointNode(LifecycleNode):
    def __init__(self, setup: ControllerSetup | None = None, **kwargs: Any) -> None:
        super().__init__("setpoint", **kwargs)
        self.params = declare_parameters(self, "setpoint")
        self.given_setup = setup
        self.initial_mode, self.autostart = self.params["mode"], self.params["autostart"]
        self.watchdog_s, self.hold_ticks = self.params["watchdog_s"], self.params["command_hold_ticks"]
        self.stats_file = self.params["stats_file"]
        # which setpoint instance decided: a new id in a recording is a restart (the heartbeat begins again)
        self.instance = f"setpoint pid {os.getpid()} started {time.time_ns()}"
        self.gate: SetpointGate | None = None
        self.active = False
        self.latest_frame_ns = -1
        self.u_now: np.ndarray | None = None
        self.readback: Readback | None = None
        self.published_mode: Mode | None = None
        self.ticks, self.commands = self._served_before()
        self.decisions = 0  # published on /controller/decision by this instance
        self.latest_decided_ns = -1
        if self.autostart:
            if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
                raise BoilerCtrlError("setpoint: configure failed (see the log above)")
            self.trigger_activate()

    def _served_before(self) -> tuple[int, int]:
        """A restarted node goes on counting where the one before it stopped (its stats file)."""
        try:
            previous = json.loads(Path(self.stats_file).read_text()) if self.stats_file else {}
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
            self.setup = self.given_setup or setup_of_params(self, self.params)
            mode = Mode[str(self.initial_mode).upper()]
            if mode is Mode.HOLD:
                raise BoilerCtrlError("mode HOLD cannot be requested")
        except (BoilerCtrlError, KeyError) as err:
            self.get_logger().error(f"configure failed: {err}")
            return TransitionCallbackReturn.FAILURE
        self.gate = SetpointGate(self.setup.limits, self.setup.catalog.tick_s, mode, self.hold_ticks)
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
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = True
        result = super().on_activate(state)
        self._publish_mode(ReasonCode.ACTIVATED, ReasonCode.ACTIVATED.text)
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        for sub in (self.frame_sub, self.solution_sub, self.readback_sub):
            self.destroy_subscription(sub)
        self.destroy_timer(self.watchdog)
        self.destroy_service(self.mode_srv)
        for pub in (self.command_pub, self.decision_pub, self.mode_pub, self.diag_pub):
            self.destroy_lifecycle_publisher(pub)
        self.gate = None
        return TransitionCallbackReturn.SUCCESS

    def destroy_node(self) -> None:
        self._write_stats()
        super().destroy_node()

    def settled(self) -> bool:
        """True when the latest frame has its decision: what a clean stop waits for, once the
        source has stopped."""
        return self.latest_decided_ns >= self.latest_frame_ns

    # --- callbacks ---------------------------------------------------------------------------
    def on_frame(self, msg: PlantFrame) -> None:
        try:
            frame = msg_to_frame(self.setup.catalog, msg)
        except BoilerCtrlError:
            return
        if frame.stamp_ns >= self.latest_frame_ns:  # a late, older frame is not the plant's present
            self.latest_frame_ns = frame.stamp_ns
            self.u_now = frame.values[self.setup.u_cols]

    def on_readback(self, msg: PlantFrame) -> None:
        try:
            readback = msg_to_readback(self.setup.catalog, msg)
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
        if not self.active or self.gate is None:
            return
        catalog = self.setup.catalog
        tick = msg_to_gate_input(catalog, msg, self.latest_frame_ns, self.u_now, self.readback)
        decision = self.gate.decide(tick)
        if self.gate.mode is Mode.HOLD:
            self._publish_mode(self.gate.hold_code, self.gate.hold_reason)
        else:
            self._publish_mode(ReasonCode.INPUTS_GOOD, ReasonCode.INPUTS_GOOD.text)
        now = now_ns(self)
        out = decision_to_msg(catalog, decision, tick.answers_ns, now)
        out.header.frame_id = self.instance
        if decision.publish:
            self.command_pub.publish(out)
            self.commands += 1
        self.decision_pub.publish(out)
        self.decisions += 1
        self.latest_decided_ns = max(self.latest_decided_ns, tick.answers_ns)
        self._publish_diagnostics(decision.publish, decision.reason, decision.heartbeat, msg, now)
        self.ticks += 1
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
        self._publish_mode(
            ReasonCode.OPERATOR_REQUEST, f"requested by {request.requested_by or 'an operator'}: {response.message}"
        )
        return response

    def _publish_mode(self, code: ReasonCode, reason: str) -> None:
        """On every change of mode (and at activation): the mode is what this topic says it is."""
        if self.gate is None or self.published_mode is self.gate.mode:
            return
        self.published_mode = self.gate.mode
        msg = ModeState(mode=int(self.gate.mode), name=self.gate.mode.name, reason=reason, reason_code=int(code))
        msg.header.stamp = time_msg(now_ns(self))
        msg.header.frame_id = self.instance  # an activation names the instance that decides from here on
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
