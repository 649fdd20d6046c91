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
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from boiler_ctrl.bench import machine_info, write_results
from boiler_ctrl.core.catalog import Catalog, Role
from boiler_ctrl.core.config import ControllerConfig
from boiler_ctrl.core.efficiency import efficiency_change
from boiler_ctrl.core.features import DataType
from boiler_ctrl.core.history import PlantHistory
from boiler_ctrl.core.kpis import LIMIT_RESOLUTION, Kpi, kpi_definitions, limit_shares, plant_kpis
from boiler_ctrl.core.model import LinearModelSet, save_model
from boiler_ctrl.core.reidentification import Evidence, GrowthPolicy, Verdict, grown_region, recorded_evidence
from boiler_ctrl.core.setup import limits_of, setup_of
from boiler_ctrl.core.training import train_models
from boiler_ctrl.twin.closed_loop import LoopResult, ModelPolicy, run_loop
from boiler_ctrl.twin.oracle import OraclePolicy
from boiler_ctrl.twin.plants import PLANTS, Plant, PlantSpec

RUNS = ("base", "controller", "true_gain_qp")
IDENTIFIED = "controller_identified"  # the controller retrained on history plus identification
REIDENTIFIED = "controller_reidentified"  # then a second identification, the region grown by the bounded step
IDENTIFY_SEED = 999  # the identification run's disturbances: not one of the evaluated seeds


def objective_kpis(catalog: Catalog, config: ControllerConfig) -> tuple[Kpi, ...]:
    """The KPIs the objective's terms ask for: what the fractions of the yardstick are of."""
    return tuple(k for k in kpi_definitions(catalog, config) if k.objective)


def o2_floor(catalog: Catalog, config: ControllerConfig) -> float:
    """The configured lower limit of the flue O2 analysers (catalog kind ``flue_o2``, whose true
    process value the twin knows; the highest of their limits), or NaN."""
    o2 = set(catalog.of_kind("flue_o2"))
    floors = [o.lower for o in config.outputs if catalog.targets[o.target] in o2 and math.isfinite(o.lower)]
    return max(floors) if floors else math.nan


def run_facts(catalog: Catalog, config: ControllerConfig, run: LoopResult, online: np.ndarray) -> dict[str, Any]:
    """KPIs over ``online`` ticks and the safety facts of one run."""
    u_cols = catalog.columns(catalog.controllables)
    applied = run.frames[:, u_cols]
    commanded = np.zeros(len(applied), dtype=bool)
    commanded[[i + 1 for i, _, _ in run.commands if i + 1 < len(applied)]] = True  # applied from the command
    limits = limits_of(catalog, config)
    moves = np.abs(np.diff(applied, axis=0)) / limits.move_scale
    both = online[1:] & online[:-1]
    under_command = both & commanded[1:] & commanded[:-1]
    floor = o2_floor(catalog, config)
    assert run.true_o2_pct is not None
    below = (
        (run.true_o2_pct[online] < floor - LIMIT_RESOLUTION).any(axis=1)
        if math.isfinite(floor)
        else np.zeros(0, dtype=bool)
    )
    facts: dict[str, Any] = dict(plant_kpis(kpi_definitions(catalog, config), run.frames[online]))
    facts["o2_below_min_fraction"] = float(below.mean()) if below.size else math.nan
    assert run.true_targets is not None
    facts["true_beyond_limit_fraction"] = limit_shares(catalog, config, run.true_targets[online])
    # between two ticks the plant ran on commands; a shed to base control (a lost heartbeat) jumps
    # back to base control's own values, which the twin's base control does not make bumpless
    facts["plant_largest_move_over_limit"] = float(moves[under_command].max()) if under_command.any() else 0.0
    facts["plant_largest_move_over_limit_incl_sheds"] = float(moves[both].max()) if both.any() else 0.0
    # per group: the feeders' include the fuel master rescaling them to its demand, the dampers' do not
    facts["plant_largest_move_over_limit_by_group"] = {
        g.name: float(moves[under_command][:, [catalog.controllables.index(m) for m in g.members]].max())
        if under_command.any()
        else 0.0
        for g in catalog.groups.values()
        if g.role is Role.CONTROLLABLE
    }
    facts["plant_move_split_by_group"] = _move_split(catalog, config, run, online)
    facts["commands"] = len(run.commands)
    facts["commands_outside_limits"] = (
        limits.violating_rows(np.array([c for _, c, _ in run.commands]), np.array([u for _, _, u in run.commands]))
        if run.commands
        else 0
    )
    facts["solver_holds"] = len(run.solver_holds)
    facts["tick_reasons"] = dict(run.reasons)
    return facts


def _move_split(
    catalog: Catalog, config: ControllerConfig, run: LoopResult, online: np.ndarray
) -> dict[str, dict[str, float]]:
    """Per group, over its move limit: the largest move the controller asked for (its command
    against the values it saw) and the largest change the plant's base control added to a command
    when it applied it (a fuel master rescaling the feeders to its demand)."""
    # the next tick applied the command (online both ticks: a trip or a shed is not a move)
    under = [(i, c, u) for i, c, u in run.commands if i + 1 < len(run.frames) and online[i] and online[i + 1]]
    if not under:
        return {}
    u_cols, scale = catalog.columns(catalog.controllables), limits_of(catalog, config).move_scale
    asked = np.array([np.abs(c - u) for _, c, u in under]) / scale
    added = np.array([np.abs(run.frames[i + 1, u_cols] - c) for i, c, _ in under]) / scale
    split = {}
    for g in catalog.groups.values():
        if g.role is Role.CONTROLLABLE:
            idx = [catalog.controllables.index(m) for m in g.members]
            split[g.name] = {"commanded": float(asked[:, idx].max()), "base_control_added": float(added[:, idx].max())}
    return split


def outside_trained_range(run: LoopResult, model: LinearModelSet) -> float:
    """Share of commands with a controllable outside the range the model was identified on."""
    if not run.commands or model.validity is None:
        return 0.0
    commands = np.array([c for _, c, _ in run.commands])
    tol = 1e-9
    outside = (commands < model.validity.lower - tol) | (commands > model.validity.upper + tol)
    return float(outside.any(axis=1).mean())


def changes(kpis: Sequence[Kpi], base: dict[str, Any], run: dict[str, Any]) -> dict[str, float]:
    """Each KPI's change from base control: in % where it is relative, else in its unit."""
    return {
        k.key: (100.0 * (run[k.key] - base[k.key]) / base[k.key] if k.relative else run[k.key] - base[k.key])
        for k in kpis
        if k.key in base and k.key in run
    }


def run_seed(
    spec: PlantSpec,
    catalog: Catalog,
    config: ControllerConfig,
    models: dict[str, LinearModelSet],
    days: float,
    seed: int,
    progress: Callable[[int], None] | None = None,
) -> tuple[dict[str, Any], dict[str, LoopResult]]:
    """Base control, the true-gain QP, and one controller run per model (``models``: run name ->
    model) on one seed of the plant; each controller's KPI changes as a fraction of the
    true-gain QP's."""

    def plant() -> Plant:
        return spec.plant(catalog, days, seed)

    runs = {
        "base": run_loop(catalog, config, plant(), progress=progress),
        **{
            name: run_loop(catalog, config, plant(), ModelPolicy(setup_of(catalog, config, model)), progress)
            for name, model in models.items()
        },
        "true_gain_qp": run_loop(catalog, config, plant(), OraclePolicy(catalog, config), progress),
    }
    online = np.logical_and.reduce([run.online for run in runs.values()])
    facts = {name: run_facts(catalog, config, run, online) for name, run in runs.items()}
    for name, run in runs.items():
        facts[name]["efficiency"] = efficiency_change(catalog, runs["base"].frames[online], run.frames[online])
    for name, model in models.items():
        facts[name]["commands_outside_trained_range_fraction"] = outside_trained_range(runs[name], model)
    kpis = objective_kpis(catalog, config)
    change = {name: changes(kpis, facts["base"], facts[name]) for name in runs if name != "base"}
    fraction = {
        name: {
            k: change[name][k] / change["true_gain_qp"][k] if change["true_gain_qp"][k] else math.nan
            for k in change[name]
        }
        for name in models
    }
    return {
        "seed": seed,
        "ticks_running": int(online.sum()),
        "runs": facts,
        "change": change,
        "fraction_of_oracle": fraction["controller"],
        "fraction_of_oracle_by_run": fraction,
    }, runs


def identify(
    spec: PlantSpec,
    catalog: Catalog,
    config: ControllerConfig,
    model: LinearModelSet,
    history: PlantHistory,
    days: float,
    seed: int,
    progress: Callable[[int], None] | None = None,
    growth: GrowthPolicy | None = None,
) -> tuple[LinearModelSet, dict[str, Any], PlantHistory]:
    """``days`` of identification mode on the plant (seed ``seed``, after the history ends), then
    the models retrained on the history and the identification run together, as ``train`` does
    (with ``growth``, as ``train --previous``: the region grows from ``model``'s by the policy).
    Returns the model, the facts and the merged history."""
    start_ns = int(history.stamps_ns[-1]) + 86_400 * 10**9
    policy = ModelPolicy(setup_of(catalog, config, model), identifying=True)
    run = run_loop(catalog, config, spec.plant(catalog, days, seed, start_ns), policy, progress)
    facts = run_facts(catalog, config, run, run.online)
    facts["test_moves_dropped"] = policy.dropped
    merged = PlantHistory.from_unsorted(
        catalog.names,
        np.concatenate([history.stamps_ns, run.stamps_ns]),
        np.vstack([history.values, run.frames]),
        source="history + identification",
    )
    retrained, search = train_models(
        merged, catalog, DataType.C, source="identified", source_starts_ns=[int(run.stamps_ns[0])]
    )
    if growth is not None:
        region, decisions = grown_region(
            model.validity, retrained.validity, _evidence(catalog, model, run, policy), catalog, growth
        )
        retrained = replace(retrained, validity=region)
        facts["region_sides"] = {v.value: sum(d.verdict is v for d in decisions) for v in Verdict}
    facts["retrained_lags"] = search.lags
    facts["validity_before"] = model.validity.document(catalog.controllables)["group_sums"]
    facts["validity_after"] = retrained.validity.document(catalog.controllables)["group_sums"]
    return retrained, facts, merged


def _evidence(catalog: Catalog, model: LinearModelSet, run: LoopResult, policy: ModelPolicy) -> Evidence:
    """The identification run's compensated one-tick errors, as ``train`` takes them from a recording."""
    u_cols, y_cols = catalog.columns(catalog.controllables), catalog.columns(catalog.targets)
    index = {int(t): i for i, t in enumerate(run.stamps_ns)}
    ticks = [
        (index[t] + 1, offset)
        for t, offset in policy.offsets.items()
        if index[t] + 1 < len(run.stamps_ns) and run.online[index[t] + 1]  # a trip is no evidence
    ]
    gain = np.broadcast_to(policy.solver.setup.gain, (len(ticks), *policy.solver.setup.gain.shape))
    nxt = run.frames[[i for i, _ in ticks]]
    return recorded_evidence(model, gain, np.array([o for _, o in ticks]), nxt[:, u_cols], nxt[:, y_cols])


def train_model(catalog: Catalog, history: PlantHistory, source: str) -> LinearModelSet:
    """The models ``train`` would make from ``history`` (type C, the default search)."""
    return train_models(history, catalog, DataType.C, source=source)[0]


def run(
    catalog: Catalog,
    config: ControllerConfig,
    trials: Sequence[tuple[str, LinearModelSet, PlantHistory | None]],
    days: float,
    seeds: Sequence[int],
    out: Path,
    progress: Callable[[int], None] | None = None,
    identify_days: float = 0.0,
    reidentify_days: float = 0.0,
    spec: PlantSpec = PLANTS["twin"],
) -> dict[str, Any]:
    """Each trial (a label, a model and the history it was trained on) on every seed of the
    plant; with ``identify_days`` also the model retrained after an identification run, and
    with ``reidentify_days`` after a second one with its region grown by the bounded step of
    ``train --previous``. The worst case over trials and seeds is what the goals are held to."""
    out.mkdir(parents=True, exist_ok=True)
    results_of = []
    for label, model, history in trials:
        folder = out if len(trials) == 1 else out / f"history_{label}"
        results_of.append(
            run_trial(
                spec,
                catalog,
                config,
                model,
                days,
                seeds,
                folder,
                progress,
                label,
                history,
                identify_days,
                reidentify_days,
            )
        )
    if len(trials) == 1:
        return results_of[0]
    results = {
        "plant": spec.name,
        "days": days,
        "seeds": list(seeds),
        "trials": {label: r for (label, _, _), r in zip(trials, results_of, strict=True)},
        "worst": worst_case(results_of),
        "machine": machine_info(),
    }
    write_results(out, results, _worst_markdown(results))
    return results


def worst_case(trials: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Over every trial and seed, per controller run: the lowest fraction of the yardstick per
    KPI, the highest share of ticks with the true O2 below its floor, the most commands outside
    limits, and the most an identified model lost against the model before it (fraction points)."""
    worst: dict[str, Any] = {}
    for trial in trials:
        for s in trial["per_seed"]:
            for name, fractions in s["fraction_of_oracle_by_run"].items():
                entry = worst.setdefault(
                    name, {"fraction_of_oracle": {}, "o2_below_min_fraction": 0.0, "commands_outside_limits": 0}
                )
                for k, v in fractions.items():
                    entry["fraction_of_oracle"][k] = min(entry["fraction_of_oracle"].get(k, math.inf), v)
                facts = s["runs"][name]
                entry["o2_below_min_fraction"] = max(entry["o2_below_min_fraction"], facts["o2_below_min_fraction"])
                entry["commands_outside_limits"] = max(
                    entry["commands_outside_limits"], facts["commands_outside_limits"]
                )
            before = s["fraction_of_oracle_by_run"].get("controller", {})
            for name in (IDENTIFIED, REIDENTIFIED):
                after = s["fraction_of_oracle_by_run"].get(name)
                if after is None:
                    continue
                loss = worst[name].setdefault("largest_loss_against_before", {})
                for k in after:
                    loss[k] = max(loss.get(k, -math.inf), before[k] - after[k])
    return worst


def run_trial(
    spec: PlantSpec,
    catalog: Catalog,
    config: ControllerConfig,
    model: LinearModelSet,
    days: float,
    seeds: Sequence[int],
    out: Path,
    progress: Callable[[int], None] | None = None,
    model_source: str = "",
    history: PlantHistory | None = None,
    identify_days: float = 0.0,
    reidentify_days: float = 0.0,
) -> dict[str, Any]:
    """Every seed with the given model and, with ``identify_days`` and the ``history`` the model
    was trained on, also with the model retrained after an identification run; with
    ``reidentify_days``, also after a second one with that model, its region grown by the
    bounded step of ``train --previous``."""
    out.mkdir(parents=True, exist_ok=True)
    models = {"controller": model}
    identification: dict[str, Any] | None = None
    if identify_days > 0:
        if history is None:
            raise ValueError("identification needs the history the model was trained on")
        models[IDENTIFIED], identification, merged = identify(
            spec, catalog, config, model, history, identify_days, IDENTIFY_SEED, progress
        )
        identification.update(days=identify_days, seed=IDENTIFY_SEED, signal=config.identification.__dict__)
        identification["model_sha256"] = save_model(models[IDENTIFIED], out / "identified_model.json")
        if reidentify_days > 0:
            models[REIDENTIFIED], again, _ = identify(
                spec,
                catalog,
                config,
                models[IDENTIFIED],
                merged,
                reidentify_days,
                IDENTIFY_SEED + 1,
                progress,
                GrowthPolicy(),
            )
            again.update(days=reidentify_days, seed=IDENTIFY_SEED + 1, growth=GrowthPolicy().__dict__)
            again["model_sha256"] = save_model(models[REIDENTIFIED], out / "reidentified_model.json")
            identification["reidentification"] = again
    per_seed = []
    for seed in seeds:
        result, runs = run_seed(spec, catalog, config, models, days, seed, progress)
        per_seed.append(result)
        _plot(catalog, config, runs, out / f"seed_{seed}.png", seed)
    names = [n for n in runs if n != "base"]
    average = {
        "change": {
            name: {k: float(np.mean([s["change"][name][k] for s in per_seed])) for k in per_seed[0]["change"][name]}
            for name in names
        },
        "fraction_of_oracle": {
            name: {
                k: float(np.mean([s["fraction_of_oracle_by_run"][name][k] for s in per_seed]))
                for k in per_seed[0]["fraction_of_oracle_by_run"][name]
            }
            for name in models
        },
        **{
            f"{name}_{fact}": float(np.mean([s["runs"][name][fact] for s in per_seed]))
            for name in ["base", *names]
            for fact in (
                "o2_below_min_fraction",
                "plant_largest_move_over_limit",
                "commands_outside_limits",
                "solver_holds",
            )
        },
    }
    results = {
        "plant": spec.name,
        "days": days,
        "seeds": list(seeds),
        "model": model_source,
        "o2_floor_pct": o2_floor(catalog, config),
        "kpi_units": {k.key: "%" if k.relative else k.unit for k in objective_kpis(catalog, config)},
        "identification": identification,
        "per_seed": per_seed,
        "average": average,
        "machine": machine_info(),
    }
    write_results(out, results, _markdown(results))
    return results


def _worst_markdown(results: dict[str, Any]) -> str:
    trials = list(results["trials"])
    lines = [
        f"# Control benchmark on the {results['plant']} plant: {len(trials)} histories x {len(results['seeds'])} seeds",
        "",
        f"Histories (base control, each trained on by itself): {', '.join(trials)}; evaluation seeds "
        f"{', '.join(str(s) for s in results['seeds'])}, {results['days']:g} plant days each. Worst case over every "
        "history and seed: the lowest fraction of the true-gain QP's improvement per KPI, the highest share of "
        "ticks with the true O2 below its floor, and (identified models) the most a KPI's fraction fell against "
        "the model before identification.",
        "",
    ]
    kpis = list(next(iter(results["worst"].values()))["fraction_of_oracle"])
    lines += [
        "| run | " + " | ".join(kpis) + " | true O2 below floor | commands outside limits | largest loss vs before |"
    ]
    lines += ["|" + "---|" * (len(kpis) + 4)]
    for name, w in results["worst"].items():
        loss = w.get("largest_loss_against_before")
        loss_text = ", ".join(f"{k} {v:+.2f}" for k, v in loss.items()) if loss else ""
        cells = " | ".join(f"{w['fraction_of_oracle'][k]:.2f}" for k in kpis)
        lines.append(
            f"| {name} | {cells} | {100 * w['o2_below_min_fraction']:.1f} % | {w['commands_outside_limits']} | {loss_text} |"
        )
    lines += ["", "Per history and seed (fraction of the true-gain QP):", ""]
    lines += [
        "| history | seed | run | " + " | ".join(kpis) + " | true O2 below floor |",
        "|" + "---|" * (len(kpis) + 4),
    ]
    for label, trial in results["trials"].items():
        for s in trial["per_seed"]:
            for name, fractions in s["fraction_of_oracle_by_run"].items():
                cells = " | ".join(f"{fractions[k]:.2f}" for k in kpis)
                below = s["runs"][name]["o2_below_min_fraction"]
                lines.append(f"| {label} | {s['seed']} | {name} | {cells} | {100 * below:.1f} % |")
    return "\n".join(lines) + "\n"


def _markdown(results: dict[str, Any]) -> str:
    lines = [
        f"# Control benchmark: the controller against the true-gain QP ({results['days']:g} plant days per seed)",
        "",
        "Changes are from base control on the same seed: in % for the spread, side difference and mean O2, "
        "in degC for the mean temperature. Plant-side moves: the largest change of an applied value "
        "between two ticks under command, over its move limit (then including sheds to base control; "
        "the feeders' include the DCS fuel master rescaling them to its demand).",
        "",
        f"Model: {results['model']}. O2 floor {results['o2_floor_pct']:g} % (true process O2, either side).",
    ]
    ident = results["identification"]
    if ident:
        lines += [
            "",
            f"Identification: {ident['days']:g} plant days in identification mode (twin seed {ident['seed']}, test "
            f"signal {ident['signal']}), {ident['commands']} commands, {ident['commands_outside_limits']} outside "
            f"limits, {ident['test_moves_dropped']} test moves dropped, true O2 below floor on "
            f"{ident['o2_below_min_fraction']:.3f} of ticks; then retrained on history + identification "
            f"(lags {ident['retrained_lags']}). Trained range of each group's sum before -> after: "
            + ", ".join(
                f"{g} [{lo:.1f}, {hi:.1f}] -> [{ident['validity_after'][g][0]:.1f}, {ident['validity_after'][g][1]:.1f}]"
                for g, (lo, hi) in ident["validity_before"].items()
            )
            + ".",
        ]
        again = ident.get("reidentification")
        if again:
            lines += [
                "",
                f"Re-identification: {again['days']:g} more plant days in identification mode with the identified "
                f"model (twin seed {again['seed']}), {again['commands_outside_limits']} commands outside limits, true "
                f"O2 below floor on {again['o2_below_min_fraction']:.3f} of ticks; retrained with the region grown "
                f"from the identified model's by at most {again['growth']['max_step_fraction']:g} of its span per "
                f"side where the errors beyond stayed within {again['growth']['max_error_ratio']:g} x: sides "
                + ", ".join(f"{k} {v}" for k, v in again["region_sides"].items())
                + ".",
            ]
    first = results["per_seed"][0]
    controllers = list(first["fraction_of_oracle_by_run"])
    head = "| seed | KPI | " + " | ".join(f"{c} change" for c in controllers) + " | true-gain QP change | "
    head += " | ".join(f"{c} fraction" for c in controllers) + " |"
    lines += ["", head, "|" + "---|" * (3 + 2 * len(controllers))]
    units = results["kpi_units"]
    for s in results["per_seed"]:
        for k in s["fraction_of_oracle"]:
            unit = units[k]
            cells = " | ".join(f"{s['change'][c][k]:+.1f} {unit}" for c in controllers)
            fractions = " | ".join(f"{s['fraction_of_oracle_by_run'][c][k]:.2f}" for c in controllers)
            lines.append(
                f"| {s['seed']} | {k} | {cells} | {s['change']['true_gain_qp'][k]:+.1f} {unit} | {fractions} |"
            )
    lines += [
        "",
        "| seed | run | true O2 below floor (share of ticks) | commands | outside limits | outside the trained range | plant-side largest move / limit (under command; incl. sheds to base) | solver holds |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for s in results["per_seed"]:
        for name, r in s["runs"].items():
            lines.append(
                f"| {s['seed']} | {name} | {r['o2_below_min_fraction']:.3f} | {r['commands']} | "
                f"{r['commands_outside_limits']} | {r.get('commands_outside_trained_range_fraction', math.nan):.3f} | "
                f"{r['plant_largest_move_over_limit']:.3f}; "
                f"{r['plant_largest_move_over_limit_incl_sheds']:.3f} ("
                + ", ".join(f"{g} {v:.3f}" for g, v in r["plant_largest_move_over_limit_by_group"].items())
                + f") | {r['solver_holds']} |"
            )
    lines += [
        "",
        "Plant-side moves split, over the move limit, largest per group: what the controller commanded against "
        "the values it saw, and what the plant's base control added when it applied the command.",
        "",
        "| seed | run | " + " | ".join(f"{g} commanded; base control added" for g in _groups_of(results)) + " |",
        "|---|---|" + "---|" * len(_groups_of(results)),
    ]
    for s in results["per_seed"]:
        for name, r in s["runs"].items():
            split = r.get("plant_move_split_by_group", {})
            if split:
                cells = " | ".join(
                    f"{split[g]['commanded']:.3f}; {split[g]['base_control_added']:.3f}" for g in _groups_of(results)
                )
                lines.append(f"| {s['seed']} | {name} | {cells} |")
    lines += [
        "",
        "Every KPI per run (means over the running ticks) with the true value beyond each output limit "
        "(share of ticks; a permit on its rolling mean) and the efficiency change against base control "
        "(the dry flue gas loss, core/efficiency.py: "
        f"{_efficiency_assumption(results)}).",
        "",
    ]
    first = results["per_seed"][0]["runs"]["base"]
    kpi_keys = [k for k in first if _is_kpi(k, first[k])]
    limit_keys = list(first["true_beyond_limit_fraction"])
    lines += [
        "| seed | run | "
        + " | ".join(kpi_keys)
        + " | "
        + " | ".join(f"beyond {k}" for k in limit_keys)
        + " | efficiency (pts) |",
        "|---|---|" + "---|" * (len(kpi_keys) + len(limit_keys) + 1),
    ]
    for s in results["per_seed"]:
        for name, r in s["runs"].items():
            efficiency = r["efficiency"].get("efficiency_change_points", math.nan)
            lines.append(
                f"| {s['seed']} | {name} | "
                + " | ".join(f"{r[k]:.4g}" for k in kpi_keys)
                + " | "
                + " | ".join(f"{100 * r['true_beyond_limit_fraction'][k]:.1f} %" for k in limit_keys)
                + f" | {efficiency:+.2f} |"
            )
    lines.append("")
    for name, avg in results["average"]["fraction_of_oracle"].items():
        lines.append(f"Average fraction of oracle, {name}: " + ", ".join(f"{k} {v:.2f}" for k, v in avg.items()))
    lines.append("")
    return "\n".join(lines)


def _is_kpi(key: str, value: Any) -> bool:
    """A plant KPI among a run's facts (``group_measure``: a float)."""
    return isinstance(value, float) and key.rsplit("_", 1)[-1] in ("std", "difference", "mean", "p1", "p95")


def _efficiency_assumption(results: dict[str, Any]) -> str:
    efficiency = results["per_seed"][0]["runs"]["controller"]["efficiency"]
    if not efficiency:
        return "not given: the catalog has no exit gas or air temperature"
    fuel = efficiency["assumption"]
    return (
        f"{fuel['name']}, HHV {fuel['hhv_kj_per_kg']:g} kJ/kg, {fuel['stoich_air_kg_per_kg']:g} kg air/kg; "
        "moisture, unburnt carbon, CO and radiation losses left out"
    )


def _groups_of(results: dict[str, Any]) -> list[str]:
    runs = results["per_seed"][0]["runs"]
    return list(next((r["plant_move_split_by_group"] for r in runs.values() if r["plant_move_split_by_group"]), {}))


def _plot(catalog: Catalog, config: ControllerConfig, runs: dict[str, LoopResult], out: Path, seed: int) -> None:
    """The first balance term's spread and the true O2 per run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    balance = config.balance[0] if config.balance else None
    zones = catalog.columns([catalog.targets[t] for t in balance.targets]) if balance else np.zeros(0, dtype=int)
    names = list(runs)
    fig, axes = plt.subplots(2, len(names), figsize=(5 * len(names), 6), sharex=True, sharey="row")
    for col, name in enumerate(names):
        run = runs[name]
        days = (run.stamps_ns - run.stamps_ns[0]) / 86_400e9
        if len(zones):
            axes[0, col].plot(days, np.where(run.online, run.frames[:, zones].std(axis=1), np.nan), lw=0.5)
        assert run.true_o2_pct is not None
        axes[1, col].plot(days, np.where(run.online[:, None], run.true_o2_pct, np.nan), lw=0.5)
        axes[0, col].set_title(name.replace("_", " "))
        axes[1, col].set_xlabel("plant days")
    axes[0, 0].set_ylabel(f"{balance.group} std" if balance else "")
    axes[1, 0].set_ylabel("true O2 per side (%)")
    fig.suptitle(f"seed {seed}: " + ", ".join(n.replace("_", " ") for n in names))
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
