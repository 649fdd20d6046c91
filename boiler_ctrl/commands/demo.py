"""``boiler-ctrl demo`` (``make demo``): history, training, the graph in closed loop, the KPI table.

Baseline and controlled run see the same disturbance seed; the baseline is the twin under its base
control alone. KPIs cover the ticks where the unit was running in both.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from boiler_ctrl.commands.simulate import write_simulated_history
from boiler_ctrl.commands.train import train_and_save
from boiler_ctrl.core.catalog import load_catalog
from boiler_ctrl.core.efficiency import efficiency_change
from boiler_ctrl.core.features import usable_mask
from boiler_ctrl.core.kpis import compare, kpi_definitions, limit_shares, plant_kpis
from boiler_ctrl.core.setup import ControllerSetup, load_setup
from boiler_ctrl.io.bag import read_history_bag
from boiler_ctrl.io.recording import file_hashes
from boiler_ctrl.io.run_reader import RunRecord, read_run
from boiler_ctrl.twin.closed_loop import run_loop
from boiler_ctrl.twin.plants import PLANTS


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    demo = sub.add_parser("demo", help="history, training, 14 days closed loop on the twin, the KPI table (make demo)")
    demo.add_argument("--out", default="runs/demo", help="folder for history, model, recording and KPIs")
    demo.add_argument("--days", type=float, default=14.0, help="closed-loop plant days")
    demo.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    result = run_demo(Path(args.out), days=args.days)
    return 0 if result["commands_outside_limits"] == 0 else 1


# the paper's open-loop figures, beside KPIs of the paper's quantities (measure, catalog kind)
PAPER = {
    ("std", "zone_temperature"): "-42.5 %",
    ("difference", "flue_o2"): "-61.5 %",
    ("mean", "zone_temperature"): "+32 degC",
    ("mean", "flue_o2"): "-38.6 %",
}


def commands_outside_limits(setup: ControllerSetup, record: RunRecord) -> tuple[int, int]:
    """(commands, commands outside bounds or move limits against the frame each one answers)."""
    stamps = [s for s in record.commands if s in record.frames]
    if not stamps:
        return 0, 0
    commands = np.array([record.commands[s] for s in stamps])
    previous = np.array([record.frames[s][setup.u_cols] for s in stamps])
    return len(record.commands), setup.limits.violating_rows(commands, previous) + (len(record.commands) - len(stamps))


def kpi_table(setup: ControllerSetup, record: RunRecord, seed: int, days: float) -> dict[str, Any]:
    catalog, config = setup.catalog, setup.config
    kpis = kpi_definitions(catalog, config)
    stamps = record.frame_stamps()
    base = run_loop(catalog, config, PLANTS["twin"].plant(catalog, days, seed))
    base_by_stamp = dict(zip(base.stamps_ns.tolist(), base.frames, strict=True))
    common = [s for s in stamps.tolist() if s in base_by_stamp]
    baseline = np.array([base_by_stamp[s] for s in common])
    controlled = np.array([record.frames[s] for s in common])
    running = usable_mask(baseline, catalog) & usable_mask(controlled, catalog)
    n_commands, outside = commands_outside_limits(setup, record)
    latencies = [float(record.solutions[s].solve_time_s) for s in record.solutions if record.solutions[s].accepted]
    return {
        "ticks": len(common),
        "ticks_running": int(running.sum()),
        "kpis": compare(kpis, plant_kpis(kpis, baseline[running]), plant_kpis(kpis, controlled[running])),
        "paper": {k.key: PAPER[(k.measure, k.kind)] for k in kpis if (k.measure, k.kind) in PAPER},
        "efficiency": efficiency_change(catalog, baseline[running], controlled[running]),
        "beyond_limit_measured": {
            "baseline": limit_shares(catalog, config, baseline[running][:, setup.y_cols]),
            "controlled": limit_shares(catalog, config, controlled[running][:, setup.y_cols]),
        },
        "commands": n_commands,
        "commands_outside_limits": outside,
        "solve_time_p50_ms": float(np.percentile(latencies, 50) * 1e3) if latencies else float("nan"),
        "solve_time_p99_ms": float(np.percentile(latencies, 99) * 1e3) if latencies else float("nan"),
        "_series": (np.array(common), baseline, controlled),
    }


def format_table(result: dict[str, Any]) -> str:
    lines = [
        f"Closed loop on the twin: {result['ticks']} ticks ({result['ticks_running']} with the unit running), same seed for both",
        "",
        "| KPI | baseline (base control) | controlled | change | paper (open loop) |",
        "|---|---|---|---|---|",
    ]
    for key, row in result["kpis"].items():
        change = f"{row['change_pct']:+.1f} %" if row["relative"] else f"{row['change']:+.1f} {row['unit']}"
        paper = result["paper"].get(key, "")
        lines.append(f"| {row['label']} | {row['baseline']:.3f} | {row['controlled']:.3f} | {change} | {paper} |")
    beyond = result["beyond_limit_measured"]
    for key, share in beyond["controlled"].items():
        lines.append(
            f"| measured beyond {key} (share of ticks) | {100 * beyond['baseline'][key]:.1f} % | {100 * share:.1f} % | | |"
        )
    efficiency = result.get("efficiency") or {}
    if efficiency:
        lines.append(
            f"| dry flue gas loss (% of HHV, estimated) | {efficiency['dry_flue_gas_loss_baseline_pct']:.3f} | "
            f"{efficiency['dry_flue_gas_loss_controlled_pct']:.3f} | efficiency {efficiency['efficiency_change_points']:+.2f} pts | |"
        )
    lines += [
        f"| commands outside bounds or move limits | | {result['commands_outside_limits']} of {result['commands']} | | must be 0 |",
        f"| tick latency frame-to-decision p50 / p99 (ms) | | {result.get('latency_p50_ms', float('nan')):.2f} / {result.get('latency_p99_ms', float('nan')):.2f} | | |",
        f"| OSQP solve p50 / p99 (ms) | | {result['solve_time_p50_ms']:.3f} / {result['solve_time_p99_ms']:.3f} | | |",
    ]
    return "\n".join(lines)


def plot_series(
    setup: ControllerSetup, stamps: np.ndarray, baseline: np.ndarray, controlled: np.ndarray, out: Path
) -> None:
    """Each balance term's group, base control beside controlled."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    catalog = setup.catalog
    days = (stamps - stamps[0]) / 86_400e9
    groups = [(b.group, [catalog.targets[t] for t in b.targets]) for b in setup.config.balance]
    fig, axes = plt.subplots(
        max(len(groups), 1), 2, figsize=(14, 4 * max(len(groups), 1)), sharex=True, sharey="row", squeeze=False
    )
    for r, (group, members) in enumerate(groups):
        cols = catalog.columns(members)
        for c, (label, data) in enumerate((("baseline (base control)", baseline), ("controlled", controlled))):
            ax = axes[r, c]
            for k, col in enumerate(cols):
                ax.plot(days, data[:, col], lw=0.6, label=members[k])
            ax.set_title(f"{group}: {label}")
            ax.grid(alpha=0.3)
            ax.set_ylabel(catalog.signal(members[0]).unit)
        axes[r, 1].legend(fontsize=7, ncol=2, loc="upper right")
    for ax in axes[-1]:
        ax.set_xlabel("plant days")
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)


def run_demo(
    out: Path, days: float = 14.0, history_days: float = 65.0, seed: int = 1, closed_loop_seed: int = 1001
) -> dict[str, Any]:
    """Everything ``make demo`` does; returns the KPI result (also written as kpis.json)."""
    from boiler_ctrl.nodes.launcher import RunOptions, run_in_process

    out.mkdir(parents=True, exist_ok=True)
    catalog = load_catalog()
    history, model, record = out / "history", out / "model.json", out / "closed_loop"
    if not history.exists():
        print(f"== simulate {history_days:g} days of base-control history (seed {seed})")
        write_simulated_history(catalog, history_days, seed, history)
    if not model.exists():
        print("== train the linear epsilon-SVR models")
        history_read = read_history_bag(history, catalog)
        train_and_save(history_read, catalog, model, source=str(history), history_files=file_hashes(history))
    if record.exists():
        import shutil

        shutil.rmtree(record)
    print(f"== run the graph in closed loop on the twin for {days:g} plant days (seed {closed_loop_seed}), recording")
    start = time.monotonic()
    report = run_in_process(
        RunOptions(source="sim", models=model, days=days, seed=closed_loop_seed, record=record, mode="ON")
    )
    print(f"   {report.ticks} ticks in {time.monotonic() - start:.1f} s wall")
    setup = load_setup(model)
    result = kpi_table(setup, read_run(record, setup.catalog), closed_loop_seed, days)
    if report.latencies_s:
        result["latency_p50_ms"], result["latency_p99_ms"] = (
            float(v) for v in np.percentile(report.latencies_s, [50, 99]) * 1e3
        )
    stamps, baseline, controlled = result.pop("_series")
    plot_series(setup, stamps, baseline, controlled, out / "kpis.png")
    (out / "kpis.json").write_text(json.dumps(result, indent=2) + "\n")
    print()
    print(format_table(result))
    print(f"\nkpis.json and kpis.png in {out}; the recording in {record}")
    return result
