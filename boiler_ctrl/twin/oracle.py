"""The yardstick: the controller's own QP, driven by the twin's true local gains.

Each tick the twin is copied and probed (hold, and one small move per controllable); the one-tick
responses give the gain of the targets to the controllables at this operating point, and the hold
response the offset, both in process values (the analysers' error is not foreseen). The QP is the configured one (objective, bounds, move limits, sums, output
limits) without a validity region: what the paper's formulation could reach with a perfect local
model. Only a twin allows this; it measures how much a learned model leaves on the table.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from boiler_ctrl.core.catalog import Catalog
from boiler_ctrl.core.config import ControllerConfig
from boiler_ctrl.core.margins import LimitTracker
from boiler_ctrl.core.qp import OsqpController, QPSolution, SolveStatus, TickProblem
from boiler_ctrl.core.reasons import ReasonCode
from boiler_ctrl.core.tick import InputCheck, Observation, ReceivedFrame
from boiler_ctrl.core.validation import InputState
from boiler_ctrl.twin.plants import Plant

PROBE_FRACTION = 0.25  # of each controllable's move limit


def true_gains(twin: Plant, catalog: Catalog, u_now: np.ndarray, step: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(gain (targets, controllables), targets at hold (targets,)) for the twin's next tick, in
    process values (no analyser error: the yardstick knows the plant, not the next tick's noise),
    from copies: ``twin`` itself does not move. ``step`` (controllables,) is each probe's move."""
    y_cols = catalog.columns(catalog.targets)

    def respond(u: np.ndarray) -> np.ndarray:
        probe = twin.copy()
        probe.step(u)
        return np.asarray(probe.process_values[y_cols])

    held = respond(u_now)
    gain = np.zeros((len(catalog.targets), len(catalog.controllables)))
    for j in range(len(catalog.controllables)):
        moved = u_now.copy()
        moved[j] += step[j]
        gain[:, j] = (respond(moved) - held) / step[j]
    return gain, held


class OraclePolicy:
    """Solves each tick with the true local gains (no validity region), after the same input
    checks as the controller (a frame the controller would refuse is not solved either)."""

    def __init__(self, catalog: Catalog, config: ControllerConfig) -> None:
        self.catalog, self.config = catalog, config
        self.step = PROBE_FRACTION * config.move_limits
        self.u_cols, self.y_cols = catalog.columns(catalog.controllables), catalog.columns(catalog.targets)
        self.input = InputCheck(catalog, config.inputs)
        # a permit's rolling window, as the controller holds it; no margins: it knows the plant
        self.windows = LimitTracker(config, np.zeros(len(catalog.targets)))

    def observe(self, frame: ReceivedFrame) -> Observation:
        observation = self.input.check(frame)
        self.windows.observe(observation.values[self.y_cols], None)
        return observation

    def solve(self, twin: Plant, observation: Observation) -> QPSolution:
        u_now = observation.values[self.u_cols]
        if observation.input_state is not InputState.GOOD or twin.tick >= twin.n_ticks:
            return QPSolution.hold(u_now, SolveStatus.INVALID_INPUT, ReasonCode.NO_PREDICTION, observation.reason)
        gain, held = true_gains(twin, self.catalog, u_now, self.step)
        controller = OsqpController(self.catalog, self.config, gain, None)
        windows = self.windows.context(np.zeros(len(self.y_cols)))
        no_margin = np.zeros(len(self.y_cols))
        limits = replace(windows, margin_low=no_margin, margin_high=no_margin)
        return controller.solve(TickProblem(held - gain @ u_now, u_now, observation.values, limits))
