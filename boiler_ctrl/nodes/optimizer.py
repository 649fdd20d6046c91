"""Optimizer node: each prediction in, one verified OSQP solution (or a recorded fallback) out.

Transport around the tick's second stage (``core.tick.TickSolver``): it pairs each prediction with
the frame it answers (across processes a prediction can overtake its frame), hands both to the
stage, and publishes its answer. With the controller's key it solves only predictions the
predictor signed, and signs every solution (``core.link_auth``). In mode IDENTIFY, as announced
on /controller/mode, the stage superimposes the designed test moves.
"""

from __future__ import annotations

import os
import time
from collections import OrderedDict
from functools import partial
from typing import Any

import numpy as np
from boiler_ctrl_msgs.msg import ModeState, PlantFrame, Prediction, Solution
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from boiler_ctrl.core import topics
from boiler_ctrl.core.errors import BoilerCtrlError
from boiler_ctrl.core.gate import Mode
from boiler_ctrl.core.link_auth import RefusalTally
from boiler_ctrl.core.qp import QPSolution
from boiler_ctrl.core.reasons import ReasonCode
from boiler_ctrl.core.setup import ControllerSetup
from boiler_ctrl.core.tick import TickSolver
from boiler_ctrl.core.validation import received_input_state
from boiler_ctrl.nodes.common import (
    OK,
    REFUSALS_SAID_EVERY_S,
    STATE_QOS,
    TICK_QOS,
    WARN,
    declare_parameters,
    diagnostics,
    follow_plant_clock,
    guard,
    link_keys,
    now_ns,
    run,
    say_refused,
    setup_of_params,
)
from boiler_ctrl.nodes.convert import msg_to_frame, msg_to_tick_input, solution_to_msg, stamp_ns

FRAMES_KEPT = 8


class OptimizerNode(Node):
    def __init__(
        self, setup: ControllerSetup | None = None, command_key: Ed25519PrivateKey | None = None, **kwargs: Any
    ) -> None:
        """``command_key``: the controller's key (else the ``command_key`` parameter's file): with
        it, only predictions it signed are solved, and every solution is signed."""
        super().__init__("optimizer", **kwargs)
        params = declare_parameters(self, "optimizer")
        self.signer, self.verifier = link_keys(self, command_key, params["command_key"])
        self.refusals = RefusalTally(REFUSALS_SAID_EVERY_S)  # predictions refused as not the predictor's
        self.setup = setup or setup_of_params(self, params)
        self.solver = TickSolver(self.setup)
        self.identifying = False  # mode IDENTIFY, as the setpoint node announces it
        fault = params["solver_fault"]
        self.fault_window = tuple(int(v) for v in fault.split(":")) if fault else None
        self.ticks = 0
        # which optimizer instance answered: a new id in a recording is a restart
        self.instance = f"optimizer pid {os.getpid()} started {time.time_ns()}"
        self.frames: OrderedDict[int, np.ndarray] = OrderedDict()
        self.waiting: OrderedDict[int, Prediction] = OrderedDict()
        self.pub = self.create_publisher(Solution, topics.SOLUTION, TICK_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, TICK_QOS)
        self.plant_clock = follow_plant_clock(self, self.setup, self.diag_pub)
        guarded = partial(guard, self, self.diag_pub)
        self.create_subscription(PlantFrame, topics.PLANT_FRAME, guarded(self.on_frame), TICK_QOS)
        self.create_subscription(Prediction, topics.PREDICTION, guarded(self.on_prediction), TICK_QOS)
        self.create_subscription(ModeState, topics.MODE, guarded(self.on_mode), STATE_QOS)
        # wall time: what a flood of forgeries left unsaid is said when it is due, also after the flood
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(REFUSALS_SAID_EVERY_S / 2, guarded(self._say_refusals), clock=steady)

    def _say_refusals(self) -> None:
        say_refused(self, self.diag_pub, self.refusals.due(time.monotonic()), topics.PREDICTION)

    def destroy_node(self) -> None:
        say_refused(self, self.diag_pub, self.refusals.flush(time.monotonic()), topics.PREDICTION)
        super().destroy_node()

    def on_mode(self, msg: ModeState) -> None:
        self.identifying = msg.mode == Mode.IDENTIFY

    def on_frame(self, msg: PlantFrame) -> None:
        self.plant_clock.frame(stamp_ns(msg.header.stamp))
        try:
            frame = msg_to_frame(self.setup.catalog, msg)
        except BoilerCtrlError:
            return  # the predictor reports the refused frame; here it simply has no values
        self.frames[frame.stamp_ns] = frame.values
        while len(self.frames) > FRAMES_KEPT:
            self.frames.popitem(last=False)
        waiting = self.waiting.pop(frame.stamp_ns, None)
        if waiting is not None:
            self.on_prediction(waiting)

    def on_prediction(self, msg: Prediction) -> None:
        if self.verifier is not None:
            verdict = self.verifier.verify(msg)
            if not verdict.ok:  # never solved, never waits: refused and named
                say_refused(self, self.diag_pub, self.refusals.refused(verdict, time.monotonic()), topics.PREDICTION)
                return
        source = stamp_ns(msg.source_stamp)
        frame = self.frames.get(source)
        if frame is None and msg.valid and source > max(self.frames, default=-1):
            # across processes the prediction can overtake its frame: wait for the frame
            self.waiting[source] = msg
            while len(self.waiting) > FRAMES_KEPT:
                self.waiting.popitem(last=False)
            return
        state, _ = received_input_state(msg.input_state)  # none known: DEGRADED, and refused below
        try:
            tick = msg_to_tick_input(self.setup, msg, frame)
        except BoilerCtrlError as err:
            solution = self.solver.hold(frame, ReasonCode.PREDICTION_REFUSED, str(err))
        else:
            if tick.prediction is not None and tick.frame is not None:
                self._inject_solver_fault()  # counts the ticks the solver sees
            solution = self.solver.solve(tick, self.identifying)
        out = solution_to_msg(self.setup.catalog, solution, source, now_ns(self), state)
        out.header.frame_id = self.instance
        if self.signer is not None:
            out.signature = self.signer.signature(out)
        self.pub.publish(out)
        self._diagnose(solution)

    def _inject_solver_fault(self) -> None:
        """Campaign only: one iteration and no polishing for the configured window of ticks."""
        if self.fault_window is not None:
            start, length = self.fault_window
            controller = self.solver.controller
            if self.ticks == start:
                controller.update_settings(max_iter=1, polishing=False)
            elif self.ticks == start + length:
                controller.update_settings(max_iter=self.setup.config.solver.max_iter, polishing=True)
        self.ticks += 1

    def _diagnose(self, solution: QPSolution) -> None:
        level = OK if solution.accepted else WARN
        message = "solved" if solution.accepted else f"fallback: {solution.reason}"
        self.diag_pub.publish(
            diagnostics(
                self,
                level,
                message,
                now_ns(self),
                status=solution.status.value,
                code=solution.code.name,
                iterations=solution.iterations,
                solve_time_s=f"{solution.solve_time_s:.6f}",
            )
        )


def main(args: list[str] | None = None) -> int:
    return run(OptimizerNode, args)


if __name__ == "__main__":
    import sys

    sys.exit(main())
