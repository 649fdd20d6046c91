"""``boiler-ctrl bench control``: the controller against the best the plant allows, per seed.

Three runs on the twin, each seed the same disturbances: base control alone, the controller (the
learned models, compensation, OSQP with the validity region) and the true-gain QP
(``twin.oracle``: the same objective and constraints driven by the twin's true local gains, no
validity region). For each KPI the controller's change from base control is divided by the
true-gain QP's: ``fraction_of_oracle`` 1 means the learned models lose nothing.

Also per run: the share of ticks with the true (process) O2 of either side below the configured
floor, commands outside bounds or move limits, the largest move the plant applied in one tick
over its limit, and the ticks where OSQP gave up (a hold).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from boiler_ctrl.bench import machine_info, write_results
from boiler_ctrl.core.catalog import Catalog
from boiler_ctrl.core.config import ControllerConfig
from boiler_ctrl.core.kpis import limit_violations, plant_kpis
from boiler_ctrl.core.model import LinearModelSet
from boiler_ctrl.twin.closed_loop import LoopResult, run_loop
from boiler_ctrl.twin.oracle import OraclePolicy

KPIS = ("zone_temperature_std_degc", "o2_side_difference_pct", "mean_o2_pct", "mean_temperature_degc")
RELATIVE = {"zone_temperature_std_degc", "o2_side_difference_pct", "mean_o2_pct"}  # in %; temperature in degC
RUNS = ("base", "controller", "true_gain_qp")
FLOOR_RESOLUTION_PCT = 1e-3  # "below the floor" means by more than this: the yardstick sits on it


def o2_floor(catalog: Catalog, config: ControllerConfig) -> float:
    """The configured lower limit of the flue O2 group (the highest of its members'), or NaN."""
    o2 = set(catalog.groups["flue_o2"].members) if "flue_o2" in catalog.groups else set()
    floors = [o.lower for o in config.outputs if catalog.targets[o.target] in o2 and math.isfinite(o.lower)]
    return max(floors) if floors else math.nan


def run_facts(catalog: Catalog, config: ControllerConfig, run: LoopResult, online: np.ndarray) -> dict[str, Any]:
    """KPIs over ``online`` ticks and the safety facts of one run."""
    u_cols = catalog.columns(catalog.controllables)
    applied = run.frames[:, u_cols]
    both = online[1:] & online[:-1]
    moves = np.abs(np.diff(applied, axis=0))[both] / config.max_move_per_tick
    floor = o2_floor(catalog, config)
    assert run.true_o2_pct is not None
    below = (
        (run.true_o2_pct[online] < floor - FLOOR_RESOLUTION_PCT).any(axis=1)
        if math.isfinite(floor)
        else np.zeros(0, dtype=bool)
    )
    facts: dict[str, Any] = dict(plant_kpis(catalog, run.frames[online]))
    facts["o2_below_min_fraction"] = float(below.mean()) if below.size else math.nan
    facts["plant_largest_move_over_limit"] = float(moves.max()) if moves.size else 0.0
    facts["commands"] = len(run.commands)
    facts["commands_outside_limits"] = (
        limit_violations(
            catalog,
            config.max_move_per_tick,
            np.array([c for _, c, _ in run.commands]),
            np.array([u for _, _, u in run.commands]),
        )
        if run.commands
        else 0
    )
    facts["solver_holds"] = len(run.solver_holds)
    facts["tick_reasons"] = dict(run.reasons)
    return facts


def changes(base: dict[str, Any], run: dict[str, Any]) -> dict[str, float]:
    return {
        k: (100.0 * (run[k] - base[k]) / base[k] if k in RELATIVE else run[k] - base[k])
        for k in KPIS
        if k in base and k in run
    }


def run_seed(
    catalog: Catalog,
    config: ControllerConfig,
    model: LinearModelSet,
    days: float,
    seed: int,
    progress: Callable[[int], None] | None = None,
) -> tuple[dict[str, Any], dict[str, LoopResult]]:
    runs = {
        "base": run_loop(catalog, config, None, days, seed, progress=progress),
        "controller": run_loop(catalog, config, model, days, seed, progress=progress),
        "true_gain_qp": run_loop(
            catalog, config, None, days, seed, progress=progress, policy=OraclePolicy(catalog, config)
        ),
    }
    online = runs["base"].online & runs["controller"].online & runs["true_gain_qp"].online
    facts = {name: run_facts(catalog, config, run, online) for name, run in runs.items()}
    change = {name: changes(facts["base"], facts[name]) for name in ("controller", "true_gain_qp")}
    fraction = {
        k: change["controller"][k] / change["true_gain_qp"][k] if change["true_gain_qp"][k] else math.nan
        for k in change["controller"]
    }
    return {
        "seed": seed,
        "ticks_running": int(online.sum()),
        "runs": facts,
        "change": change,
        "fraction_of_oracle": fraction,
    }, runs


def run(
    catalog: Catalog,
    config: ControllerConfig,
    model: LinearModelSet,
    days: float,
    seeds: Sequence[int],
    out: Path,
    progress: Callable[[int], None] | None = None,
    model_source: str = "",
) -> dict[str, Any]:
    out.mkdir(parents=True, exist_ok=True)
    per_seed = []
    for seed in seeds:
        result, runs = run_seed(catalog, config, model, days, seed, progress)
        per_seed.append(result)
        _plot(catalog, runs, out / f"seed_{seed}.png", seed)
    average = {
        "change": {
            name: {k: float(np.mean([s["change"][name][k] for s in per_seed])) for k in per_seed[0]["change"][name]}
            for name in ("controller", "true_gain_qp")
        },
        "fraction_of_oracle": {
            k: float(np.mean([s["fraction_of_oracle"][k] for s in per_seed])) for k in per_seed[0]["fraction_of_oracle"]
        },
        **{
            f"{name}_{fact}": float(np.mean([s["runs"][name][fact] for s in per_seed]))
            for name in RUNS
            for fact in (
                "o2_below_min_fraction",
                "plant_largest_move_over_limit",
                "commands_outside_limits",
                "solver_holds",
            )
        },
    }
    results = {
        "days": days,
        "seeds": list(seeds),
        "model": model_source,
        "o2_floor_pct": o2_floor(catalog, config),
        "per_seed": per_seed,
        "average": average,
        "machine": machine_info(),
    }
    write_results(out, results, _markdown(results))
    return results


def _markdown(results: dict[str, Any]) -> str:
    lines = [
        f"# Control benchmark: the controller against the true-gain QP ({results['days']:g} days per seed)",
        "",
        f"Model: {results['model']}. O2 floor {results['o2_floor_pct']:g} % (true process O2, either side).",
        "",
        "| seed | KPI | controller change | true-gain QP change | fraction of oracle |",
        "|---|---|---|---|---|",
    ]
    for s in results["per_seed"]:
        for k in s["fraction_of_oracle"]:
            unit = "%" if k in RELATIVE else "degC"
            lines.append(
                f"| {s['seed']} | {k} | {s['change']['controller'][k]:+.1f} {unit} | "
                f"{s['change']['true_gain_qp'][k]:+.1f} {unit} | {s['fraction_of_oracle'][k]:.2f} |"
            )
    lines += [
        "",
        "| seed | run | true O2 below floor (share of ticks) | commands | outside limits | plant-side largest move / limit | solver holds |",
        "|---|---|---|---|---|---|---|",
    ]
    for s in results["per_seed"]:
        for name in RUNS:
            r = s["runs"][name]
            lines.append(
                f"| {s['seed']} | {name} | {r['o2_below_min_fraction']:.3f} | {r['commands']} | "
                f"{r['commands_outside_limits']} | {r['plant_largest_move_over_limit']:.3f} | {r['solver_holds']} |"
            )
    avg = results["average"]["fraction_of_oracle"]
    lines += ["", "Average fraction of oracle: " + ", ".join(f"{k} {v:.2f}" for k, v in avg.items()), ""]
    return "\n".join(lines)


def _plot(catalog: Catalog, runs: dict[str, LoopResult], out: Path, seed: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    group = catalog.groups.get("zone_temperatures")
    zones = catalog.columns(group.members) if group is not None else np.zeros(0, dtype=int)
    fig, axes = plt.subplots(2, 3, figsize=(15, 6), sharex=True, sharey="row")
    for col, name in enumerate(RUNS):
        run = runs[name]
        days = (run.stamps_ns - run.stamps_ns[0]) / 86_400e9
        if len(zones):
            axes[0, col].plot(days, np.where(run.online, run.frames[:, zones].std(axis=1), np.nan), lw=0.5)
        assert run.true_o2_pct is not None
        axes[1, col].plot(days, np.where(run.online[:, None], run.true_o2_pct, np.nan), lw=0.5)
        axes[0, col].set_title(name.replace("_", " "))
        axes[1, col].set_xlabel("plant days")
    axes[0, 0].set_ylabel("zone temperature std (degC)")
    axes[1, 0].set_ylabel("true O2 per side (%)")
    fig.suptitle(f"seed {seed}: base control, controller, true-gain QP")
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
