"""Optimizer node: each prediction in, one verified OSQP solution (or a recorded fallback) out."""

from __future__ import annotations

import os
import time
from collections import OrderedDict
from pathlib import Path
from typing import Any

import numpy as np
from boiler_ctrl_msgs.msg import ModeState, PlantFrame, Prediction, Solution
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node

from boiler_ctrl.core import topics
from boiler_ctrl.core.config import load_config
from boiler_ctrl.core.errors import BoilerCtrlError
from boiler_ctrl.core.gate import Mode
from boiler_ctrl.core.identification import IdentificationSolver
from boiler_ctrl.core.model import load_model
from boiler_ctrl.core.predictor import AffineModel
from boiler_ctrl.core.qp import OsqpController, QPSolution, SolveStatus, TickProblem
from boiler_ctrl.nodes.common import (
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
from boiler_ctrl.nodes.convert import msg_to_frame, msg_to_prediction, solution_to_msg, stamp_ns

FRAMES_KEPT = 8


class OptimizerNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("optimizer", **kwargs)
        params = declare_parameters(self, "optimizer")
        model_path = params["model"]
        if not model_path:
            raise BoilerCtrlError("optimizer: parameter 'model' is required")
        self.catalog = catalog_of(params)
        self.config = load_config(self.catalog, params["config"] or None)
        model = load_model(Path(model_path), self.catalog)
        gain = AffineModel(model, self.catalog).gain
        self.controller = OsqpController(self.config, self.catalog, gain, model.validity)
        self.identification = IdentificationSolver(self.config, self.catalog, gain, model.validity)
        self.identifying = False  # mode IDENTIFY, as the setpoint node announces it
        self.u_cols = self.catalog.columns(self.catalog.controllables)
        fault = params["solver_fault"]
        self.fault_window = tuple(int(v) for v in fault.split(":")) if fault else None
        self.ticks = 0
        # which optimizer instance answered: a new id in a recording is a restart
        self.instance = f"optimizer pid {os.getpid()} started {time.time_ns()}"
        self.frames: OrderedDict[int, np.ndarray] = OrderedDict()
        self.waiting: OrderedDict[int, Prediction] = OrderedDict()
        self.pub = self.create_publisher(Solution, topics.SOLUTION, TICK_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, TICK_QOS)
        self.create_subscription(PlantFrame, topics.PLANT_FRAME, self.on_frame, TICK_QOS)
        self.create_subscription(Prediction, topics.PREDICTION, self.on_prediction, TICK_QOS)
        self.create_subscription(ModeState, topics.MODE, self.on_mode, STATE_QOS)

    def on_mode(self, msg: ModeState) -> None:
        self.identifying = msg.mode == Mode.IDENTIFY

    def on_frame(self, msg: PlantFrame) -> None:
        try:
            frame = msg_to_frame(self.catalog, msg)
        except BoilerCtrlError:
            return  # the predictor reports the refused frame; here it simply has no values
        self.frames[frame.stamp_ns] = frame.values
        while len(self.frames) > FRAMES_KEPT:
            self.frames.popitem(last=False)
        waiting = self.waiting.pop(frame.stamp_ns, None)
        if waiting is not None:
            self.on_prediction(waiting)

    def on_prediction(self, msg: Prediction) -> None:
        source = stamp_ns(msg.source_stamp)
        frame = self.frames.get(source)
        if frame is None and msg.valid and source > max(self.frames, default=-1):
            # across processes the prediction can overtake its frame: wait for the frame
            self.waiting[source] = msg
            while len(self.waiting) > FRAMES_KEPT:
                self.waiting.popitem(last=False)
            return
        if frame is None:
            reason = msg.reason if not msg.valid else "no frame for the prediction's stamp"
            self._fallback(source, SolveStatus.INVALID_INPUT, f"no prediction: {reason}", None, msg.input_state)
            return
        u_now = frame[self.u_cols]
        if not msg.valid:
            self._fallback(source, SolveStatus.INVALID_INPUT, f"no prediction: {msg.reason}", u_now, msg.input_state)
            return
        self._inject_solver_fault()
        try:
            prediction = msg_to_prediction(self.catalog, msg, u_now)
            problem = TickProblem(prediction.offset, u_now, frame, prediction.error_spread)
            test_move = None
            if self.identifying:
                solution, test_move = self.identification.solve(problem)
            else:
                solution = self.controller.solve(problem)
        except BoilerCtrlError as err:
            self._fallback(source, SolveStatus.INVALID_INPUT, f"prediction refused: {err}", u_now, msg.input_state)
            return
        out = solution_to_msg(self.catalog, solution, source, now_ns(self))
        out.header.frame_id = self.instance
        out.input_state = msg.input_state
        out.test_move = [] if test_move is None else [float(v) for v in test_move]
        self.pub.publish(out)
        self._diagnose(solution)

    def _inject_solver_fault(self) -> None:
        """Campaign only: one iteration and no polishing for the configured window of ticks."""
        if self.fault_window is not None:
            start, length = self.fault_window
            if self.ticks == start:
                self.controller.update_settings(max_iter=1, polishing=False)
            elif self.ticks == start + length:
                solver = self.config.solver
                self.controller.update_settings(max_iter=solver.max_iter, polishing=True)
        self.ticks += 1

    def _fallback(
        self, source: int, status: SolveStatus, reason: str, u_now: np.ndarray | None = None, input_state: int = 1
    ) -> None:
        values = u_now if u_now is not None else np.full(len(self.catalog.controllables), np.nan)
        solution = QPSolution(values, False, status, "not solved", float("nan"), 0, 0.0, reason)
        msg = solution_to_msg(self.catalog, solution, source, now_ns(self))
        msg.header.frame_id = self.instance
        msg.input_state = int(input_state)
        self.pub.publish(msg)
        self._diagnose(solution)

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
                iterations=solution.iterations,
                solve_time_s=f"{solution.solve_time_s:.6f}",
            )
        )


def main(args: list[str] | None = None) -> int:
    return run(OptimizerNode, args)


if __name__ == "__main__":
    import sys

    sys.exit(main())
