"""``boiler-ctrl bench optimizer``: the paper's Table 3 on our data, OSQP against the alternatives.

Every solver minimises the same penalised objective over the same hard limits on each tick of the
chronological test split (last 15 %): the configured objective plus the soft output-limit
penalty, subject to bounds, move limits and sums. OSQP and the interior-point solver (Clarabel,
the paper's IPC) run every tick; SLSQP (the paper's SQP) a regular subsample; differential
evolution (scipy), particle swarm and a genetic algorithm (pymoo) the first tick(s) with a
wall-clock budget per tick: by default the tick interval, as the paper gave them (432 s; the run
then takes about 8 minutes). A heuristic counts as converged on a tick when it stopped by its own
criterion before the budget and its answer meets the limits to 1e-6.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp

from boiler_ctrl.bench import machine_info, percentiles_s, write_results
from boiler_ctrl.core.catalog import Catalog
from boiler_ctrl.core.config import ControllerConfig
from boiler_ctrl.core.history import PlantHistory
from boiler_ctrl.core.model import LinearModelSet
from boiler_ctrl.core.predictor import OnlinePredictor
from boiler_ctrl.core.qp import (
    SLACK_LINEAR,
    SLACK_QUADRATIC,
    OsqpController,
    QPBuilder,
    TickBounds,
    TickProblem,
    objective_value,
)
from boiler_ctrl.core.training import SPLIT, split_rows

FEASIBLE_TOL = 1e-6


def penalised_objective(builder: QPBuilder, u: np.ndarray, problem: TickProblem) -> float:
    """The objective every solver minimises: configured terms plus the soft output-limit penalty."""
    predicted = builder.gain @ u + problem.offset
    value = objective_value(builder.config, builder.limits, predicted, u, problem.u_now)
    if builder.n_s:
        p = predicted[builder.out_targets]
        violation = np.maximum(0.0, np.maximum(builder.out_lower - p, p - builder.out_upper))
        value += float(SLACK_LINEAR * violation.sum() + SLACK_QUADRATIC * (violation**2).sum())
    return value


def violation(builder: QPBuilder, u: np.ndarray, limits: TickBounds) -> float:
    worst = float(np.max(np.maximum(limits.box_lo - u, u - limits.box_hi), initial=0.0))
    totals = builder.sum_matrix @ u
    return max(worst, float(np.max(np.maximum(limits.sum_lo - totals, totals - limits.sum_hi), initial=0.0)))


def _clarabel(builder: QPBuilder, problem: TickProblem, limits: TickBounds) -> tuple[np.ndarray, float, str]:
    import clarabel

    q, lo, hi = builder.vectors(problem, limits)
    a = builder.A.toarray()
    eq = np.isfinite(lo) & np.isfinite(hi) & (np.abs(hi - lo) < 1e-12)
    up = np.isfinite(hi) & ~eq
    down = np.isfinite(lo) & ~eq
    a_cone = np.vstack([a[eq], a[up], -a[down]])
    b_cone = np.concatenate([lo[eq], hi[up], -lo[down]])
    cones = [clarabel.ZeroConeT(int(eq.sum())), clarabel.NonnegativeConeT(int(up.sum() + down.sum()))]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    start = time.perf_counter()
    solver = clarabel.DefaultSolver(sp.csc_matrix(builder.P), q, sp.csc_matrix(a_cone), b_cone, cones, settings)
    solution = solver.solve()
    elapsed = time.perf_counter() - start
    d = np.asarray(solution.x[: builder.n_u])
    return problem.u_now + builder.var_scale * d, elapsed, str(solution.status)


def _scipy_constraints(builder: QPBuilder, limits: TickBounds) -> list[Any]:
    from scipy.optimize import LinearConstraint

    # SLSQP wants equalities and inequalities in separate constraint objects
    equal = limits.sum_lo == limits.sum_hi
    return [
        LinearConstraint(builder.sum_matrix[rows], limits.sum_lo[rows], limits.sum_hi[rows])
        for rows in (equal, ~equal)
        if rows.any()
    ]


def _slsqp(builder: QPBuilder, problem: TickProblem, limits: TickBounds) -> tuple[np.ndarray, float, bool]:
    from scipy.optimize import minimize

    start = time.perf_counter()
    result = minimize(
        lambda u: penalised_objective(builder, u, problem),
        np.clip(problem.u_now, limits.box_lo, limits.box_hi),
        method="SLSQP",
        bounds=list(zip(limits.box_lo, limits.box_hi, strict=True)),
        constraints=_scipy_constraints(builder, limits),
        options={"maxiter": 500, "ftol": 1e-10},
    )
    return np.asarray(result.x), time.perf_counter() - start, bool(result.success)


def _penalty_objective(builder: QPBuilder, problem: TickProblem, limits: TickBounds) -> Any:
    """For the heuristics, which cannot hold an equality: the sums enter as a steep penalty."""

    def f(u: np.ndarray) -> float:
        return penalised_objective(builder, u, problem) + 1e4 * violation(builder, u, limits)

    return f


def _differential_evolution(
    builder: QPBuilder, problem: TickProblem, limits: TickBounds, budget_s: float
) -> tuple[np.ndarray, float, bool]:
    from scipy.optimize import differential_evolution

    start = time.perf_counter()
    timed_out = False

    def stop(*_: Any) -> bool:
        nonlocal timed_out
        timed_out = time.perf_counter() - start > budget_s
        return timed_out

    result = differential_evolution(
        _penalty_objective(builder, problem, limits),
        list(zip(limits.box_lo, limits.box_hi, strict=True)),
        maxiter=100_000,
        tol=1e-8,
        seed=0,
        polish=False,
        callback=stop,
    )
    return np.asarray(result.x), time.perf_counter() - start, bool(result.success) and not timed_out


def _pymoo(
    algorithm_name: str, builder: QPBuilder, problem: TickProblem, limits: TickBounds, budget_s: float
) -> tuple[np.ndarray, float, bool]:
    from pymoo.algorithms.soo.nonconvex.ga import GA
    from pymoo.algorithms.soo.nonconvex.pso import PSO
    from pymoo.core.problem import Problem
    from pymoo.optimize import minimize
    from pymoo.termination.default import DefaultSingleObjectiveTermination

    objective = _penalty_objective(builder, problem, limits)

    class _Tick(Problem):  # type: ignore[misc]
        def __init__(self) -> None:
            super().__init__(n_var=builder.n_u, n_obj=1, xl=limits.box_lo, xu=limits.box_hi)

        def _evaluate(self, x: np.ndarray, out: dict[str, Any], *args: Any, **kwargs: Any) -> None:
            out["F"] = np.array([objective(row) for row in x])

    algorithm = PSO(pop_size=40) if algorithm_name == "pso" else GA(pop_size=60, eliminate_duplicates=True)
    termination = DefaultSingleObjectiveTermination(ftol=1e-8, period=30, n_max_gen=100_000, n_max_evals=10**9)
    start = time.perf_counter()
    deadline = start + budget_s

    class _Budget:
        def __init__(self) -> None:
            self.timed_out = False

        def __call__(self, algo: Any) -> None:
            if time.perf_counter() > deadline:
                self.timed_out = True
                algo.termination.force_termination = True

    budget = _Budget()
    result = minimize(_Tick(), algorithm, termination, seed=0, callback=budget, verbose=False)
    return np.asarray(result.X), time.perf_counter() - start, not budget.timed_out


def run(
    history: PlantHistory,
    catalog: Catalog,
    config: ControllerConfig,
    model: LinearModelSet,
    out: Path,
    *,
    slsqp_every: int = 20,
    heuristic_ticks: int = 1,
    heuristic_budget_s: float | None = None,
) -> dict[str, Any]:
    _, _, test_rows = split_rows(history, SPLIT)
    budget_s = float(catalog.tick_s) if heuristic_budget_s is None else heuristic_budget_s  # the paper's
    predictor = OnlinePredictor(model, catalog, config.compensation_window)
    osqp_ctl = OsqpController(catalog, config, predictor.affine.gain, model.validity)
    builder = osqp_ctl.builder
    # the paper's open-loop quantities, where the catalog has them (targets of those kinds)
    zones = [catalog.targets.index(m) for m in catalog.of_kind("zone_temperature") if m in catalog.targets]
    o2 = [catalog.targets.index(m) for m in catalog.of_kind("flue_o2") if m in catalog.targets]
    target_cols = catalog.columns(catalog.targets)

    records: dict[str, dict[str, list[float]]] = {
        name: {"time": [], "objective": [], "converged": [], "tick": [], "hit_budget": []}
        for name in ("osqp", "ipc_clarabel", "slsqp", "de", "pso", "ga")
    }
    gaps: list[float] = []
    osqp_iterations: list[int] = []
    osqp_certified: list[bool] = []
    optimised, recorded = [], []
    warm_up = predictor.compensator.window  # ticks before the test block: the compensator full at its start
    start_row = max(int(test_rows[0]) - model.layout.window - warm_up, 0)
    tick = 0
    for row in range(start_row, int(test_rows[-1])):
        prediction = predictor.observe(int(history.stamps_ns[row]), history.values[row])
        if prediction is None or row < test_rows[0]:
            continue
        problem = TickProblem(prediction.offset, prediction.u_now, history.values[row])
        limits = builder.bounds(problem)
        if np.any(limits.box_lo > limits.box_hi):
            continue  # unit tripped or outside its envelope: no tick to optimise
        solution = osqp_ctl.solve(problem)
        j_osqp = penalised_objective(builder, solution.values, problem)
        records["osqp"]["time"].append(solution.solve_time_s)
        records["osqp"]["objective"].append(j_osqp)
        records["osqp"]["converged"].append(float(solution.accepted))
        records["osqp"]["tick"].append(tick)
        osqp_iterations.append(solution.iterations)
        osqp_certified.append(solution.optimality_gap <= config.solver.optimality_tol)
        u_ipc, t_ipc, status = _clarabel(builder, problem, limits)
        j_ipc = penalised_objective(builder, u_ipc, problem)
        records["ipc_clarabel"]["time"].append(t_ipc)
        records["ipc_clarabel"]["objective"].append(j_ipc)
        records["ipc_clarabel"]["converged"].append(
            float(status == "Solved" and violation(builder, u_ipc, limits) < FEASIBLE_TOL)
        )
        records["ipc_clarabel"]["tick"].append(tick)
        if solution.accepted:
            gaps.append(abs(j_osqp - j_ipc) / max(1.0, abs(j_ipc)))
            optimised.append(builder.gain @ solution.values + prediction.offset)
            recorded.append(history.values[row + 1, target_cols])
        if tick % slsqp_every == 0:
            u, t, ok = _slsqp(builder, problem, limits)
            _record(
                records["slsqp"],
                tick,
                t,
                penalised_objective(builder, u, problem),
                ok and violation(builder, u, limits) < FEASIBLE_TOL,
            )
        if tick < heuristic_ticks:
            for name in ("de", "pso", "ga"):
                print(
                    f"bench optimizer: {_LABELS[name]} on tick {tick + 1} of {heuristic_ticks}, budget {budget_s:g} s",
                    file=sys.stderr,
                    flush=True,
                )
                if name == "de":
                    u, t, stopped = _differential_evolution(builder, problem, limits, budget_s)
                else:
                    u, t, stopped = _pymoo(name, builder, problem, limits, budget_s)
                _record(
                    records[name],
                    tick,
                    t,
                    penalised_objective(builder, u, problem),
                    stopped and violation(builder, u, limits) < FEASIBLE_TOL,
                )
                records[name]["hit_budget"].append(float(not stopped))
        tick += 1

    table = {name: _summary(rec, records["osqp"]["objective"]) for name, rec in records.items() if rec["time"]}
    improvement = _improvement(np.array(optimised), np.array(recorded), zones, o2)
    osqp_p99 = table["osqp"]["p99_s"]
    slsqp_median = table.get("slsqp", {}).get("median_s", float("nan"))
    results = {
        "ticks": tick,
        "solvers": table,
        "osqp_max_relative_gap_to_ipc": float(max(gaps)) if gaps else float("nan"),
        "osqp_speedup_over_slsqp_median": slsqp_median / table["osqp"]["median_s"],
        "osqp_iterations_median": float(np.median(osqp_iterations)),
        "osqp_iterations_p99": float(np.percentile(osqp_iterations, 99)),
        "osqp_certified_fraction": float(np.mean(osqp_certified)),
        "targets": {
            "osqp_p99_under_1ms": osqp_p99 < 1e-3,
            "osqp_gap_within_1e-4": bool(gaps) and max(gaps) <= 1e-4,
            "osqp_100x_faster_than_slsqp": slsqp_median / table["osqp"]["median_s"] >= 100,
        },
        "improvement_over_recorded": improvement,
        "settings": {
            "slsqp_every": slsqp_every,
            "heuristic_ticks": heuristic_ticks,
            "heuristic_budget_s": budget_s,
        },
        "machine": machine_info(),
    }
    out.mkdir(parents=True, exist_ok=True)
    _plot(records, out / "objective_per_tick.png")
    write_results(out, results, _markdown(results))
    return results


def _record(rec: dict[str, list[float]], tick: int, seconds: float, objective: float, converged: bool) -> None:
    rec["time"].append(seconds)
    rec["objective"].append(objective)
    rec["converged"].append(float(converged))
    rec["tick"].append(tick)


def _summary(rec: dict[str, list[float]], osqp_objective: list[float]) -> dict[str, float]:
    """Table 3's columns, and, since the other solvers see a subset of the ticks, their mean
    objective above OSQP's on the same ticks (positive: worse)."""
    objective = np.array(rec["objective"])
    summary = {
        **percentiles_s(rec["time"]),
        "objective_mean": float(objective.mean()),
        "objective_min": float(objective.min()),
        "objective_max": float(objective.max()),
        "objective_std": float(objective.std()),
        "converged_fraction": float(np.mean(rec["converged"])),
        "objective_above_osqp_same_ticks": float(
            np.mean(objective - np.array(osqp_objective)[np.array(rec["tick"], dtype=np.intp)])
        ),
    }
    if rec["hit_budget"]:
        summary["hit_budget_fraction"] = float(np.mean(rec["hit_budget"]))
    return summary


def _improvement(optimised: np.ndarray, recorded: np.ndarray, zones: list[int], o2: list[int]) -> dict[str, Any]:
    if optimised.size == 0 or not zones or not o2:
        return {}

    def kpis(values: np.ndarray) -> dict[str, float]:
        return {
            "zone_temperature_std_degc": float(values[:, zones].std(axis=1).mean()),
            "o2_side_difference_pct": float(np.abs(values[:, o2].max(axis=1) - values[:, o2].min(axis=1)).mean()),
            "mean_temperature_degc": float(values[:, zones].mean()),
            "mean_o2_pct": float(values[:, o2].mean()),
        }

    before, after = kpis(recorded), kpis(optimised)
    return {
        "recorded": before,
        "optimised_prediction": after,
        "temperature_std_reduction_pct": 100
        * (1 - after["zone_temperature_std_degc"] / before["zone_temperature_std_degc"]),
        "o2_difference_reduction_pct": 100 * (1 - after["o2_side_difference_pct"] / before["o2_side_difference_pct"]),
        "mean_temperature_change_degc": after["mean_temperature_degc"] - before["mean_temperature_degc"],
        "mean_o2_reduction_pct": 100 * (1 - after["mean_o2_pct"] / before["mean_o2_pct"]),
        "paper": {
            "temperature_std_reduction_pct": 42.5,
            "o2_difference_reduction_pct": 61.5,
            "mean_temperature_change_degc": 32.0,
            "mean_o2_reduction_pct": 38.6,
        },
    }


_LABELS = {
    "osqp": "OSQP",
    "ipc_clarabel": "IPC (Clarabel)",
    "slsqp": "SQP (SLSQP)",
    "de": "DE (scipy)",
    "pso": "PSO (pymoo)",
    "ga": "GA (pymoo)",
}
_PAPER = {
    "ipc_clarabel": "0.16 s, mean 0.085",
    "slsqp": "159 s, mean 0.117",
    "de": "81.5 s, mean 0.127",
    "pso": "N/C",
    "ga": "N/C",
}


def _markdown(results: dict[str, Any]) -> str:
    lines = [
        "# Optimizer benchmark (paper Table 3, on the twin's test split)",
        "",
        f"{results['ticks']} ticks. Heuristics: {results['settings']['heuristic_ticks']} ticks, "
        f"{results['settings']['heuristic_budget_s']:g} s budget per tick; SLSQP every {results['settings']['slsqp_every']}th tick.",
        "",
        "| solver | ticks | median time (s) | p99 time (s) | objective mean | min | max | std | above OSQP, same ticks | converged | paper |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, row in results["solvers"].items():
        conv = f"{row['converged_fraction']:.0%}" if row["converged_fraction"] > 0 else "N/C"
        if row["converged_fraction"] == 0 and "hit_budget_fraction" in row:
            conv += " (out of time)" if row["hit_budget_fraction"] > 0 else " (stopped, limits not met)"
        lines.append(
            f"| {_LABELS[name]} | {row['n']} | {row['median_s']:.3g} | {row['p99_s']:.3g} | {row['objective_mean']:.5g} | "
            f"{row['objective_min']:.5g} | {row['objective_max']:.5g} | {row['objective_std']:.4g} | "
            f"{row['objective_above_osqp_same_ticks']:+.3g} | {conv} | {_PAPER.get(name, '')} |"
        )
    lines += [
        "",
        f"OSQP largest relative objective gap to the interior-point optimum: {results['osqp_max_relative_gap_to_ipc']:.2e} (target 1e-4).",
        f"OSQP median speed-up over SLSQP: {results['osqp_speedup_over_slsqp_median']:.0f}x (target 100x).",
        f"OSQP ADMM iterations per tick: median {results['osqp_iterations_median']:.0f}, p99 {results['osqp_iterations_p99']:.0f}; "
        f"{results['osqp_certified_fraction']:.1%} of ticks certified optimal by the duality gap of a polished point; "
        "the others are OSQP's answer at refine_eps, uncertified.",
        f"Targets: {results['targets']}",
        "",
        "Objective values are this project's configured objective (config/controller.yaml), not the paper's scale.",
    ]
    imp = results["improvement_over_recorded"]
    if imp:
        lines += [
            "",
            "## Optimised predictions against the recorded next tick (open loop, as in the paper)",
            "",
            "| KPI | recorded | optimised prediction | change | paper |",
            "|---|---|---|---|---|",
            f"| zone temperature std (degC) | {imp['recorded']['zone_temperature_std_degc']:.2f} | {imp['optimised_prediction']['zone_temperature_std_degc']:.2f} | {-imp['temperature_std_reduction_pct']:+.1f} % | -42.5 % |",
            f"| O2 side difference (pct) | {imp['recorded']['o2_side_difference_pct']:.3f} | {imp['optimised_prediction']['o2_side_difference_pct']:.3f} | {-imp['o2_difference_reduction_pct']:+.1f} % | -61.5 % |",
            f"| mean temperature (degC) | {imp['recorded']['mean_temperature_degc']:.1f} | {imp['optimised_prediction']['mean_temperature_degc']:.1f} | {imp['mean_temperature_change_degc']:+.1f} degC | +32 degC |",
            f"| mean O2 (pct) | {imp['recorded']['mean_o2_pct']:.3f} | {imp['optimised_prediction']['mean_o2_pct']:.3f} | {-imp['mean_o2_reduction_pct']:+.1f} % | -38.6 % |",
            "",
            "These are the model's predictions at the optimum, one tick ahead with move limits, not plant results.",
        ]
    return "\n".join(lines) + "\n"


def _plot(records: dict[str, dict[str, list[float]]], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(12, 4.5))
    for name, rec in records.items():
        if rec["tick"]:
            style = "-" if len(rec["tick"]) > 50 else "o"
            ax.plot(rec["tick"], rec["objective"], style, lw=0.7, ms=4, label=_LABELS[name])
    ax.set_xlabel("tick of the test split")
    ax.set_ylabel("objective (lower is better)")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
