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
from boiler_ctrl.core.gate import Mode, SetpointGate
from boiler_ctrl.core.identification import IdentificationSolver
from boiler_ctrl.core.kpis import limit_violations, plant_kpis
from boiler_ctrl.core.model import LinearModelSet
from boiler_ctrl.core.predictor import OnlinePredictor
from boiler_ctrl.core.qp import OsqpController, QPSolution, SolveStatus, TickProblem
from boiler_ctrl.twin.plant import BoilerTwin, TwinParams
from boiler_ctrl.twin.simulate import ticks_for_days

HEARTBEAT_TIMEOUT_TICKS = 2  # the DCS sheds to base control when no command came for this many ticks
SOLVER_GAVE_UP = (SolveStatus.MAX_ITER, SolveStatus.TIME_LIMIT, SolveStatus.SOLVER_ERROR)


class Policy(Protocol):
    """What decides a tick: the frame (and, for the yardstick only, the twin) to a QP solution,
    or None when there is nothing to decide (window filling, unusable frame)."""

    def solve(self, twin: BoilerTwin, stamp_ns: int, frame: np.ndarray, usable: bool) -> QPSolution | None: ...


class ModelPolicy:
    """The controller: learned models, error compensation, OSQP with the validity region."""

    def __init__(self, catalog: Catalog, config: ControllerConfig, model: LinearModelSet) -> None:
        self.predictor = OnlinePredictor(model, catalog, config.compensation_window)
        self.controller = OsqpController(config, catalog, self.predictor.affine.gain, model.validity)

    def solve(self, twin: BoilerTwin, stamp_ns: int, frame: np.ndarray, usable: bool) -> QPSolution | None:
        prediction = self.predictor.observe(stamp_ns, frame, usable)
        if prediction is None:
            return None
        return self.controller.solve(TickProblem(prediction.offset, prediction.u_now, frame, prediction.error_spread))


class IdentifyPolicy:
    """The controller in mode IDENTIFY (``core.identification``), as the optimizer node runs it."""

    def __init__(self, catalog: Catalog, config: ControllerConfig, model: LinearModelSet) -> None:
        self.predictor = OnlinePredictor(model, catalog, config.compensation_window)
        self.solver = IdentificationSolver(config, catalog, self.predictor.affine.gain, model.validity)
        # each tick's compensated affine offset (predicted = gain @ u + offset), as a recording holds it
        self.offsets: dict[int, np.ndarray] = {}

    @property
    def dropped(self) -> int:
        return self.solver.dropped

    def solve(self, twin: BoilerTwin, stamp_ns: int, frame: np.ndarray, usable: bool) -> QPSolution | None:
        prediction = self.predictor.observe(stamp_ns, frame, usable)
        if prediction is None:
            return None
        self.offsets[stamp_ns] = prediction.offset
        problem = TickProblem(prediction.offset, prediction.u_now, frame, prediction.error_spread)
        return self.solver.solve(problem)[0]


@dataclass
class LoopResult:
    stamps_ns: np.ndarray
    frames: np.ndarray  # (ticks, signals)
    online: np.ndarray  # (ticks,) bool
    commands: list[tuple[int, np.ndarray, np.ndarray]] = field(default_factory=list)  # (tick, command, u_now)
    solve_s: list[float] = field(default_factory=list)
    tick_s: list[float] = field(default_factory=list)
    reasons: dict[str, int] = field(default_factory=dict)
    true_o2_pct: np.ndarray | None = None  # (ticks, sides) the process value, without analyser error
    solver_holds: list[int] = field(default_factory=list)  # ticks where OSQP gave up (a hold)


def run_loop(
    catalog: Catalog,
    config: ControllerConfig,
    model: LinearModelSet | None,
    days: float,
    seed: int,
    params: TwinParams | None = None,
    progress: Callable[[int], None] | None = None,
    policy: Policy | None = None,
) -> LoopResult:
    """``days`` on the twin under ``policy`` (default: the controller of ``model``); ``model=None``
    and no policy runs base control only (the baseline)."""
    n = ticks_for_days(catalog, days)
    twin = BoilerTwin(catalog, n, seed, params)
    result = LoopResult(np.zeros(n, dtype=np.int64), np.zeros((n, len(catalog.signals))), np.zeros(n, dtype=bool))
    result.true_o2_pct = np.zeros((n, twin.true_o2_pct.size))
    if policy is None and model is not None:
        policy = ModelPolicy(catalog, config, model)
    gate = SetpointGate(catalog, config.max_move_per_tick, Mode.ON) if policy is not None else None
    u_cols = catalog.columns(catalog.controllables)
    held: np.ndarray | None = None
    since_command = HEARTBEAT_TIMEOUT_TICKS
    for i in range(n):
        if since_command >= HEARTBEAT_TIMEOUT_TICKS:
            held = None  # heartbeat lost: base control
        stamp, frame = twin.step(held)
        result.stamps_ns[i], result.frames[i], result.true_o2_pct[i] = stamp, frame, twin.true_o2_pct
        usable = bool(usable_mask(frame, catalog)[0])
        result.online[i] = usable
        since_command += 1
        if policy is not None and gate is not None:
            start = time.perf_counter()
            solution = policy.solve(twin, stamp, frame, usable)
            reason = "no prediction (window filling or unusable frame)"
            if solution is not None:
                result.solve_s.append(solution.solve_time_s)
                if solution.status in SOLVER_GAVE_UP:
                    result.solver_holds.append(i)
                decision = gate.decide(solution.values, solution.accepted, solution.reason, stamp, stamp, frame[u_cols])
                reason = "published" if decision.publish else decision.reason.split(":")[0]
                if decision.publish and decision.values is not None:
                    held, since_command = decision.values, 0
                    result.commands.append((i, decision.values, frame[u_cols].copy()))
            result.reasons[reason] = result.reasons.get(reason, 0) + 1
            result.tick_s.append(time.perf_counter() - start)
        if progress is not None:
            progress(1)
    return result


def summary(catalog: Catalog, config: ControllerConfig, result: LoopResult, online: np.ndarray) -> dict[str, object]:
    """KPIs over the ``online`` ticks, plus commands outside limits and latency."""
    out: dict[str, object] = dict(plant_kpis(catalog, result.frames[online]))
    if result.commands:
        commands = np.array([c for _, c, _ in result.commands])
        previous = np.array([u for _, _, u in result.commands])
        out["commands"] = len(result.commands)
        out["commands_outside_limits"] = limit_violations(catalog, config.max_move_per_tick, commands, previous)
    if result.tick_s:
        out["tick_latency_p50_ms"] = float(np.percentile(result.tick_s, 50) * 1e3)
        out["tick_latency_p99_ms"] = float(np.percentile(result.tick_s, 99) * 1e3)
        out["tick_reasons"] = dict(result.reasons)
    return out
