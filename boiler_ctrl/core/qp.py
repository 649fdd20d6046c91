"""The per-tick quadratic program (paper eq. 1) and its OSQP solver.

Decision variables ``x = [d, s]``: the move of each controllable for the next tick in units of its
move limit (``u = u_now + max_move * d``, so every variable is of order one), and one slack per
limited output, so predicted-output limits are soft (penalised heavily) while bounds, move limits
and sums are hard. With a linear model the gain matrix is constant, so the QP's matrices are fixed
at set-up; each tick only ``q``, ``l`` and ``u`` change (OSQP ``update``).

A polished OSQP point is accepted as optimal when its duality gap certifies it; otherwise ADMM is
refined once. Every candidate is then clipped to the bounds/move box, sums repaired within that
box, and verified to 1e-9. Anything that does not pass becomes a fallback: hold the current values
(publish nothing new), with the reason.
"""

from __future__ import annotations

import enum
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import osqp
import scipy.sparse as sp
from osqp import OSQPException, SolverStatus

from boiler_ctrl.core.catalog import Catalog
from boiler_ctrl.core.config import ControllerConfig, Direction
from boiler_ctrl.core.errors import ConfigError
from boiler_ctrl.core.margins import LimitContext
from boiler_ctrl.core.model import ValidityRegion
from boiler_ctrl.core.predictor import AffinePrediction
from boiler_ctrl.core.reasons import ReasonCode, reason_text
from boiler_ctrl.core.setup import LIMIT_TOL, ControllableLimits, ControllerSetup, limits_of

SLACK_LINEAR = 1e3
SLACK_QUADRATIC = 1e3
INACCURATE_RESIDUAL_MAX = 1e-5
RESCALED_ITER_FACTOR = 4  # the last pass's iteration budget, in max_iter (rare: a few ms)
CERT_RESIDUAL = 1e-7  # primal and dual residual a certified point must meet (normalised units)


class SolveStatus(enum.Enum):
    """What became of the solve (the ``status`` text of a Solution message)."""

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
    """One tick's answer. ``values`` are the verified optimum when ``accepted``, else ``u_now``
    (NaN when even the current values are unknown). ``code`` says why (OPTIMUM when accepted);
    ``test_move`` is mode IDENTIFY's designed move (None otherwise)."""

    values: np.ndarray
    accepted: bool
    status: SolveStatus
    solver_status: str
    objective: float
    iterations: int
    solve_time_s: float
    code: ReasonCode
    reason: str
    notes: tuple[str, ...] = ()
    optimality_gap: float = math.inf  # certified bound on the distance from the optimum; inf: not certified
    test_move: np.ndarray | None = None

    @classmethod
    def hold(
        cls,
        u_now: np.ndarray,
        status: SolveStatus,
        code: ReasonCode,
        detail: str = "",
        *,
        solver_status: str = "not solved",
        iterations: int = 0,
        solve_time_s: float = 0.0,
    ) -> QPSolution:
        """A fallback: hold the current values, with the reason."""
        values = np.array(u_now, dtype=float)
        return cls(
            values, False, status, solver_status, math.nan, iterations, solve_time_s, code, reason_text(code, detail)
        )


@dataclass(frozen=True)
class TickProblem:
    """What changes per tick: the predictor's offset (compensated), the current values, the frame."""

    offset: np.ndarray  # (targets,)
    u_now: np.ndarray  # (controllables,)
    frame: np.ndarray  # (signals,) catalog order, for equals_signal sums
    limits: LimitContext | None = None  # margins and rolling windows of the output limits; None: none

    @classmethod
    def of(cls, prediction: AffinePrediction, frame: np.ndarray) -> TickProblem:
        """The tick a prediction poses, with the frame it answers."""
        return cls(prediction.offset, prediction.u_now, frame, prediction.limits)

    @classmethod
    def limits_only(cls, setup: ControllerSetup, frame: np.ndarray) -> TickProblem:
        """A frame's limits without a prediction (bounds, move limits and sums depend on the frame
        alone): what a command is checked against when its prediction is not at hand."""
        return cls(np.zeros(len(setup.catalog.targets)), frame[setup.u_cols], frame)


@dataclass(frozen=True)
class SumRow:
    """One sum over a group of controllables, with every range that applies to it: equal to a
    signal (the master's demand), a band around the current sum, and the range of sums the model
    was identified on. One row per group, because two parallel rows on one sum are degenerate
    constraints and make OSQP's polishing fail."""

    group: str
    members: tuple[int, ...]
    equals_signal: str | None = None
    band_fraction: float | None = None
    validity: tuple[float, float] | None = None


@dataclass(frozen=True)
class TickBounds:
    """This tick's hard limits: the bounds/move box and the allowed range of each sum (arrays in
    ``QPBuilder.sum_rows`` order, engineering units)."""

    box_lo: np.ndarray
    box_hi: np.ndarray
    sum_lo: np.ndarray
    sum_hi: np.ndarray
    sum_reach: tuple[tuple[float, float], ...]  # per sum row, the lowest and highest sum the box allows
    notes: tuple[str, ...]


def objective_value(
    config: ControllerConfig, limits: ControllableLimits, predicted: np.ndarray, u: np.ndarray, u_now: np.ndarray
) -> float:
    """The paper's objective (as configured) at predicted targets ``predicted`` and controllables ``u``."""
    total = 0.0
    for b in config.balance:
        p = predicted[b.targets,]
        d = p - p.mean()
        total += b.weight * float(d @ d) / (p.size * b.scale**2)
    for lv in config.level:
        sign = -1.0 if lv.direction is Direction.MAXIMIZE else 1.0
        total += sign * lv.weight * float(predicted[lv.targets,].mean()) / lv.scale
    total += config.move_suppression * float(np.sum(((u - u_now) / limits.move_scale) ** 2))
    return total


class QPBuilder:
    """Fixed structure of the QP for one model gain and configuration.

    Constraint rows, in order: one per controllable (its move box), one per slack (``s >= 0``),
    one per sum group, one per finite side of each limited output (``g @ d - s <= upper - c`` or
    ``g @ d + s >= lower - c``). Sides a row cannot reach are given to OSQP as infinite, so no row
    duplicates what the box already enforces.

    Args:
        gain: (targets, controllables), constant for a linear model.
    Raises:
        ConfigError: the gain does not fit the catalog.
    """

    def __init__(
        self, catalog: Catalog, config: ControllerConfig, gain: np.ndarray, validity: ValidityRegion | None = None
    ) -> None:
        n_y, n_u = len(catalog.targets), len(catalog.controllables)
        if gain.shape != (n_y, n_u):
            raise ConfigError(f"gain has shape {gain.shape}, catalog needs ({n_y}, {n_u})")
        self.config, self.catalog, self.gain = config, catalog, np.asarray(gain, dtype=float)
        self.limits = limits_of(catalog, config)
        self.n_u, self.n_y = n_u, n_y
        self.lower, self.upper = self.limits.lower, self.limits.upper
        # the model is trusted only where it was identified: its validity box (never forcing a move)
        self.valid_lower = self.lower if validity is None else np.maximum(self.lower, validity.lower)
        self.valid_upper = self.upper if validity is None else np.minimum(self.upper, validity.upper)
        self.sum_rows = _sum_rows(catalog, config, validity)
        self.moves = self.limits.max_move
        self.var_scale = self.limits.move_scale
        self._objective_terms()
        self._output_rows()
        self._sum_arrays()
        scale, n_s, n_sums = self.var_scale, self.n_s, len(self.sum_rows)
        p_full = np.zeros((n_u + n_s, n_u + n_s))
        p_full[:n_u, :n_u] = scale[:, None] * self.hessian * scale[None, :]
        p_full[n_u:, n_u:] = 2.0 * SLACK_QUADRATIC * np.eye(n_s)
        self.P = sp.csc_matrix(np.triu(p_full))
        out_rows = np.zeros((len(self.out_row_target), n_u + n_s))
        out_rows[:, :n_u] = self.gain[self.out_row_target] * scale
        out_rows[np.arange(len(self.out_row_target)), n_u + self.out_row_slack] = self.out_row_sign
        self.A = sp.csc_matrix(
            np.vstack([np.eye(n_u + n_s), np.hstack([self.sum_matrix * scale, np.zeros((n_sums, n_s))]), out_rows])
        )
        # one product per tick, tick_map @ [u_now; offset] + tick_const, gives the linear term q
        # (normalised), each output row's current prediction and each sum's current value
        n_out = len(self.out_row_target)
        select_offset = np.zeros((n_out, self.n_y))
        select_offset[np.arange(n_out), self.out_row_target] = 1.0
        self.tick_map = np.block(
            [
                [scale[:, None] * (self.hessian - 2.0 * np.diag(self.move_weight)), scale[:, None] * self.offset_to_q],
                [self.gain[self.out_row_target], select_offset],
                [self.sum_matrix, np.zeros((n_sums, self.n_y))],
            ]
        )
        self.tick_const = np.concatenate([scale * self.q_level, np.zeros(n_out + n_sums)])
        # the constant parts of q, l and u; the rest is filled per tick
        self._q = np.concatenate([np.zeros(n_u), np.full(n_s, SLACK_LINEAR)])
        self._lo = np.concatenate([np.zeros(n_u + n_s + n_sums), np.full(n_out, -math.inf)])
        self._hi = np.concatenate([np.zeros(n_u), np.full(n_s, math.inf), np.zeros(n_sums), np.full(n_out, math.inf)])
        self._upper_out, self._lower_out = np.flatnonzero(self.out_row_sign < 0), np.flatnonzero(self.out_row_sign > 0)
        self._upper_rows, self._lower_rows = n_u + n_s + n_sums + self._upper_out, n_u + n_s + n_sums + self._lower_out
        # the only frame values the QP reads besides the controllables: the signals sums follow
        self.frame_cols_used = np.array([col for col, _, _ in self._sum_rules if col is not None], dtype=np.intp)

    def _objective_terms(self) -> None:
        """The objective on predicted values, ``J = p' M p + c' p + move term`` (M: balance
        variances, c: levels), and through ``p = gain @ u + offset`` the QP's Hessian and linear
        maps in engineering units."""
        self.objective_matrix = np.zeros((self.n_y, self.n_y))
        self.objective_linear = np.zeros(self.n_y)
        for b in self.config.balance:
            n = len(b.targets)
            centre = np.eye(n) - 1.0 / n  # p' centre p / n is the variance of the group
            self.objective_matrix[np.ix_(b.targets, b.targets)] += b.weight / (n * b.scale**2) * centre
        for lv in self.config.level:
            sign = -1.0 if lv.direction is Direction.MAXIMIZE else 1.0
            self.objective_linear[list(lv.targets)] += sign * lv.weight / (len(lv.targets) * lv.scale)
        self.move_weight = self.config.move_suppression / self.var_scale**2
        g, m = self.gain, self.objective_matrix
        hessian = 2.0 * g.T @ m @ g + 2.0 * np.diag(self.move_weight)
        self.hessian = (hessian + hessian.T) / 2.0
        self.offset_to_q = 2.0 * g.T @ m  # q += offset_to_q @ offset
        self.q_level = g.T @ self.objective_linear

    def _output_rows(self) -> None:
        """One slack per limited target, one row per side it is limited on. A side's limit this
        tick is its tightest instantaneous limit or, for a ceiling on a rolling mean (a permit),
        what keeps that mean within it; either moved by the side's margin (``core.margins``)."""
        lower: dict[int, float] = {}
        upper: dict[int, float] = {}
        permits: dict[int, tuple[float, int]] = {}  # target: (ceiling of the rolling mean, ticks)
        for o in self.config.outputs:
            if math.isfinite(o.lower):
                lower[o.target] = max(lower.get(o.target, -math.inf), o.lower)
            if math.isfinite(o.upper) and o.mean_over_ticks > 1:
                permits[o.target] = (o.upper, o.mean_over_ticks)
            elif math.isfinite(o.upper):
                upper[o.target] = min(upper.get(o.target, math.inf), o.upper)
        self.out_targets = np.array(sorted({*lower, *upper, *permits}), dtype=np.intp)
        self.out_lower = np.array([lower.get(t, -math.inf) for t in self.out_targets])
        self.out_upper = np.array([upper.get(t, math.inf) for t in self.out_targets])
        self.n_s = len(self.out_targets)
        ceilings = [
            (j, -1.0, upper.get(t, math.inf)) for j, t in enumerate(self.out_targets) if t in upper or t in permits
        ]
        floors = [(j, 1.0, lower[t]) for j, t in enumerate(self.out_targets) if t in lower]
        rows = ceilings + floors
        self.out_row_slack = np.array([j for j, _, _ in rows], dtype=np.intp)
        self.out_row_target = self.out_targets[self.out_row_slack]
        self.out_row_sign = np.array([sign for _, sign, _ in rows])  # -1: an upper limit, +1: a lower limit
        self.out_row_limit = np.array([limit for _, _, limit in rows])
        # the rows whose ceiling is (also) a rolling mean, with that mean's ceiling and length
        self._permit_rows = np.array(
            [r for r, (j, sign, _) in enumerate(rows) if sign < 0 and int(self.out_targets[j]) in permits],
            dtype=np.intp,
        )
        self._permit = np.array([permits[int(self.out_row_target[r])] for r in self._permit_rows]).reshape(-1, 2)

    def limits_with_margin(self, problem: TickProblem) -> np.ndarray:
        """Each output row's limit as held this tick: a rolling-mean ceiling turned into one on the
        next value given the values already in its window, then a floor raised and a ceiling
        lowered by its margin (so the true value keeps to the limit)."""
        limit = np.array(self.out_row_limit, dtype=float)
        context = problem.limits
        if context is None:
            return limit
        if self._permit_rows.size:
            targets = self.out_row_target[self._permit_rows]
            ceiling, _ = self._permit[:, 0], self._permit[:, 1]
            next_value = (context.window_count[targets] + 1.0) * ceiling - context.window_sum[targets]
            limit[self._permit_rows] = np.minimum(limit[self._permit_rows], next_value)
        targets = self.out_row_target
        margin = np.where(self.out_row_sign > 0, context.margin_low[targets], context.margin_high[targets])
        return np.asarray(limit + self.out_row_sign * np.maximum(np.nan_to_num(margin, nan=0.0), 0.0))

    def _sum_arrays(self) -> None:
        rows = self.sum_rows
        self.sum_matrix = np.zeros((len(rows), self.n_u))
        for i, sr in enumerate(rows):
            self.sum_matrix[i, list(sr.members)] = 1.0
        self.sum_members = [np.array(sr.members, dtype=np.intp) for sr in rows]
        # per row: catalog column of the signal it equals (or None), band fraction, validity range
        self._sum_rules = [
            (
                None if sr.equals_signal is None else self.catalog.index[sr.equals_signal],
                sr.band_fraction,
                sr.validity if sr.validity is not None else (-math.inf, math.inf),
            )
            for sr in rows
        ]

    def objective(self, predicted: np.ndarray, u: np.ndarray, u_now: np.ndarray) -> float:
        """:func:`objective_value` in matrix form (a few microseconds instead of tens)."""
        move = u - u_now
        return float(
            predicted @ self.objective_matrix @ predicted
            + self.objective_linear @ predicted
            + self.move_weight @ (move * move)
        )

    def box(self, u_now: np.ndarray, steer: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Bounds and validity box intersected with the move limits around ``u_now``. A value
        outside the validity box is steered back: it moves a full move limit towards the box (or
        onto its edge) each tick, so a DCS that moved it out (a master rescaling the feeders, a
        restart) does not leave it where the model was never identified. Without ``steer`` such
        a value may hold or move back, but is not made to."""
        toward = self.moves if steer else 0.0
        lower = np.maximum(self.lower, np.minimum(self.valid_lower, u_now + toward))
        upper = np.minimum(self.upper, np.maximum(self.valid_upper, u_now - toward))
        return np.maximum(lower, u_now - self.moves), np.minimum(upper, u_now + self.moves)

    def bounds(self, problem: TickProblem) -> TickBounds:
        """The box, and per sum row the allowed ``[low, high]`` brought inside what the box can reach.

        A sum outside the range the model was identified on is steered back like a single value
        (as far as the box reaches each tick), so it does not stall on its members' bounds. A
        sum the DCS holds (equal to a signal, or a band of 0) is never moved in total by the
        steer-back: where its members' steer-back cannot keep that total, they only hold or
        move back."""
        u_now = problem.u_now
        box_lo, box_hi = self.box(u_now)
        sum_lo, sum_hi, reach, notes = [], [], [], []
        # a handful of rows: plain floats are faster than numpy calls here
        for i, (row, (signal_col, band, (valid_lo, valid_hi))) in enumerate(
            zip(self.sum_rows, self._sum_rules, strict=True)
        ):
            members = self.sum_members[i]
            reach_lo, reach_hi = float(box_lo[members].sum()), float(box_hi[members].sum())
            current = float(u_now[members].sum())
            held = float(problem.frame[signal_col]) if signal_col is not None else current if band == 0 else None
            if held is not None and not (reach_lo - LIMIT_TOL <= held <= reach_hi + LIMIT_TOL):
                plain_lo, plain_hi = self.box(u_now, steer=False)
                box_lo[members], box_hi[members] = plain_lo[members], plain_hi[members]
                reach_lo, reach_hi = float(box_lo[members].sum()), float(box_hi[members].sum())
            if signal_col is not None:
                low = high = float(problem.frame[signal_col])
            else:
                # steered back into the identified range as far as the box reaches, like a value
                low = valid_lo if current >= valid_lo else min(valid_lo, reach_hi)
                high = valid_hi if current <= valid_hi else max(valid_hi, reach_lo)
                if band is not None:  # the band wins: clamped into it, never left empty
                    band_lo, band_hi = current * (1 - band), current * (1 + band)
                    low, high = min(max(low, band_lo), band_hi), max(min(high, band_hi), band_lo)
            clipped_lo, clipped_hi = min(max(low, reach_lo), reach_hi), max(min(high, reach_hi), reach_lo)
            if signal_col is not None and clipped_lo != low:
                notes.append(
                    f"sum of {row.group} brought to {clipped_lo:.6g} by move limits ({row.equals_signal} asks {low:.6g})"
                )
            sum_lo.append(clipped_lo)
            sum_hi.append(clipped_hi)
            reach.append((reach_lo, reach_hi))
        return TickBounds(box_lo, box_hi, np.array(sum_lo), np.array(sum_hi), tuple(reach), tuple(notes))

    def vectors(self, problem: TickProblem, limits: TickBounds) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``q``, ``l``, ``u`` of this tick in the normalised variables (fresh arrays)."""
        u0, n_u, n_s, n_out = problem.u_now, self.n_u, self.n_s, len(self.out_row_target)
        tick = self.tick_map @ np.concatenate((u0, problem.offset)) + self.tick_const
        q, lo, hi = self._q.copy(), self._lo.copy(), self._hi.copy()
        q[:n_u] = tick[:n_u]
        lo[:n_u] = (limits.box_lo - u0) / self.var_scale
        hi[:n_u] = (limits.box_hi - u0) / self.var_scale
        room = self.limits_with_margin(problem) - tick[n_u : n_u + n_out]
        lo[self._lower_rows] = room[self._lower_out]
        hi[self._upper_rows] = room[self._upper_out]
        sums_now = tick[n_u + n_out :].tolist()
        first = n_u + n_s
        for i, (low, high, now, (reach_lo, reach_hi)) in enumerate(
            zip(limits.sum_lo.tolist(), limits.sum_hi.tolist(), sums_now, limits.sum_reach, strict=True)
        ):
            # a side the box alone enforces is left out: a redundant active row is a degenerate one
            tol = LIMIT_TOL * max(1.0, abs(high))
            ranged = low < high
            lo[first + i] = -math.inf if ranged and low <= reach_lo + tol else low - now
            hi[first + i] = math.inf if ranged and high >= reach_hi - tol else high - now
        return q, lo, hi

    def repair_and_check(
        self, u: np.ndarray, problem: TickProblem, limits: TickBounds
    ) -> tuple[np.ndarray | None, str]:
        """Clip into the box, restore sums within it, verify to LIMIT_TOL. Returns (u, "") or (None, why)."""
        box_lo, box_hi = limits.box_lo, limits.box_hi
        crossed = box_lo - box_hi
        if crossed.max() > LIMIT_TOL:
            bad = self.catalog.controllables[int(crossed.argmax())]
            return None, f"{bad}: current value is outside its bounds by more than one move"
        u = np.minimum(np.maximum(u, box_lo), box_hi)
        for i, (total, low, high) in enumerate(
            zip((self.sum_matrix @ u).tolist(), limits.sum_lo.tolist(), limits.sum_hi.tolist(), strict=True)
        ):
            if low <= total <= high:
                continue
            idx = self.sum_members[i]
            residual = min(max(total, low), high) - total
            room = (box_hi[idx] - u[idx]) if residual > 0 else (u[idx] - box_lo[idx])
            if room.sum() < abs(residual) - LIMIT_TOL:
                return (
                    None,
                    f"sum of {self.sum_rows[i].group} cannot reach {total + residual:.6g} inside the move limits",
                )
            u[idx] = np.minimum(
                np.maximum(u[idx] + residual * room / max(room.sum(), 1e-300), box_lo[idx]), box_hi[idx]
            )
        why = self.verify(u, problem, limits)
        return (u, "") if not why else (None, why)

    def verify(self, u: np.ndarray, problem: TickProblem, limits: TickBounds) -> str:
        """Empty string when ``u`` satisfies bounds, move limits (the controllables' one check)
        and sums (to LIMIT_TOL relative to the sum's size); else what fails."""
        problem_text = self.limits.violation(u, problem.u_now)
        if problem_text:
            return problem_text
        sums = zip((self.sum_matrix @ u).tolist(), limits.sum_lo.tolist(), limits.sum_hi.tolist(), strict=True)
        for i, (total, low, high) in enumerate(sums):
            # NaN makes the comparison false, so it is never taken for "inside"
            if not low - LIMIT_TOL * max(1.0, abs(low)) <= total <= high + LIMIT_TOL * max(1.0, abs(high)):
                return f"sum of {self.sum_rows[i].group} = {total:.10g} outside [{low:.10g}, {high:.10g}]"
        return ""


def _sum_rows(catalog: Catalog, config: ControllerConfig, validity: ValidityRegion | None) -> list[SumRow]:
    """One row per group: the configured sum, with the model's range of identified sums merged in
    (unless the sum must equal a signal: the master's demand is not the model's to limit)."""
    rows = {s.group: SumRow(s.group, s.members, s.equals_signal, s.band_fraction) for s in config.sums}
    for group, (low, high) in validity.group_sums.items() if validity is not None else ():
        if group not in catalog.groups:
            continue
        existing = rows.get(group)
        if existing is None:
            members = tuple(catalog.controllables.index(m) for m in catalog.groups[group].members)
            rows[group] = SumRow(group, members, validity=(low, high))
        elif existing.equals_signal is None:
            rows[group] = SumRow(group, existing.members, band_fraction=existing.band_fraction, validity=(low, high))
    return list(rows.values())


# OSQP's statuses by name (osqp.SolverStatus), as this controller reads them
_STATUS = {
    SolverStatus.OSQP_SOLVED: SolveStatus.SOLVED,
    SolverStatus.OSQP_SOLVED_INACCURATE: SolveStatus.SOLVED_INACCURATE,
    SolverStatus.OSQP_PRIMAL_INFEASIBLE: SolveStatus.INFEASIBLE,
    SolverStatus.OSQP_PRIMAL_INFEASIBLE_INACCURATE: SolveStatus.INFEASIBLE,
    SolverStatus.OSQP_DUAL_INFEASIBLE: SolveStatus.INFEASIBLE,
    SolverStatus.OSQP_DUAL_INFEASIBLE_INACCURATE: SolveStatus.INFEASIBLE,
    SolverStatus.OSQP_MAX_ITER_REACHED: SolveStatus.MAX_ITER,
    SolverStatus.OSQP_TIME_LIMIT_REACHED: SolveStatus.TIME_LIMIT,
}
_SOLVED = frozenset({SolverStatus.OSQP_SOLVED, SolverStatus.OSQP_SOLVED_INACCURATE})
_REFINABLE = _SOLVED | {SolverStatus.OSQP_MAX_ITER_REACHED}  # more ADMM can help
POLISH_SUCCEEDED = 1  # OSQP's info.status_polish when polishing found the active set
# the reason of a fallback for each way the solve can end without an answer
_FALLBACK_CODE = {
    SolveStatus.INFEASIBLE: ReasonCode.INFEASIBLE,
    SolveStatus.MAX_ITER: ReasonCode.MAX_ITER,
    SolveStatus.TIME_LIMIT: ReasonCode.TIME_LIMIT,
    SolveStatus.SOLVER_ERROR: ReasonCode.SOLVER_ERROR,
}


def _osqp_status(result: Any) -> SolverStatus | None:
    """OSQP's status of a result (None: a number this osqp does not name)."""
    try:
        return SolverStatus(int(result.info.status_val))
    except ValueError:
        return None


class OsqpController:
    """OSQP set up once; each :meth:`solve` updates the vectors, solves and checks the result.

    Every tick starts from the same state (zero iterate, the configured rho), so a decision is a
    function of that tick's inputs alone: an audit re-derives any tick from the recording, even
    when a restart lost the ticks before it. Warm starting across ticks would save a few
    iterations on a 28-variable problem and make every decision depend on the whole history.

    A tick is solved in one pass at the configured (loose) tolerance, then certified: polishing
    usually finds the exact active set, and the duality gap OSQP reports for the polished point
    (feasible and stationary to CERT_RESIDUAL) bounds its distance from the optimum. Only when the
    point is not certified within ``optimality_tol`` does ADMM go on from where it stopped to
    ``refine_eps``; if that pass is not certified either, its result is used as OSQP reports it.
    """

    def __init__(
        self,
        catalog: Catalog,
        config: ControllerConfig,
        gain: np.ndarray,
        validity: ValidityRegion | None = None,
    ) -> None:
        self.builder = QPBuilder(catalog, config, gain, validity)
        self.config = config
        b, settings = self.builder, config.solver
        n = b.n_u + b.n_s
        self._n_constraints = b.A.shape[0]
        self._n_variables = n
        self._solver = osqp.OSQP()
        self._settings: dict[str, Any] = dict(
            verbose=False,
            polishing=True,
            warm_starting=True,  # only within a tick: the refinement continues the first pass
            max_iter=settings.max_iter,
            time_limit=settings.time_limit_s(catalog.tick_s),
            eps_abs=settings.eps_abs,
            eps_rel=settings.eps_rel,
            check_dualgap=settings.check_dualgap,
            rho=settings.rho,
            check_termination=settings.check_termination,
        )
        self._solver.setup(
            b.P, np.zeros(n), b.A, np.full(b.A.shape[0], -np.inf), np.full(b.A.shape[0], np.inf), **self._settings
        )

    def update_settings(self, **settings: float) -> None:
        self._solver.update_settings(**settings)
        self._settings.update({k: v for k, v in settings.items() if k in self._settings})  # for the rescaled pass

    @staticmethod
    def _certified_gap(result: Any, tolerance: float) -> float:
        """The polished point's duality gap when it certifies the point (feasible and stationary to
        CERT_RESIDUAL, gap within ``tolerance``: then the gap bounds the distance from the
        optimum in objective units), else inf. OSQP reports these for the polished point itself."""
        info = result.info
        if not (
            _osqp_status(result) in _SOLVED
            and int(info.status_polish) == POLISH_SUCCEEDED
            and info.prim_res <= CERT_RESIDUAL
            and info.dual_res <= CERT_RESIDUAL
            and abs(info.duality_gap) <= tolerance
        ):
            return math.inf
        return float(abs(info.duality_gap))

    def _solve_certified(self, q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[Any, int, float]:
        """(OSQP result, ADMM iterations over both passes, certified optimality gap or inf)."""
        settings = self.config.solver
        solver = self._solver
        solver.update(q=q, l=lo, u=hi)
        solver.update_settings(rho=settings.rho)  # undo the previous tick's rho adaptation
        # start at the move box's nearest point to "no move" (holding lies outside the box when a
        # value is steered back into the validity region), every tick the same way
        start = np.zeros(self._n_variables)
        n_u = self.builder.n_u
        start[:n_u] = np.clip(0.0, lo[:n_u], hi[:n_u])
        solver.warm_start(x=start, y=np.zeros(self._n_constraints))
        result = solver.solve(raise_error=False)
        iterations = int(result.info.iter)
        gap = self._certified_gap(result, settings.optimality_tol)
        if gap < math.inf or _osqp_status(result) not in _REFINABLE:
            return result, iterations, gap
        solver.update_settings(eps_abs=settings.refine_eps, eps_rel=settings.refine_eps)
        try:
            refined = solver.solve(raise_error=False)  # warm: continues from the first pass
        finally:
            solver.update_settings(eps_abs=settings.eps_abs, eps_rel=settings.eps_rel)
        iterations += int(refined.info.iter)
        if _osqp_status(refined) in _SOLVED or _osqp_status(result) not in _SOLVED:
            if _osqp_status(refined) not in _SOLVED:
                return self._rescaled(q, lo, hi, refined, iterations)
            return refined, iterations, self._certified_gap(refined, settings.optimality_tol)
        return result, iterations, gap  # the refinement did not finish: the first pass stands

    def _rescaled(
        self, q: np.ndarray, lo: np.ndarray, hi: np.ndarray, failed: Any, iterations: int
    ) -> tuple[Any, int, float]:
        """A last pass by an OSQP set up for this tick's own q. OSQP scales the cost once, from
        the q it is set up with; set up with q = 0 (fast on ordinary ticks) the scale is far off
        on a tick with an active soft output limit, where a hard tick needed 48,395 iterations and
        4,950 with its own scale. Returns the failed result when this pass does not solve either."""
        b = self.builder
        fresh = osqp.OSQP()
        fresh.setup(
            b.P, q, b.A, lo, hi, **{**self._settings, "max_iter": RESCALED_ITER_FACTOR * self._settings["max_iter"]}
        )
        result = fresh.solve(raise_error=False)
        iterations += int(result.info.iter)
        if _osqp_status(result) not in _SOLVED:
            return failed, iterations, math.inf
        return result, iterations, self._certified_gap(result, self.config.solver.optimality_tol)

    def solve(self, problem: TickProblem) -> QPSolution:
        """The verified optimum of this tick, or a fallback (hold) with its reason. Never raises
        for what OSQP does: its exceptions are a fallback like any other failure."""
        start = time.perf_counter()
        b = self.builder

        def fallback(
            status: SolveStatus,
            code: ReasonCode,
            detail: str = "",
            solver_status: str = "not solved",
            iterations: int = 0,
        ) -> QPSolution:
            return QPSolution.hold(
                problem.u_now,
                status,
                code,
                detail,
                solver_status=solver_status,
                iterations=iterations,
                solve_time_s=time.perf_counter() - start,
            )

        if not (
            np.isfinite(problem.offset).all()
            and np.isfinite(problem.u_now).all()
            and np.isfinite(problem.frame[b.frame_cols_used]).all()
        ):
            return fallback(SolveStatus.INVALID_INPUT, ReasonCode.INVALID_INPUT)
        limits = b.bounds(problem)
        q, lo, hi = b.vectors(problem, limits)
        if np.any(lo > hi):
            why = b.repair_and_check(np.array(problem.u_now, dtype=float), problem, limits)[1]
            return fallback(SolveStatus.INFEASIBLE, ReasonCode.NO_ROOM, why)
        try:
            result, iterations, gap = self._solve_certified(q, lo, hi)
        except (OSQPException, ValueError, RuntimeError) as err:
            return fallback(SolveStatus.SOLVER_ERROR, ReasonCode.SOLVER_ERROR, f"{type(err).__name__}: {err}", "error")
        info = result.info
        osqp_status = _osqp_status(result)
        status = (
            _STATUS.get(osqp_status, SolveStatus.SOLVER_ERROR) if osqp_status is not None else SolveStatus.SOLVER_ERROR
        )
        if status is SolveStatus.SOLVED_INACCURATE and not (info.prim_res <= INACCURATE_RESIDUAL_MAX):
            detail = f"primal residual {info.prim_res:.2e}"
            return fallback(status, ReasonCode.INACCURATE, detail, str(info.status), iterations)
        if status not in (SolveStatus.SOLVED, SolveStatus.SOLVED_INACCURATE) or result.x is None:
            code = _FALLBACK_CODE.get(status, ReasonCode.SOLVER_ERROR)
            detail = str(info.status) if code in (ReasonCode.INFEASIBLE, ReasonCode.SOLVER_ERROR) else ""
            return fallback(status, code, detail, str(info.status), iterations)
        candidate, why = b.repair_and_check(
            problem.u_now + b.var_scale * np.asarray(result.x[: b.n_u]), problem, limits
        )
        if candidate is None:
            return fallback(SolveStatus.CHECK_FAILED, ReasonCode.CHECK_FAILED, why, str(info.status), iterations)
        notes = list(limits.notes)
        slack = np.asarray(result.x[b.n_u :])
        if slack.size and slack.max() > 1e-6:
            worst = int(np.argmax(slack))
            notes.append(f"output limit on {b.catalog.targets[b.out_targets[worst]]} softened by {slack[worst]:.3g}")
        predicted = b.gain @ candidate + problem.offset
        return QPSolution(
            values=candidate,
            accepted=True,
            status=status,
            solver_status=str(info.status),
            objective=b.objective(predicted, candidate, problem.u_now),
            iterations=iterations,
            solve_time_s=time.perf_counter() - start,
            code=ReasonCode.OPTIMUM,
            reason="; ".join(notes),
            notes=tuple(notes),
            optimality_gap=gap,
        )
