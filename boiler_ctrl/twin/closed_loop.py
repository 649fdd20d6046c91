"""Closed loop on the twin without ROS: the same core the node graph runs, tick for tick.

Used for the baseline of every closed-loop comparison (same disturbance seed, base control only),
as the reference the graph's behaviour is checked against, and with the true-gain policy
(``twin.oracle``) as the yardstick of ``bench control``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from boiler_ctrl.core.catalog import Catalog
from boiler_ctrl.core.config import ControllerConfig
from boiler_ctrl.core.features import usable_mask
from boiler_ctrl.core.gate import GateInput, Mode, SetpointGate
from boiler_ctrl.core.kpis import kpi_definitions, plant_kpis
from boiler_ctrl.core.qp import QPSolution
from boiler_ctrl.core.reasons import SOLVER_GAVE_UP, ReasonCode
from boiler_ctrl.core.setup import ControllerSetup, limits_of
from boiler_ctrl.core.tick import Observation, Observer, ReceivedFrame, TickInput, TickSolver
from boiler_ctrl.twin.plants import Plant

HEARTBEAT_TIMEOUT_TICKS = 2  # the DCS sheds to base control when no command came for this many ticks
NOT_SOLVED = (ReasonCode.NO_PREDICTION, ReasonCode.NO_FRAME)  # a hold without a solve


class Policy(Protocol):
    """What decides a tick, in the tick's stages: a frame to an observation (validation, and a
    prediction where there is a model), the observation (and, for the yardstick only, the twin)
    to a solution, a hold with its reason when there is nothing to solve."""

    def observe(self, frame: ReceivedFrame) -> Observation: ...

    def solve(self, twin: Plant, observation: Observation) -> QPSolution: ...


class ModelPolicy:
    """The controller: the tick's stages 1 and 2 as the predictor and optimizer nodes run them
    (in mode IDENTIFY with ``identifying``: the test moves superimposed)."""

    def __init__(self, setup: ControllerSetup, identifying: bool = False) -> None:
        self.observer = Observer(setup)
        self.solver = TickSolver(setup)
        self.identifying = identifying
        # each tick's compensated affine offset (predicted = gain @ u + offset), as a recording holds it
        self.offsets: dict[int, np.ndarray] = {}

    @property
    def dropped(self) -> int:
        """Ticks whose test move was dropped (mode IDENTIFY)."""
        return self.solver.identification.dropped

    def observe(self, frame: ReceivedFrame) -> Observation:
        observation = self.observer.observe(frame)
        if observation.prediction is not None:
            self.offsets[observation.stamp_ns] = observation.prediction.offset
        return observation

    def solve(self, twin: Plant, observation: Observation) -> QPSolution:
        tick = TickInput(
            observation.stamp_ns,
            observation.values,
            observation.prediction,
            observation.input_state,
            observation.code,
            observation.reason,
        )
        return self.solver.solve(tick, self.identifying)


@dataclass
class LoopResult:
    stamps_ns: np.ndarray
    frames: np.ndarray  # (ticks, signals)
    online: np.ndarray  # (ticks,) bool
    commands: list[tuple[int, np.ndarray, np.ndarray]] = field(default_factory=list)  # (tick, command, u_now)
    solve_s: list[float] = field(default_factory=list)
    tick_s: list[float] = field(default_factory=list)
    reasons: dict[ReasonCode, int] = field(default_factory=dict)  # decisions by code
    true_o2_pct: np.ndarray | None = None  # (ticks, sides) the process value, without analyser error
    true_targets: np.ndarray | None = None  # (ticks, targets) the process values of the targets
    solver_holds: list[int] = field(default_factory=list)  # ticks where OSQP gave up (a hold)


def run_loop(
    catalog: Catalog,
    config: ControllerConfig,
    plant: Plant,
    policy: Policy | None = None,
    progress: Callable[[int], None] | None = None,
) -> LoopResult:
    """Every tick of ``plant`` under ``policy`` in mode ON, through the same stages as the graph
    (validation and shedding included) and the same gate; no policy runs base control only (the
    baseline)."""
    n, twin = plant.n_ticks, plant
    result = LoopResult(np.zeros(n, dtype=np.int64), np.zeros((n, len(catalog.signals))), np.zeros(n, dtype=bool))
    result.true_o2_pct = np.zeros((n, twin.true_o2_pct.size))
    result.true_targets = np.zeros((n, len(catalog.targets)))
    y_cols = catalog.columns(catalog.targets)
    gate = SetpointGate(limits_of(catalog, config), catalog.tick_s, Mode.ON)
    u_cols = catalog.columns(catalog.controllables)
    held: np.ndarray | None = None
    since_command = HEARTBEAT_TIMEOUT_TICKS
    for i in range(n):
        if since_command >= HEARTBEAT_TIMEOUT_TICKS:
            held = None  # heartbeat lost: base control
        stamp, frame = twin.step(held)
        result.stamps_ns[i], result.frames[i], result.true_o2_pct[i] = stamp, frame, twin.true_o2_pct
        result.true_targets[i] = twin.process_values[y_cols]
        result.online[i] = bool(usable_mask(frame, catalog)[0])
        since_command += 1
        if policy is not None:
            start = time.perf_counter()
            observation = policy.observe(ReceivedFrame(stamp, catalog.names, frame))
            solution = policy.solve(twin, observation)
            if solution.code not in NOT_SOLVED:
                result.solve_s.append(solution.solve_time_s)
            if solution.code in SOLVER_GAVE_UP:
                result.solver_holds.append(i)
            decision = gate.decide(
                GateInput(
                    stamp,
                    solution.values,
                    solution.accepted,
                    solution.code,
                    solution.reason,
                    stamp,
                    frame[u_cols],
                    input_state=observation.input_state,
                )
            )
            if decision.publish and decision.values is not None:
                held, since_command = decision.values, 0
                result.commands.append((i, decision.values, frame[u_cols].copy()))
            result.reasons[decision.code] = result.reasons.get(decision.code, 0) + 1
            result.tick_s.append(time.perf_counter() - start)
        if progress is not None:
            progress(1)
    return result


def summary(catalog: Catalog, config: ControllerConfig, result: LoopResult, online: np.ndarray) -> dict[str, object]:
    """KPIs over the ``online`` ticks, plus commands outside limits and latency."""
    out: dict[str, object] = dict(plant_kpis(kpi_definitions(catalog, config), result.frames[online]))
    if result.commands:
        commands = np.array([c for _, c, _ in result.commands])
        previous = np.array([u for _, _, u in result.commands])
        out["commands"] = len(result.commands)
        out["commands_outside_limits"] = limits_of(catalog, config).violating_rows(commands, previous)
    if result.tick_s:
        out["tick_latency_p50_ms"] = float(np.percentile(result.tick_s, 50) * 1e3)
        out["tick_latency_p99_ms"] = float(np.percentile(result.tick_s, 99) * 1e3)
        out["tick_reasons"] = {code.name: count for code, count in result.reasons.items()}
    return out
