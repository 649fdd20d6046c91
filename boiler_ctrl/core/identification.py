"""Identification beyond base control: designed test moves superimposed on the controller's moves.

A model learned from base control knows the plant only where base control went, so the optimizer
keeps to that validity region. In the manner of closed-loop step testing (Profit Stepper,
SmartStep), the identification mode adds small generalised-binary-noise (GBN) test moves to each
tick's solution and lets the solution range a bounded step beyond the region, so that the next
training sees the plant where the controller wants to go. Every test move stays inside bounds,
move limits and sums (the QP's own repair and check), and is dropped where it would take a
predicted output past its limit (with margin) further than the solution does.

**Headroom for the move, not a move fitted to the state.** The tick's test move is drawn before
the tick is solved, and the QP holds each output limit with room for that move's predicted effect
(``with_headroom``), so the move rarely has to be dropped. Why: where the controller holds O2 on
its floor, about half the moves lower one side's O2; dropping them dropped half of all test moves
on the twin (707 of 1,397 in 7 days from one history), every channel's with them. Reversing such
a move instead kept the moves but made their sign depend on the plant's state, which carries the
unmeasured disturbances: the O2 side-difference gains identified that way came out 0.69-1.12 of
the true ones over five histories (dropping: 0.87-1.14), a closed-loop bias. A move drawn
independently of the state, with room made for it, excites without that bias.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from boiler_ctrl.core.catalog import Catalog, Role
from boiler_ctrl.core.config import ControllerConfig, StepTestDesign
from boiler_ctrl.core.model import ValidityRegion
from boiler_ctrl.core.qp import OsqpController, QPBuilder, QPSolution, TickProblem

DROPPED = "test move dropped"


class GbnSequence:
    """±1 per channel, each flipping with probability p per tick; channel 0.. are the controllables,
    then one common-mode channel per controllable group that has no fixed sum (so the group's total,
    total air, is tested too, not only its distribution)."""

    def __init__(self, catalog: Catalog, signal: StepTestDesign, fixed_sum_groups: set[str]) -> None:
        self.signal = signal
        self._rng = np.random.default_rng(signal.seed)
        # by name, not in the catalog's order: a recording's catalog (sorted JSON) and the YAML the
        # run read list groups in different orders, and the audit must draw the same sequence
        groups = sorted((g for g in catalog.groups.values() if g.role is Role.CONTROLLABLE), key=lambda g: g.name)
        self._groups = [np.array([catalog.controllables.index(m) for m in g.members]) for g in groups]
        self._fixed = [g.name in fixed_sum_groups for g in groups]
        self._state = self._rng.choice([-1.0, 1.0], len(catalog.controllables) + len(self._groups))

    def largest_moves(self, max_move: np.ndarray) -> np.ndarray:
        """The largest test move the design draws per controllable, in units: the amplitude for a
        channel alone or in a group with a common mode (half its own sign, half the group's), up to
        2 (1 - 1/n) amplitudes in a zero-sum group of n (its mean taken out). A larger recorded
        move is not a test move."""
        largest = np.ones(max_move.size)
        for idx, fixed in zip(self._groups, self._fixed, strict=True):
            if fixed:
                largest[idx] = 2.0 * (1.0 - 1.0 / idx.size)
        return np.asarray(largest * self.signal.amplitude_moves * max_move)

    def next_move(self, max_move: np.ndarray) -> np.ndarray:
        """The next tick's test move (controllables,) in units: individual and common-mode parts;
        zero-sum within each group whose sum is fixed (a master demand)."""
        flips = self._rng.random(self._state.size) < self.signal.switch_probability
        self._state[flips] *= -1.0
        n = max_move.size
        signs = self._state[:n].copy()
        for k, (idx, fixed) in enumerate(zip(self._groups, self._fixed, strict=True)):
            if fixed:
                signs[idx] -= signs[idx].mean()
            else:
                signs[idx] = 0.5 * signs[idx] + 0.5 * self._state[n + k]
        return np.asarray(signs * self.signal.amplitude_moves * max_move)


def widened(region: ValidityRegion, catalog: Catalog, by: np.ndarray) -> ValidityRegion:
    """The region grown by ``by`` (controllables,) on each side, each group's sum by its members'."""
    sums = {}
    for name, (low, high) in region.group_sums.items():
        members = [catalog.controllables.index(m) for m in catalog.groups[name].members]
        grow = float(by[members].sum())
        sums[name] = (low - grow, high + grow)
    return ValidityRegion(region.lower - by, region.upper + by, sums)


def output_excess(builder: QPBuilder, problem: TickProblem, u: np.ndarray) -> np.ndarray:
    """Per output-limit row, how far the prediction at ``u`` lies beyond the limit (with its
    margin), in the target's units; 0 inside."""
    predicted = builder.gain @ u + problem.offset
    limits = builder.limits_with_margin(problem)
    return np.asarray(np.maximum(0.0, builder.out_row_sign * (limits - predicted[builder.out_row_target])))


def with_headroom(builder: QPBuilder, problem: TickProblem, move: np.ndarray) -> TickProblem:
    """``problem`` with each output limit's margin grown by how far ``move`` is predicted to push
    that target towards it (a floor by the fall, a ceiling by the rise; nothing for a move away).
    A move of the wrong length or with a non-finite value (a forged recording's) changes nothing:
    a NaN effect would turn every margin into NaN, which the QP reads as no margin."""
    move = np.asarray(move, dtype=float)
    if problem.limits is None or not builder.out_row_target.size:
        return problem
    if move.shape != problem.u_now.shape or not np.isfinite(move).all():
        return problem  # no room for a move that cannot be superimposed: it is dropped, as ever
    effect = builder.gain @ move
    limits = problem.limits
    return replace(
        problem,
        limits=replace(
            limits,
            margin_low=limits.margin_low + np.maximum(0.0, -effect),
            margin_high=limits.margin_high + np.maximum(0.0, effect),
        ),
    )


def superimpose(
    builder: QPBuilder, problem: TickProblem, solution: np.ndarray, test_move: np.ndarray
) -> tuple[np.ndarray, str]:
    """The solution with the test move, kept inside bounds, move limits and sums (repaired and
    checked as any solution is), or the solution alone with the reason the move was dropped."""
    candidate, why = builder.repair_and_check(solution + test_move, problem, builder.bounds(problem))
    if candidate is None:
        return solution, f"{DROPPED}: {why}"
    worse = output_excess(builder, problem, candidate) > output_excess(builder, problem, solution) + 1e-9
    if worse.any():
        target = builder.catalog.targets[int(builder.out_row_target[int(np.argmax(worse))])]
        return solution, f"{DROPPED}: it would take {target} past its limit"
    return candidate, ""


def identification_controller(
    catalog: Catalog, config: ControllerConfig, gain: np.ndarray, validity: ValidityRegion | None
) -> OsqpController:
    """The controller's QP with the validity region widened by the design's reach."""
    reach = config.identification.reach_moves * config.move_limits
    return OsqpController(catalog, config, gain, widened(validity, catalog, reach) if validity else None)


class IdentificationSolver:
    """The controller's QP for mode IDENTIFY: the region widened by the design's reach, and each
    accepted solution with the sequence's next test move superimposed (or dropped, with why).

    Each solution carries its designed test move (``QPSolution.test_move``); a recording holds it,
    so an audit re-solves the tick and superimposes the same move (``solve(problem, move)``)."""

    def __init__(
        self, catalog: Catalog, config: ControllerConfig, gain: np.ndarray, validity: ValidityRegion | None
    ) -> None:
        self.controller = identification_controller(catalog, config, gain, validity)
        self.catalog, self.design = catalog, config.identification
        self.sequence = self.fresh_sequence()
        self.max_move = config.move_limits
        self.dropped = 0  # ticks whose test move was dropped

    def fresh_sequence(self) -> GbnSequence:
        """The design's sequence from its seed, as a newly started optimizer draws it."""
        fixed = {row.group for row in self.controller.builder.sum_rows if row.equals_signal}
        return GbnSequence(self.catalog, self.design, fixed)

    def solve(self, problem: TickProblem, move: np.ndarray | None = None) -> QPSolution:
        """The tick's solution with the sequence's next test move, or with ``move`` (a recorded
        one: the sequence does not advance)."""
        if move is None:
            move = self.sequence.next_move(self.max_move)  # the sequence runs on, whatever this tick does
        solution = self.controller.solve(with_headroom(self.controller.builder, problem, move))
        if not solution.accepted:
            return replace(solution, test_move=move)
        solution, dropped = with_test_move(self.controller.builder, problem, solution, move)
        self.dropped += dropped
        return solution


def with_test_move(
    builder: QPBuilder, problem: TickProblem, solution: QPSolution, move: np.ndarray
) -> tuple[QPSolution, bool]:
    """An accepted solution with ``move`` superimposed (values, objective and reason updated), and
    whether the move had to be dropped."""
    values, why = superimpose(builder, problem, solution.values, move)
    objective = builder.objective(builder.gain @ values + problem.offset, values, problem.u_now)
    reason = "; ".join(r for r in (solution.reason, why or "test move superimposed") if r)
    return replace(solution, values=values, objective=objective, reason=reason, test_move=move), bool(why)
