"""The epsilon-SVR fit reaches its own optimum: against an interior-point solve of the same QP."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from boiler_ctrl.core.svr import SvrProblem


def _exact_primal(x: np.ndarray, y: np.ndarray, c: float, eps: float) -> float:
    """min 1/2 |w|^2 + c sum t  s.t.  t >= |y - x w - b| - eps, t >= 0, by Clarabel (to ~1e-8)."""
    import clarabel

    n, p = x.shape
    # variables: w (p), b, t (n)
    a = np.hstack([x, np.ones((n, 1))])
    eye = sp.identity(n, format="csc")
    zeros = sp.csc_matrix((n, p + 1))
    constraints = sp.vstack(
        [
            sp.hstack([-sp.csc_matrix(a), -eye]),  # y - a theta - eps <= t
            sp.hstack([sp.csc_matrix(a), -eye]),  # a theta - y - eps <= t
            sp.hstack([zeros, -eye]),  # t >= 0
        ],
        format="csc",
    )
    rhs = np.concatenate([eps - y, eps + y, np.zeros(n)])
    p_matrix = sp.block_diag([sp.identity(p), sp.csc_matrix((1 + n, 1 + n))], format="csc")
    q = np.concatenate([np.zeros(p + 1), np.full(n, c)])
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    solution = clarabel.DefaultSolver(
        p_matrix, q, constraints, rhs, [clarabel.NonnegativeConeT(3 * n)], settings
    ).solve()
    assert str(solution.status) == "Solved"
    return float(solution.obj_val)


@pytest.mark.parametrize(("c", "eps"), [(0.01, 0.0), (0.1, 0.1), (1.0, 0.0), (10.0, 0.3)])
def test_the_certified_gap_bounds_the_distance_to_the_exact_optimum(c, eps):
    rng = np.random.default_rng(7)
    n, p = 300, 8
    x = rng.normal(size=(n, p))
    x[:, 1] = x[:, 0] + 0.01 * rng.normal(size=n)  # collinear, as lagged plant features are
    y = x @ rng.normal(size=p) + 0.5 * rng.standard_t(3, size=n)  # heavy tails: the l1 loss matters
    y = (y - y.mean()) / y.std()
    tol = 1e-4
    fit = SvrProblem(x, y[:, None]).fit(np.array([c]), np.array([eps]), tol=tol)
    exact = _exact_primal(x, y, c, eps)
    assert fit.gap[0] <= tol
    # the fit's objective is within its certified gap of the optimum (and not below it)
    assert exact - 1e-6 * max(1.0, exact) <= fit.primal[0] <= exact + tol * max(1.0, exact)


def test_many_columns_solve_as_each_alone():
    rng = np.random.default_rng(8)
    x = rng.normal(size=(400, 6))
    y = np.column_stack([x @ rng.normal(size=6) + rng.normal(size=400) for _ in range(2)])
    problem = SvrProblem(x, y)
    c, eps, targets = np.array([0.1, 1.0, 0.1, 1.0]), np.array([0.0, 0.0, 0.2, 0.2]), np.array([0, 1, 1, 0])
    together = problem.fit(c, eps, targets=targets, tol=1e-6)
    for j in range(4):
        alone = SvrProblem(x, y[:, [targets[j]]]).fit(c[j : j + 1], eps[j : j + 1], tol=1e-6)
        assert abs(together.primal[j] - alone.primal[0]) <= 2e-6 * max(1.0, alone.primal[0])
