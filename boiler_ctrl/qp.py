"""The per-tick quadratic program (paper eq. 1) and its OSQP solver.

Decision variables ``x = [d, s]``: the move of each controllable for the next tick in units of its
move limit (``u = u_now + max_move * d``, so every variable is of order one and ADMM converges in
few iterations), and one slack per output-limit row, so predicted-output limits are soft (penalised heavily) while bounds,
move limits and sums are hard. With a linear model the gain matrix is constant, so the QP's
matrices are fixed at set-up; each tick only ``q``, ``l`` and ``u`` change (OSQP ``update``).

Every candidate is checked after the solve: clipped to the bounds/move box, sums repaired within
that box, then verified to 1e-9. Anything that does not pass becomes a fallback: hold the current
values (publish nothing new), with the reason.
"""

from __future__ import annotations

import enum
import math
import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from boiler_ctrl.catalog import Catalog
from boiler_ctrl.config import ControllerConfig, Direction
from boiler_ctrl.errors import ConfigError
from boiler_ctrl.model import ValidityRegion

CHECK_TOL = 1e-9
SLACK_LINEAR = 1e3
SLACK_QUADRATIC = 1e3
INACCURATE_RESIDUAL_MAX = 1e-5


class SolveStatus(enum.Enum):
    SOLVED = "solved"
    SOLVED_INACCURATE = "solved_inaccurate"
    INFEASIBLE = "infeasible"
    MAX_ITER = "max_iter"
    TIME_LIMIT = "time_limit"
    INVALID_INPUT = "invalid_input"
    CHECK_FAILED = "check_failed"
    SOLVER_ERROR = "solver_error"


@dataclass(frozen=True)
class QPSolution:
    """One tick's answer. ``values`` are the verified optimum when ``accepted``, else ``u_now``."""

    values: np.ndarray
    accepted: bool
    status: SolveStatus
    solver_status: str
    objective: float
    iterations: int
    solve_time_s: float
    reason: str
    notes: tuple[str, ...] = ()


@dataclass(frozen=True)
class TickProblem:
    """What changes per tick: the predictor's offset (compensated), the current values, the frame."""

    offset: np.ndarray  # (targets,)
    u_now: np.ndarray  # (controllables,)
    frame: np.ndarray  # (signals,) catalog order, for equals_signal sums


@dataclass(frozen=True)
class SumRow:
    """One sum over controllables: from the configuration (equal to a signal, or a band around the
    current sum), or from the model's validity region (the range of sums it was identified on)."""

    group: str
    members: tuple[int, ...]
    equals_signal: str | None = None
    band_fraction: float | None = None
    validity: tuple[float, float] | None = None


@dataclass(frozen=True)
class TickBounds:
    """This tick's hard limits: the bounds/move box and the allowed range of each sum."""

    box_lo: np.ndarray
    box_hi: np.ndarray
    sum_ranges: tuple[tuple[float, float], ...]
    notes: tuple[str, ...]


def objective_value(config: ControllerConfig, predicted: np.ndarray, u: np.ndarray, u_now: np.ndarray) -> float:
    """The paper's objective (as configured) at predicted targets ``predicted`` and controllables ``u``."""
    total = 0.0
    for b in config.balance:
        p = predicted[b.targets,]
        d = p - p.mean()
        total += b.weight * float(d @ d) / (p.size * b.scale**2)
    for lv in config.level:
        sign = -1.0 if lv.direction is Direction.MAXIMIZE else 1.0
        total += sign * lv.weight * float(predicted[lv.targets,].mean()) / lv.scale
    moves = config.max_move_per_tick
    live = moves > 0
    total += config.move_suppression * float(np.sum(((u[live] - u_now[live]) / moves[live]) ** 2))
    return total


class QPBuilder:
    """Fixed structure of the QP for one model gain and configuration.

    Args:
        gain: (targets, controllables), constant for a linear model.
    Raises:
        ConfigError: the gain does not fit the catalog.
    """

    def __init__(
        self, config: ControllerConfig, catalog: Catalog, gain: np.ndarray, validity: ValidityRegion | None = None
    ) -> None:
        n_y, n_u = len(catalog.targets), len(catalog.controllables)
        if gain.shape != (n_y, n_u):
            raise ConfigError(f"gain has shape {gain.shape}, catalog needs ({n_y}, {n_u})")
        self.config, self.catalog, self.gain = config, catalog, np.asarray(gain, dtype=float)
        self.n_u, self.n_y = n_u, n_y
        self.lower, self.upper = catalog.controllable_lower, catalog.controllable_upper
        # the model is trusted only where it was identified: its validity box (never forcing a move)
        self.valid_lower = self.lower if validity is None else np.maximum(self.lower, validity.lower)
        self.valid_upper = self.upper if validity is None else np.minimum(self.upper, validity.upper)
        self.sum_rows = [SumRow(s.group, s.members, s.equals_signal, s.band_fraction) for s in config.sums]
        fixed = {s.group for s in config.sums if s.equals_signal is not None}
        if validity is not None:
            for group, (low, high) in validity.group_sums.items():
                if group not in fixed and group in catalog.groups:
                    members = tuple(catalog.controllables.index(m) for m in catalog.groups[group].members)
                    self.sum_rows.append(SumRow(group, members, validity=(low, high)))
        self.moves = config.max_move_per_tick
        hessian = np.zeros((n_u, n_u))
        self.offset_to_q = np.zeros((n_u, n_y))  # q += offset_to_q @ offset
        self.q_const = np.zeros(n_u)
        for b in config.balance:
            idx = list(b.targets)
            n = len(idx)
            centre = np.eye(n) - np.ones((n, n)) / n
            g = self.gain[idx]
            scale = b.weight / (n * b.scale**2)
            hessian += 2.0 * scale * g.T @ centre @ g
            self.offset_to_q[:, idx] += 2.0 * scale * g.T @ centre
        for lv in config.level:
            idx = list(lv.targets)
            sign = -1.0 if lv.direction is Direction.MAXIMIZE else 1.0
            self.q_const += sign * lv.weight / (len(idx) * lv.scale) * self.gain[idx].sum(axis=0)
        live = self.moves > 0
        self.move_weight = np.zeros(n_u)
        self.move_weight[live] = config.move_suppression / self.moves[live] ** 2
        hessian += 2.0 * np.diag(self.move_weight)
        self.outputs = config.outputs
        n_s = len(self.outputs)
        self.n_s = n_s
        self.hessian = (hessian + hessian.T) / 2.0
        self.var_scale = np.where(self.moves > 0, self.moves, 1.0)
        var_scale = self.var_scale
        p_full = np.zeros((n_u + n_s, n_u + n_s))
        p_full[:n_u, :n_u] = var_scale[:, None] * self.hessian * var_scale[None, :]
        p_full[n_u:, n_u:] = 2.0 * SLACK_QUADRATIC * np.eye(n_s)
        self.P = sp.csc_matrix(np.triu(p_full))
        rows = [np.hstack([np.eye(n_u), np.zeros((n_u, n_s))]), np.hstack([np.zeros((n_s, n_u)), np.eye(n_s)])]
        for sr in self.sum_rows:
            row = np.zeros((1, n_u + n_s))
            row[0, list(sr.members)] = var_scale[list(sr.members)]
            rows.append(row)
        for j, out in enumerate(self.outputs):
            hi_row = np.zeros((1, n_u + n_s))
            hi_row[0, :n_u], hi_row[0, n_u + j] = self.gain[out.target] * var_scale, -1.0
            lo_row = hi_row.copy()
            lo_row[0, n_u + j] = 1.0
            rows += [hi_row, lo_row]
        self.A = sp.csc_matrix(np.vstack(rows))
        # the only frame values the QP reads besides the controllables: the signals sums follow
        self.frame_cols_used = np.array(
            [catalog.index[sr.equals_signal] for sr in self.sum_rows if sr.equals_signal], dtype=np.intp
        )
        n_sums = len(self.sum_rows)
        self.sum_matrix = np.zeros((n_sums, n_u))
        for i, sr in enumerate(self.sum_rows):
            self.sum_matrix[i, list(sr.members)] = 1.0
        self.out_targets = np.array([o.target for o in self.outputs], dtype=np.intp)
        self.out_lower = np.array([o.lower for o in self.outputs])
        self.out_upper = np.array([o.upper for o in self.outputs])
        m = self.A.shape[0]
        self._q = np.concatenate([np.zeros(n_u), np.full(n_s, SLACK_LINEAR)])
        self._lo = np.concatenate([np.zeros(n_u + n_s), np.zeros(n_sums), np.full(2 * n_s, -np.inf)])
        self._hi = np.concatenate([np.zeros(n_u), np.full(n_s, np.inf), np.zeros(n_sums), np.full(2 * n_s, np.inf)])
        assert self._lo.size == m == self._hi.size

    def box(self, u_now: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Bounds and validity box intersected with the move limits around ``u_now``. Outside the
        validity box a value may stay where it is or move back, never further out."""
        lower = np.maximum(self.lower, np.minimum(self.valid_lower, u_now))
        upper = np.minimum(self.upper, np.maximum(self.valid_upper, u_now))
        return np.maximum(lower, u_now - self.moves), np.minimum(upper, u_now + self.moves)

    def bounds(self, problem: TickProblem) -> TickBounds:
        """The box, and per sum constraint the allowed ``[low, high]`` brought inside what the box can reach."""
        box_lo, box_hi = self.box(problem.u_now)
        ranges, notes = [], []
        for s in self.sum_rows:
            idx = list(s.members)
            reach_lo, reach_hi = float(box_lo[idx].sum()), float(box_hi[idx].sum())
            current = float(problem.u_now[idx].sum())
            if s.equals_signal is not None:
                low = high = float(problem.frame[self.catalog.index[s.equals_signal]])
            elif s.band_fraction is not None:
                low, high = current * (1 - s.band_fraction), current * (1 + s.band_fraction)
            else:
                assert s.validity is not None
                low, high = min(s.validity[0], current), max(s.validity[1], current)
            clipped_lo, clipped_hi = min(max(low, reach_lo), reach_hi), max(min(high, reach_hi), reach_lo)
            if s.equals_signal is not None and clipped_lo != low:
                notes.append(
                    f"sum of {s.group} brought to {clipped_lo:.6g} by move limits ({s.equals_signal} asks {low:.6g})"
                )
            ranges.append((clipped_lo, clipped_hi))
        return TickBounds(box_lo, box_hi, tuple(ranges), tuple(notes))

    def vectors(self, problem: TickProblem, limits: TickBounds) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``q``, ``l``, ``u`` of this tick in the normalised variables."""
        u0, scale, n_u, n_s = problem.u_now, self.var_scale, self.n_u, self.n_s
        q = self._q
        q[:n_u] = scale * (
            self.hessian @ u0 + self.offset_to_q @ problem.offset + self.q_const - 2.0 * self.move_weight * u0
        )
        lo, hi = self._lo, self._hi
        lo[:n_u] = (limits.box_lo - u0) / scale
        hi[:n_u] = (limits.box_hi - u0) / scale
        k = n_u + n_s
        n_sums = len(self.sum_rows)
        if n_sums:
            sums_now = self.sum_matrix @ u0
            ranges = np.asarray(limits.sum_ranges)
            lo[k : k + n_sums] = ranges[:, 0] - sums_now
            hi[k : k + n_sums] = ranges[:, 1] - sums_now
        if n_s:
            c = problem.offset[self.out_targets] + self.gain[self.out_targets] @ u0
            hi[k + n_sums :: 2] = self.out_upper - c
            lo[k + n_sums + 1 :: 2] = self.out_lower - c
        return q.copy(), lo.copy(), hi.copy()

    def repair_and_check(
        self, u: np.ndarray, problem: TickProblem, limits: TickBounds
    ) -> tuple[np.ndarray | None, str]:
        """Clip into the box, restore sums within it, verify to CHECK_TOL. Returns (u, "") or (None, why)."""
        box_lo, box_hi = limits.box_lo, limits.box_hi
        if np.any(box_lo > box_hi + CHECK_TOL):
            bad = self.catalog.controllables[int(np.argmax(box_lo - box_hi))]
            return None, f"{bad}: current value is outside its bounds by more than one move"
        u = np.clip(u, box_lo, box_hi)
        for s, (low, high) in zip(self.sum_rows, limits.sum_ranges, strict=True):
            idx = np.array(s.members)
            total = float(u[idx].sum())
            want = min(max(total, low), high)
            residual = want - total
            if residual != 0.0:
                room = (box_hi[idx] - u[idx]) if residual > 0 else (u[idx] - box_lo[idx])
                if room.sum() < abs(residual) - CHECK_TOL:
                    return None, f"sum of {s.group} cannot reach {want:.6g} inside the move limits"
                u[idx] = np.clip(u[idx] + residual * room / max(room.sum(), 1e-300), box_lo[idx], box_hi[idx])
        why = self.verify(u, problem, limits)
        return (u, "") if not why else (None, why)

    def verify(self, u: np.ndarray, problem: TickProblem, limits: TickBounds) -> str:
        """Empty string when ``u`` satisfies bounds, move limits and sums to CHECK_TOL; else what fails."""
        if not np.isfinite(u).all():
            return "non-finite value"
        names = self.catalog.controllables
        for k in np.flatnonzero((u < self.lower - CHECK_TOL) | (u > self.upper + CHECK_TOL)):
            return f"{names[k]} = {u[k]:.6g} outside bounds [{self.lower[k]:g}, {self.upper[k]:g}]"
        for k in np.flatnonzero(np.abs(u - problem.u_now) > self.moves + CHECK_TOL):
            return f"{names[k]} moves {u[k] - problem.u_now[k]:+.6g}, limit {self.moves[k]:g}"
        for s, (low, high) in zip(self.sum_rows, limits.sum_ranges, strict=True):
            total = float(u[list(s.members)].sum())
            if total < low - CHECK_TOL * max(1.0, abs(low)) or total > high + CHECK_TOL * max(1.0, abs(high)):
                return f"sum of {s.group} = {total:.10g} outside [{low:.10g}, {high:.10g}]"
        return ""


_OSQP_STATUS = {
    1: SolveStatus.SOLVED,
    2: SolveStatus.SOLVED_INACCURATE,
    3: SolveStatus.INFEASIBLE,
    4: SolveStatus.INFEASIBLE,
    5: SolveStatus.INFEASIBLE,
    6: SolveStatus.INFEASIBLE,
    7: SolveStatus.MAX_ITER,
    8: SolveStatus.TIME_LIMIT,
}


class OsqpController:
    """OSQP set up once; each :meth:`solve` updates the vectors, warm-starts and checks the result."""

    def __init__(
        self,
        config: ControllerConfig,
        catalog: Catalog,
        gain: np.ndarray,
        validity: ValidityRegion | None = None,
        *,
        warm_start: bool = True,
    ) -> None:
        import osqp

        self.builder = QPBuilder(config, catalog, gain, validity)
        self.config = config
        b = self.builder
        n = b.n_u + b.n_s
        self._solver = osqp.OSQP()
        self._solver.setup(
            b.P,
            np.zeros(n),
            b.A,
            np.full(b.A.shape[0], -np.inf),
            np.full(b.A.shape[0], np.inf),
            verbose=False,
            polishing=True,
            warm_starting=warm_start,
            max_iter=config.solver.max_iter,
            time_limit=config.solver.time_limit_s,
            eps_abs=config.solver.eps_abs,
            eps_rel=config.solver.eps_rel,
            rho=config.solver.rho,
            check_termination=config.solver.check_termination,
        )

    def update_settings(self, **settings: float) -> None:
        self._solver.update_settings(**settings)

    def solve(self, problem: TickProblem) -> QPSolution:
        start = time.perf_counter()
        b = self.builder
        hold = np.array(problem.u_now, dtype=float)

        def fallback(status: SolveStatus, solver_status: str, reason: str, iterations: int = 0) -> QPSolution:
            return QPSolution(
                hold, False, status, solver_status, math.nan, iterations, time.perf_counter() - start, reason
            )

        if not (
            np.isfinite(problem.offset).all()
            and np.isfinite(problem.u_now).all()
            and np.isfinite(problem.frame[b.frame_cols_used]).all()
        ):
            return fallback(
                SolveStatus.INVALID_INPUT, "not solved", "non-finite prediction offset, current values or sum target"
            )
        limits = b.bounds(problem)
        notes = list(limits.notes)
        q, lo, hi = b.vectors(problem, limits)
        if np.any(lo > hi):
            return fallback(
                SolveStatus.INFEASIBLE,
                "not solved",
                "bounds and move limits leave no room: " + b.repair_and_check(hold.copy(), problem, limits)[1],
            )
        try:
            self._solver.update(q=q, l=lo, u=hi)
            result = self._solver.solve(raise_error=False)
        except (ValueError, RuntimeError) as err:
            return fallback(SolveStatus.SOLVER_ERROR, "error", f"OSQP raised {type(err).__name__}: {err}")
        info = result.info
        status = _OSQP_STATUS.get(int(info.status_val), SolveStatus.SOLVER_ERROR)
        iterations = int(info.iter)
        if status is SolveStatus.SOLVED_INACCURATE and not (info.prim_res <= INACCURATE_RESIDUAL_MAX):
            return fallback(
                status, str(info.status), f"solved inaccurately, primal residual {info.prim_res:.2e}", iterations
            )
        if status not in (SolveStatus.SOLVED, SolveStatus.SOLVED_INACCURATE) or result.x is None:
            return fallback(status, str(info.status), f"OSQP: {info.status}", iterations)
        candidate, why = b.repair_and_check(
            problem.u_now + b.var_scale * np.asarray(result.x[: b.n_u]), problem, limits
        )
        if candidate is None:
            return fallback(
                SolveStatus.CHECK_FAILED, str(info.status), f"solution failed the final check: {why}", iterations
            )
        slack = np.asarray(result.x[b.n_u :])
        if slack.size and slack.max() > 1e-6:
            worst = int(np.argmax(slack))
            notes.append(
                f"output limit on {self.builder.catalog.targets[b.outputs[worst].target]} softened by {slack[worst]:.3g}"
            )
        predicted = b.gain @ candidate + problem.offset
        return QPSolution(
            values=candidate,
            accepted=True,
            status=status,
            solver_status=str(info.status),
            objective=objective_value(self.config, predicted, candidate, problem.u_now),
            iterations=iterations,
            solve_time_s=time.perf_counter() - start,
            reason="; ".join(notes),
            notes=tuple(notes),
        )
