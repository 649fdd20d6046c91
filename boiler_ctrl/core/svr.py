"""The linear epsilon-SVR fit (the paper's model), solved to a stated tolerance of its own objective.

For each column (a target with its C and epsilon), on standardised data, minimise the primal

    P(w, b) = 1/2 |w|^2 + C sum_i max(0, |y_i - x_i w - b| - eps)

by ADMM on the split ``z = y - x w - b``. The ``(w, b)`` step solves with a Cholesky factor of the
``(p+1) x (p+1)`` matrix ``R + rho A'A`` (``A = [x, 1]``); the features are the same for every
column, so columns that share ``rho`` share the factor and one matrix product serves them all
(a whole hyperparameter grid of every target is one run). The ``z`` step is the loss's proximal
map in closed form. ``rho`` is balanced per column on a grid of quarter decades, so few factors
exist at a time and each is computed once.

Stopping is a certificate, not an iteration count: the relative duality gap ``(P - D) / max(1, P)``
to a dual point made exactly feasible from ADMM's own multipliers (``|alpha| <= C`` holds by
construction, a shift makes ``sum alpha = 0``): the fit is within ``tol`` of the optimum in
objective. A column that reaches ``tol`` stops; one that does not within ``max_iter`` returns the
gap it reached, and callers report it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as la
from threadpoolctl import threadpool_limits

RELAX = 1.6  # over-relaxation
CHECK_EVERY = 10
BALANCE_EVERY = 50
RHO_STEPS_PER_DECADE = 4
# One BLAS thread for the fits. ADMM's products are of moderate size; with more threads than free
# cores, OpenBLAS's threads wait for cores other work holds: beside one other busy process on 2
# cores, the 65-day twin history trained in 51.4 s with two threads and 27.1 s with one, a 1,846-row
# x 99-signal export in 63.3 s and 11.3 s (`bench training`). A plant's machine is never idle.
BLAS_THREADS = 1


@dataclass(frozen=True)
class SvrFit:
    """Per column: weights (features, columns), intercepts (columns,), the primal objective reached,
    its certified relative duality gap, and the iterations the column ran."""

    weights: np.ndarray
    intercepts: np.ndarray
    primal: np.ndarray
    gap: np.ndarray
    iterations: np.ndarray


class SvrProblem:
    """One feature matrix ``x`` (n, p) and targets ``y`` (n, k), both standardised."""

    def __init__(self, x: np.ndarray, y: np.ndarray) -> None:
        self.x, self.y = np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(y, dtype=float)
        self.n, self.p = self.x.shape
        self.a = np.hstack([self.x, np.ones((self.n, 1))])
        self.ata = self.a.T @ self.a
        self.reg = np.eye(self.p + 1)
        self.reg[self.p, self.p] = 0.0  # the intercept is not regularised
        self._factors: dict[int, tuple[np.ndarray, bool]] = {}

    def primal(
        self, theta: np.ndarray, y: np.ndarray, c: np.ndarray, eps: np.ndarray, fitted: np.ndarray | None = None
    ) -> np.ndarray:
        """P per column at ``theta`` (p + 1, columns) for the columns' targets ``y`` (n, columns);
        ``fitted`` is ``A theta`` when the caller has it already."""
        w = theta[: self.p]
        fitted = self.a @ theta if fitted is None else fitted
        loss = np.maximum(np.abs(y - fitted) - eps, 0.0).sum(axis=0)
        return np.asarray(0.5 * np.sum(w * w, axis=0) + c * loss)

    def dual(self, alpha: np.ndarray, y: np.ndarray, eps: np.ndarray) -> np.ndarray:
        """D per column at a feasible ``alpha`` (n, columns): a lower bound on the optimum."""
        v = self.x.T @ alpha
        fit = np.sum(y * alpha, axis=0)
        return np.asarray(fit - eps * np.abs(alpha).sum(axis=0) - 0.5 * np.sum(v * v, axis=0))

    @staticmethod
    def feasible_dual(lam: np.ndarray, c: np.ndarray) -> np.ndarray:
        """``clip(lam - s, -c, c)`` with the shift ``s`` per column that makes each column sum to 0."""
        low, high = lam.min(axis=0) - c, lam.max(axis=0) + c
        for _ in range(30):  # bisection: the sum falls as the shift grows (1e-9 of the span)
            mid = 0.5 * (low + high)
            too_big = np.clip(lam - mid, -c, c).sum(axis=0) > 0
            low, high = np.where(too_big, mid, low), np.where(too_big, high, mid)
        return np.asarray(np.clip(lam - 0.5 * (low + high), -c, c))

    def _factor(self, step: int) -> tuple[np.ndarray, bool]:
        if step not in self._factors:
            self._factors[step] = la.cho_factor(self.reg + _rho(step) * self.ata)
        return self._factors[step]

    def fit(
        self,
        c: np.ndarray,
        eps: np.ndarray,
        *,
        targets: np.ndarray | None = None,
        tol: float,
        max_iter: int = 20_000,
        start: np.ndarray | None = None,
    ) -> SvrFit:
        """Solve each column (target index ``targets[j]``, default one column per target, with
        ``c[j]``, ``eps[j]`` in units of the standardised target) to a certified relative duality
        gap of ``tol``, or ``max_iter`` iterations (the gap reached is in the result). ``start``
        (p + 1, columns) is a first guess of the coefficients, e.g. a fit on fewer rows."""
        with threadpool_limits(limits=BLAS_THREADS, user_api="blas"):
            return self._fit(c, eps, targets, tol, max_iter, start)

    def _fit(
        self,
        c: np.ndarray,
        eps: np.ndarray,
        targets: np.ndarray | None,
        tol: float,
        max_iter: int,
        start: np.ndarray | None,
    ) -> SvrFit:
        targets = np.arange(self.y.shape[1]) if targets is None else np.asarray(targets, dtype=int)
        m = targets.size
        c = np.broadcast_to(np.asarray(c, dtype=float), (m,)).copy()
        eps = np.broadcast_to(np.asarray(eps, dtype=float), (m,)).copy()
        y = self.y[:, targets]
        best = _Best(np.zeros((self.p + 1, m)), np.full(m, np.inf), np.full(m, np.inf), np.zeros(m, dtype=int))
        theta = np.zeros((self.p + 1, m)) if start is None else np.array(start, dtype=float)
        z = y - self.a @ theta
        u = np.zeros((self.n, m))
        steps = np.round(RHO_STEPS_PER_DECADE * np.log10(10.0 * np.maximum(c, 1e-3))).astype(int)
        active = np.arange(m)  # the columns still running; the working arrays hold only them
        iteration = 0
        while active.size and iteration < max_iter:
            rho = _rho(steps)
            q = rho * (self.a.T @ (y - z - u))
            for step in np.unique(steps):
                same = steps == step
                theta[:, same] = la.cho_solve(self._factor(int(step)), q[:, same], check_finite=False)
            fitted = self.a @ theta
            relaxed = RELAX * fitted + (1.0 - RELAX) * (y - z)
            v = y - relaxed - u
            width = c / rho
            # the loss's proximal map: the part of v beyond eps shrinks by width
            z_old, z = z, v - np.clip(v - np.clip(v, -eps, eps), -width, width)
            u = u + relaxed + z - y
            iteration += 1
            if iteration % BALANCE_EVERY == 0:
                u = self._balance(fitted, z, z_old, u, y, steps)
            if iteration % CHECK_EVERY == 0 or iteration == max_iter:
                self._check(active, theta, fitted, u, y, c, eps, _rho(steps), best, iteration)
                keep = best.gap[active] > tol
                if not keep.all():
                    active, theta, z, u, y, c, eps, steps = (
                        active[keep],
                        theta[:, keep],
                        z[:, keep],
                        u[:, keep],
                        y[:, keep],
                        c[keep],
                        eps[keep],
                        steps[keep],
                    )
        return SvrFit(best.theta[: self.p], best.theta[self.p], best.primal, best.gap, best.iterations)

    def _balance(self, fitted, z, z_old, u, y, steps) -> np.ndarray:  # type: ignore[no-untyped-def]
        """OSQP-style residual balancing: rho follows the square root of the ratio of primal to
        dual residual, in quarter decades, when the two are more than a decade apart."""
        rho = _rho(steps)
        prim = np.linalg.norm(fitted + z - y, axis=0)
        dual = rho * np.linalg.norm(self.a.T @ (z - z_old), axis=0)
        ratio = prim / np.maximum(dual, 1e-300)
        move = np.where(
            (ratio > 10.0) | (ratio < 0.1),
            np.clip(np.round(0.5 * RHO_STEPS_PER_DECADE * np.log10(np.maximum(ratio, 1e-300))), -12, 12),
            0,
        ).astype(int)
        steps += move
        return np.asarray(u / _rho(move))  # the scaled multiplier u = lambda / rho follows rho

    def _check(self, active, theta, fitted, u, y, c, eps, rho, best, iteration) -> None:  # type: ignore[no-untyped-def]
        """The certified gap: the lowest primal seen (an upper bound on the optimum) against the
        dual at ADMM's multipliers made feasible (a lower bound)."""
        primal = self.primal(theta, y, c, eps, fitted)
        lower = self.dual(self.feasible_dual(-rho * u, c), y, eps)
        better = primal < best.primal[active]
        best.primal[active[better]], best.theta[:, active[better]] = primal[better], theta[:, better]
        top = best.primal[active]
        gap = np.maximum(top - lower, 0.0) / np.maximum(1.0, np.abs(top))
        best.gap[active] = np.minimum(best.gap[active], gap)
        best.iterations[active] = iteration


def _rho(steps: np.ndarray | int) -> np.ndarray:
    return np.asarray(10.0 ** (np.asarray(steps, dtype=float) / RHO_STEPS_PER_DECADE))


@dataclass
class _Best:
    theta: np.ndarray
    primal: np.ndarray
    gap: np.ndarray
    iterations: np.ndarray
