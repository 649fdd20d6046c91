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
from boiler_ctrl.core.catalog import Catalog, load_catalog
from boiler_ctrl.core.config import ControllerConfig, load_config
from boiler_ctrl.core.features import usable_mask
from boiler_ctrl.core.kpis import compare, limit_violations, plant_kpis
from boiler_ctrl.io.bag import read_history_bag
from boiler_ctrl.io.run_reader import RunRecord, read_run
from boiler_ctrl.twin.closed_loop import run_loop


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    demo = sub.add_parser("demo", help="history, training, 14 days closed loop on the twin, the KPI table (make demo)")
    demo.add_argument("--out", default="runs/demo", help="folder for history, model, recording and KPIs")
    demo.add_argument("--days", type=float, default=14.0, help="closed-loop plant days")
    demo.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    result = run_demo(Path(args.out), days=args.days)
    return 0 if result["commands_outside_limits"] == 0 else 1


PAPER = {
    "zone_temperature_std_degc": "-42.5 %",
    "o2_side_difference_pct": "-61.5 %",
    "mean_temperature_degc": "+32 degC",
    "mean_o2_pct": "-38.6 %",
}
LABELS = {
    "zone_temperature_std_degc": "zone temperature std (degC)",
    "o2_side_difference_pct": "O2 side difference (pct)",
    "mean_temperature_degc": "mean temperature (degC)",
    "mean_o2_pct": "mean O2 (pct)",
    "o2_p1_pct": "O2, 1st percentile (pct)",
    "mean_nox_mgnm3": "mean NOx (mg/Nm3)",
}


def commands_outside_limits(catalog: Catalog, config: ControllerConfig, record: RunRecord) -> tuple[int, int]:
    """(commands, commands outside bounds or move limits against the frame each one answers)."""
    u_cols = catalog.columns(catalog.controllables)
    stamps = [s for s in record.commands if s in record.frames]
    if not stamps:
        return 0, 0
    commands = np.array([record.commands[s] for s in stamps])
    previous = np.array([record.frames[s][u_cols] for s in stamps])
    return len(record.commands), limit_violations(catalog, config.max_move_per_tick, commands, previous) + (
        len(record.commands) - len(stamps)
    )


def kpi_table(catalog: Catalog, config: ControllerConfig, record: RunRecord, seed: int, days: float) -> dict[str, Any]:
    stamps = record.frame_stamps()
    base = run_loop(catalog, config, None, days, seed)
    base_by_stamp = dict(zip(base.stamps_ns.tolist(), base.frames, strict=True))
    common = [s for s in stamps.tolist() if s in base_by_stamp]
    baseline = np.array([base_by_stamp[s] for s in common])
    controlled = np.array([record.frames[s] for s in common])
    running = usable_mask(baseline, catalog) & usable_mask(controlled, catalog)
    n_commands, outside = commands_outside_limits(catalog, config, record)
    latencies = [float(record.solutions[s].solve_time_s) for s in record.solutions if record.solutions[s].accepted]
    return {
        "ticks": len(common),
        "ticks_running": int(running.sum()),
        "kpis": compare(plant_kpis(catalog, baseline[running]), plant_kpis(catalog, controlled[running])),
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
        change = f"{row['change']:+.1f} degC" if key == "mean_temperature_degc" else f"{row['change_pct']:+.1f} %"
        lines.append(
            f"| {LABELS.get(key, key)} | {row['baseline']:.3f} | {row['controlled']:.3f} | {change} | {PAPER.get(key, '')} |"
        )
    lines += [
        f"| commands outside bounds or move limits | | {result['commands_outside_limits']} of {result['commands']} | | must be 0 |",
        f"| tick latency frame-to-decision p50 / p99 (ms) | | {result.get('latency_p50_ms', float('nan')):.2f} / {result.get('latency_p99_ms', float('nan')):.2f} | | |",
        f"| OSQP solve p50 / p99 (ms) | | {result['solve_time_p50_ms']:.3f} / {result['solve_time_p99_ms']:.3f} | | |",
    ]
    return "\n".join(lines)


def plot_series(catalog: Catalog, stamps: np.ndarray, baseline: np.ndarray, controlled: np.ndarray, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    days = (stamps - stamps[0]) / 86_400e9
    groups = [g for g in ("zone_temperatures", "flue_o2") if g in catalog.groups]
    fig, axes = plt.subplots(len(groups), 2, figsize=(14, 4 * len(groups)), sharex=True, sharey="row", squeeze=False)
    for r, group in enumerate(groups):
        cols = catalog.columns(catalog.groups[group].members)
        for c, (label, data) in enumerate((("baseline (base control)", baseline), ("controlled", controlled))):
            ax = axes[r, c]
            for k, col in enumerate(cols):
                ax.plot(days, data[:, col], lw=0.6, label=catalog.groups[group].members[k])
            ax.set_title(f"{group}: {label}")
            ax.grid(alpha=0.3)
            ax.set_ylabel(catalog.signal(catalog.groups[group].members[0]).unit)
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
    config = load_config(catalog)
    history, model, record = out / "history", out / "model.json", out / "closed_loop"
    if not history.exists():
        print(f"== simulate {history_days:g} days of base-control history (seed {seed})")
        write_simulated_history(catalog, history_days, seed, history)
    if not model.exists():
        print("== train the linear epsilon-SVR models")
        train_and_save(read_history_bag(history, catalog), catalog, model, source=str(history))
    if record.exists():
        import shutil

        shutil.rmtree(record)
    print(f"== run the graph in closed loop on the twin for {days:g} plant days (seed {closed_loop_seed}), recording")
    start = time.monotonic()
    report = run_in_process(
        RunOptions(source="sim", models=model, days=days, seed=closed_loop_seed, record=record, mode="ON")
    )
    print(f"   {report.ticks} ticks in {time.monotonic() - start:.1f} s wall")
    result = kpi_table(catalog, config, read_run(record, catalog), closed_loop_seed, days)
    if report.latencies_s:
        result["latency_p50_ms"], result["latency_p99_ms"] = (
            float(v) for v in np.percentile(report.latencies_s, [50, 99]) * 1e3
        )
    stamps, baseline, controlled = result.pop("_series")
    plot_series(catalog, stamps, baseline, controlled, out / "kpis.png")
    (out / "kpis.json").write_text(json.dumps(result, indent=2) + "\n")
    print()
    print(format_table(result))
    print(f"\nkpis.json and kpis.png in {out}; the recording in {record}")
    return result
