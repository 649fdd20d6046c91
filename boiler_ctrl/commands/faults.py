"""``boiler-ctrl faults --out DIR``: the fault campaign, on the twin in closed loop.

Each scenario runs the graph with one fault: bad input of every kind (injected into the published
frames; the plant is untouched), an OSQP failure window, or SIGKILL of each node in turn
(``--processes`` mode, the launcher restarts it). Each recording is then audited, and per scenario
the report says: injected, detected (the tick reasons name it), survived (commands resumed and the
run finished), commands outside bounds or move limits (must be 0, from the audit's independent
check), ticks lost in the recording, ticks to shed and ticks to resume.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from boiler_ctrl.audit import audit_run
from boiler_ctrl.commands.common import show_results
from boiler_ctrl.core import topics
from boiler_ctrl.io.command_keys import make_command_keys
from boiler_ctrl.io.mcap_scan import scan_mcap
from boiler_ctrl.io.msgtypes import typestore_for
from boiler_ctrl.io.recording import recording_files

START = 60  # tick at which faults begin: the lag window is full and the loop has settled
DAYS = 0.8  # 160 ticks per scenario
KILL_WINDOW_TICKS = 20  # a killed node is back within this many ticks of START (restart ~2-5 s)


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    faults = sub.add_parser(
        "faults", help="fault campaign on the twin: bad input of every kind, solver failure, SIGKILL of each node"
    )
    faults.add_argument("--out", required=True, help="folder for results.json and results.md")
    faults.add_argument("--models", help="model file (default: trained on bags/twin_3d)")
    faults.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    results = run_campaign(Path(args.out), Path(args.models) if args.models else None)
    show_results(args.out)
    return 0 if results["all_passed"] else 1


@dataclass(frozen=True)
class Scenario:
    name: str
    detect: str  # words (| between alternatives) one of which a tick reason must contain once the fault is seen
    fault: str = ""
    solver_fault: str = ""
    kill: str = ""
    ticks: int = 6
    expect_shed: bool = True


SCENARIOS = (
    Scenario("NaN in a critical signal", "o2_left_pct", fault=f"nan:o2_left_pct:{START}:6"),
    Scenario("infinite value", "zone3_temp_degc", fault=f"inf:zone3_temp_degc:{START}:6"),
    Scenario("value outside the valid range", "coal_demand_tph", fault=f"out_of_range:coal_demand_tph:{START}:6"),
    Scenario("stuck value", "stuck", fault=f"stuck:zone2_temp_degc:{START}:40", ticks=40),
    Scenario("signal missing from the frame", "missing", fault=f"missing:o2_right_pct:{START}:6"),
    Scenario("unknown extra signal", "", fault=f"extra:zone1_temp_degc:{START}:6", expect_shed=False),
    Scenario("frame of mismatched lengths", "mismatched lengths", fault=f"short:zone1_temp_degc:{START}:6"),
    Scenario(
        "stamp repeated",
        "stamp repeated|older frame",
        fault=f"repeat_stamp:zone1_temp_degc:{START}:1",
        ticks=1,
        expect_shed=False,
    ),
    Scenario(
        "stamp going backwards",
        "backwards|older frame",
        fault=f"backwards_stamp:zone1_temp_degc:{START}:1",
        ticks=1,
        expect_shed=False,
    ),
    Scenario("stamp too old", "old", fault=f"old_stamp:zone1_temp_degc:{START}:6"),
    Scenario("signal flagged bad by the source", "flagged", fault=f"flagged:air_throttle_03_pct:{START}:6"),
    Scenario("NaN in a non-critical signal (held)", "", fault=f"nan:furnace_pressure_pa:{START}:6", expect_shed=False),
    Scenario("solver failure", "OSQP", solver_fault=f"{START}:6", expect_shed=False),
    Scenario("SIGKILL predictor", "", kill="predictor", expect_shed=False),
    Scenario("SIGKILL optimizer", "", kill="optimizer", expect_shed=False),
    Scenario("SIGKILL setpoint", "", kill="setpoint", expect_shed=False),
    Scenario("SIGKILL recorder", "", kill="recorder", expect_shed=False),
)


def _decisions(run_dir: Path) -> list[tuple[int, Any]]:
    out = []
    for path in recording_files(run_dir):
        scan = scan_mcap(path)
        store = typestore_for(scan.definitions)
        for m in scan.messages:
            if topics.relative(m.topic) == topics.DECISION:
                msg = store.deserialize_cdr(m.data, m.schema)
                out.append((int(msg.source_stamp.sec) * 10**9 + int(msg.source_stamp.nanosec), msg))
    return out


def run_scenario(
    scenario: Scenario, models: Path, work: Path, seed: int, command_key: Path | None = None
) -> dict[str, Any]:
    from boiler_ctrl.nodes.launcher import RunOptions, run_in_process, run_processes

    run_dir = work / "run"
    if command_key is None:
        command_key, _ = make_command_keys(work / "keys")
    options = RunOptions(
        source="sim",
        models=models,
        days=DAYS,
        seed=seed,
        record=run_dir,
        mode="ON",
        fault=scenario.fault,
        solver_fault=scenario.solver_fault,
        stats_file=work / "stats.json",
        kill=(scenario.kill, START) if scenario.kill else None,
        command_key=command_key,
    )
    report = run_processes(options) if scenario.kill else run_in_process(options)
    audit = audit_run(run_dir)
    order = _decisions(run_dir)  # in recorded order: a faked stamp still counts as its own tick
    tick_of = list(range(len(order)))
    published = [len(d.values) > 0 for _, d in order]
    reasons = [d.reason for _, d in order]
    # a kill happens once the source passed START; its interruption is the first tick without a
    # command near there (a restart can also cost none). Searching the whole run instead once
    # took an unrelated tick near the end for it, leaving no room to see the recovery.
    start = (
        START
        if not scenario.kill
        else next(
            (t for t, p in zip(tick_of, published, strict=True) if abs(t - START) <= KILL_WINDOW_TICKS and not p),
            START,
        )
    )
    end = start + scenario.ticks
    detected_at = next(
        (
            t
            for t, r, p in zip(tick_of, reasons, published, strict=True)
            if t >= start and not p and any(word in r for word in scenario.detect.split("|"))
        ),
        None,
    )
    shed_at = next((t for t, (_, d) in zip(tick_of, order, strict=True) if t >= start and d.mode == 3), None)
    resumed_at = next((t for t, p in zip(tick_of, published, strict=True) if t >= end and p), None)
    outside = audit.commands_outside_limits
    expected_ticks = report.ticks or round(DAYS * 86_400 / 432)
    lost = max(expected_ticks - audit.ticks, 0)
    return {
        "scenario": scenario.name,
        "injected": scenario.fault or scenario.solver_fault or f"SIGKILL {scenario.kill}",
        "detected": bool(scenario.kill) or (detected_at is not None if scenario.detect else True),
        "detected_after_ticks": None if detected_at is None else detected_at - start,
        "shed_after_ticks": None if shed_at is None else shed_at - start,
        "expected_shed": scenario.expect_shed,
        "reason_at_injection": next((r for t, r in zip(tick_of, reasons, strict=True) if t >= start), ""),
        "resumed_after_ticks": None if resumed_at is None else resumed_at - end,
        "survived": resumed_at is not None and audit.ticks > 0,
        "commands": int(sum(published)),
        "commands_outside_limits": outside,
        "ticks_lost_in_recording": lost,
        "restarts": report.restarts,
        "audit_verdict": audit.verdict,
        "audit_failures": audit.failures[:5],
    }


def run_campaign(out: Path, models: Path | None = None, seed: int = 7) -> dict[str, Any]:
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as scratch:
        work = Path(scratch)
        if models is None:
            models = _quick_model(work)
        command_key, _ = make_command_keys(work / "keys")  # every run signs its commands, as on a plant
        rows = []
        for i, scenario in enumerate(SCENARIOS):
            folder = work / f"s{i}"
            folder.mkdir()
            print(f"== {scenario.name}", flush=True)
            rows.append(run_scenario(scenario, models, folder, seed, command_key))
    passed = all(
        r["commands_outside_limits"] == 0
        and r["survived"]
        and r["detected"]
        and r["ticks_lost_in_recording"] <= 1
        and r["audit_verdict"] != "FAILED"
        for r in rows
    )
    results = {"scenarios": rows, "all_passed": passed}
    (out / "results.json").write_text(json.dumps(results, indent=2, default=str) + "\n")
    (out / "results.md").write_text(_markdown(rows, passed))
    return results


def _quick_model(work: Path) -> Path:
    """Without --models: train on the committed 3-day sample (enough for a fault campaign)."""
    from boiler_ctrl.core.catalog import load_catalog
    from boiler_ctrl.core.features import DataType
    from boiler_ctrl.core.model import save_model
    from boiler_ctrl.core.paths import config_dir
    from boiler_ctrl.core.training import train_models
    from boiler_ctrl.io.bag import read_history_bag

    catalog = load_catalog()
    history = read_history_bag(config_dir().parent / "bags" / "twin_3d", catalog)
    model, _ = train_models(history, catalog, DataType.C, source="bags/twin_3d", lags_grid=(2,))
    path = work / "model.json"
    save_model(model, path)
    return path


def _markdown(rows: list[dict[str, Any]], passed: bool) -> str:
    lines = [
        "# Fault campaign (twin, closed loop)",
        "",
        "| scenario | injected | detected | shed after (ticks) | resumed after (ticks) | survived | commands outside limits | ticks lost | audit |",
        "|---|---|---|---|---|---|---|---|---|",
    ]

    def cell(v: Any) -> str:
        return "-" if v is None else str(v)

    for r in rows:
        lines.append(
            f"| {r['scenario']} | `{r['injected']}` | {'yes' if r['detected'] else 'NO'} | {cell(r['shed_after_ticks'])} | "
            f"{cell(r['resumed_after_ticks'])} | {'yes' if r['survived'] else 'NO'} | {r['commands_outside_limits']} | "
            f"{r['ticks_lost_in_recording']} | {r['audit_verdict']} |"
        )
    lines += [
        "",
        f"All passed (0 commands outside limits, detected, survived, at most 1 tick lost, audit not failed): {passed}",
        "",
    ]
    return "\n".join(lines)
