"""The ``boiler-ctrl`` command line. Each subcommand lives in its own module and registers here."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from boiler_ctrl.errors import BoilerCtrlError, RecordingError


def add_history_source(parser: argparse.ArgumentParser) -> None:
    """Exactly one of --bag DIR and --csv FILE: where plant history comes from."""
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--bag", help="rosbag2 directory with PlantFrame messages")
    source.add_argument("--csv", help="historian CSV (timestamp column + one column per catalog signal)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="boiler-ctrl",
        description="Supervisory combustion controller for coal-fired boilers (ROS 2 Jazzy).",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    check = sub.add_parser("catalog", help="validate a signal catalog and print its summary")
    check.add_argument("--catalog", help="catalog YAML (default: config/signals.yaml)")
    check.set_defaults(handler=_cmd_catalog)

    sim = sub.add_parser(
        "simulate",
        help="run the digital-twin boiler under base control and write its history as a bag (and CSV)",
        description="Run the digital twin under today's base control for D plant days; write a rosbag2 "
        "directory (MCAP) with one PlantFrame per tick, and optionally the same rows as a historian CSV.",
    )
    sim.add_argument("--days", type=float, required=True, help="plant days to simulate (positive)")
    sim.add_argument("--seed", type=int, default=1, help="disturbance seed (same seed, same bytes)")
    sim.add_argument("--out", required=True, help="bag directory to create (must not exist)")
    sim.add_argument("--csv", help="also write a historian CSV here")
    sim.add_argument("--catalog", help="catalog YAML (default: config/signals.yaml)")
    sim.set_defaults(handler=_cmd_simulate)

    plot = sub.add_parser("plot", help="draw signals of a bag or CSV over time as a PNG")
    plot.add_argument("bag", nargs="?", help="bag directory")
    plot.add_argument("--csv", help="historian CSV instead of a bag")
    plot.add_argument("--out", required=True, help="PNG file to write")
    plot.add_argument(
        "--signals",
        action="append",
        help="comma-separated signals for one panel (repeatable); default: zone temperatures, O2, load",
    )
    plot.add_argument("--catalog", help="catalog YAML (default: config/signals.yaml)")
    plot.set_defaults(handler=_cmd_plot)

    from boiler_ctrl import train_cmd

    train_cmd.add_parser(sub)
    from boiler_ctrl import run_cmd

    run_cmd.add_parser(sub)
    audit = sub.add_parser(
        "audit",
        help="re-decide and check every tick of a recording, from the recording alone",
        description="Exit status: 0 verified, 3 verified with gaps (cut off, missing ticks, restarts), 4 failed.",
    )
    audit.add_argument("run_dir", help="recording directory (rosbag2 with MCAP; metadata.yaml optional)")
    audit.add_argument("--json", help="write the report as JSON here")
    audit.add_argument("--html", help="write the report with pictures as HTML here")
    audit.set_defaults(handler=_cmd_audit)
    faults = sub.add_parser(
        "faults", help="fault campaign on the twin: bad input of every kind, solver failure, SIGKILL of each node"
    )
    faults.add_argument("--out", required=True, help="folder for results.json and results.md")
    faults.add_argument("--models", help="model file (default: trained on bags/twin_3d)")
    faults.set_defaults(handler=_cmd_faults)
    demo = sub.add_parser("demo", help="history, training, 14 days closed loop on the twin, the KPI table (make demo)")
    demo.add_argument("--out", default="runs/demo", help="folder for history, model, recording and KPIs")
    demo.add_argument("--days", type=float, default=14.0, help="closed-loop plant days")
    demo.set_defaults(handler=_cmd_demo)

    bench = sub.add_parser("bench", help="benchmarks: each writes results.json and results.md to --out")
    bench_sub = bench.add_subparsers(dest="bench", required=True, metavar="BENCH")
    twin = bench_sub.add_parser("twin", help="time a 65-day twin simulation (target: under 10 s)")
    twin.add_argument("--out", required=True, help="folder for results.json and results.md")
    twin.add_argument("--days", type=float, default=65.0)
    twin.add_argument("--catalog", help="catalog YAML (default: config/signals.yaml)")
    twin.set_defaults(handler=_cmd_bench_twin)
    pred = bench_sub.add_parser(
        "prediction", help="the paper's Table 2 (model x data type), the compensation window study, zone-1 plot"
    )
    add_history_source(pred)
    pred.add_argument("--out", required=True, help="folder for results.json, results.md and the pictures")
    pred.add_argument("--catalog", help="catalog YAML (default: config/signals.yaml)")
    pred.set_defaults(handler=_cmd_bench_prediction)
    opt = bench_sub.add_parser("optimizer", help="the paper's Table 3: OSQP against IPC, SQP, DE, PSO and GA per tick")
    add_history_source(opt)
    opt.add_argument("--models", required=True, help="model file from 'boiler-ctrl train'")
    opt.add_argument("--out", required=True, help="folder for results.json, results.md and the picture")
    opt.add_argument("--catalog", help="catalog YAML (default: config/signals.yaml)")
    opt.add_argument("--config", help="controller YAML (default: config/controller.yaml)")
    opt.add_argument("--heuristic-ticks", type=int, default=1, help="ticks given to DE, PSO and GA (default 1)")
    opt.add_argument(
        "--heuristic-budget-s",
        type=float,
        help="wall-clock budget per heuristic tick (default: the tick interval, as in the paper; 5 for a quick run)",
    )
    opt.add_argument("--slsqp-every", type=int, default=20, help="run SLSQP on every Nth tick (default 20)")
    opt.set_defaults(handler=_cmd_bench_optimizer)
    bench_train = bench_sub.add_parser("training", help="time training (search included) and one run-time prediction")
    add_history_source(bench_train)
    bench_train.add_argument("--out", required=True, help="folder for results.json and results.md")
    bench_train.add_argument("--catalog", help="catalog YAML (default: config/signals.yaml)")
    bench_train.set_defaults(handler=_cmd_bench_training)
    graph = bench_sub.add_parser("graph", help="graph latency, ticks per second (one process and per node), memory")
    graph.add_argument("--models", required=True, help="model file from 'boiler-ctrl train'")
    graph.add_argument("--out", required=True, help="folder for results.json and results.md")
    graph.add_argument("--days", type=float, default=7.0, help="plant days for the as-fast-as-possible run")
    graph.set_defaults(handler=_cmd_bench_graph)
    bench_audit = bench_sub.add_parser(
        "audit", help="record D plant days closed loop, then time the audit (target < 30 s for 65 days)"
    )
    bench_audit.add_argument("--models", required=True, help="model file from 'boiler-ctrl train'")
    bench_audit.add_argument("--out", required=True, help="folder for results.json and results.md")
    bench_audit.add_argument("--days", type=float, default=65.0)
    bench_audit.set_defaults(handler=_cmd_bench_audit)
    return parser


def _cmd_bench_audit(args: argparse.Namespace) -> int:
    from pathlib import Path

    from boiler_ctrl.bench import audit

    results = audit.run(Path(args.models), Path(args.out), days=args.days)
    _show_results(args.out)
    return 0 if results["meets_target"] else 1


def _cmd_bench_training(args: argparse.Namespace) -> int:
    from pathlib import Path

    from boiler_ctrl.bench import training
    from boiler_ctrl.catalog import load_catalog
    from boiler_ctrl.io.source import load_history

    catalog = load_catalog(args.catalog)
    results = training.run(load_history(catalog, bag=args.bag, csv=args.csv), catalog, Path(args.out))
    _show_results(args.out)
    return 0 if all(results["targets"].values()) else 1


def _cmd_bench_graph(args: argparse.Namespace) -> int:
    from pathlib import Path

    from boiler_ctrl.bench import graph

    results = graph.run(Path(args.models), Path(args.out), days=args.days)
    _show_results(args.out)
    return 0 if all(results["targets"].values()) else 1


def _cmd_bench_optimizer(args: argparse.Namespace) -> int:
    from pathlib import Path

    from boiler_ctrl.bench import optimizer
    from boiler_ctrl.catalog import load_catalog
    from boiler_ctrl.config import load_config
    from boiler_ctrl.io.source import load_history
    from boiler_ctrl.model import load_model

    catalog = load_catalog(args.catalog)
    config = load_config(catalog, args.config)
    model = load_model(Path(args.models), catalog)
    history = load_history(catalog, bag=args.bag, csv=args.csv)
    results = optimizer.run(
        history,
        catalog,
        config,
        model,
        Path(args.out),
        slsqp_every=args.slsqp_every,
        heuristic_ticks=args.heuristic_ticks,
        heuristic_budget_s=args.heuristic_budget_s,
    )
    _show_results(args.out)
    return 0 if all(results["targets"].values()) else 1


def _cmd_bench_prediction(args: argparse.Namespace) -> int:
    from pathlib import Path

    from boiler_ctrl.bench import prediction
    from boiler_ctrl.catalog import load_catalog
    from boiler_ctrl.io.source import load_history
    from boiler_ctrl.progress import progress_bar

    catalog = load_catalog(args.catalog)
    history = load_history(catalog, bag=args.bag, csv=args.csv)
    with progress_bar(11, "models") as advance:
        prediction.run(history, catalog, Path(args.out), progress=advance)
    _show_results(args.out)
    return 0


def _cmd_audit(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from boiler_ctrl.audit import audit_run, write_html

    report = audit_run(Path(args.run_dir))
    doc = report.document()
    print(f"{args.run_dir}: {report.verdict} ({report.ticks} ticks, {report.commands} commands; {report.ending})")
    for label in ("failures", "gaps", "mode_changes", "restarts"):
        for item in doc[label][:10]:
            print(f"  {label[:-1]}: {item}")
        if len(doc[label]) > 10:
            print(f"  ... {len(doc[label]) - 10} more {label}")
    if args.json:
        Path(args.json).write_text(json.dumps(doc, indent=2) + "\n")
    if args.html:
        write_html(report, Path(args.html))
    return report.exit_code


def _cmd_faults(args: argparse.Namespace) -> int:
    from pathlib import Path

    from boiler_ctrl.faults import run_campaign

    results = run_campaign(Path(args.out), Path(args.models) if args.models else None)
    _show_results(args.out)
    return 0 if results["all_passed"] else 1


def _cmd_demo(args: argparse.Namespace) -> int:
    from pathlib import Path

    from boiler_ctrl.demo import run_demo

    result = run_demo(Path(args.out), days=args.days)
    return 0 if result["commands_outside_limits"] == 0 else 1


def _cmd_bench_twin(args: argparse.Namespace) -> int:
    from pathlib import Path

    from boiler_ctrl.bench import twin
    from boiler_ctrl.catalog import load_catalog

    results = twin.run(load_catalog(args.catalog), Path(args.out), days=args.days)
    _show_results(args.out)
    return 0 if results["meets_target"] else 1


def _cmd_simulate(args: argparse.Namespace) -> int:
    from pathlib import Path

    from boiler_ctrl.catalog import load_catalog
    from boiler_ctrl.io.bag import write_history_bag
    from boiler_ctrl.io.historian_csv import write_history_csv
    from boiler_ctrl.progress import progress_bar
    from boiler_ctrl.twin.simulate import simulate_history, ticks_for_days

    catalog = load_catalog(args.catalog)
    n_ticks = ticks_for_days(catalog, args.days)
    out = Path(args.out)
    for target in (out, Path(args.csv) if args.csv else None):
        if target is not None and target.exists():
            raise RecordingError(f"{target}: exists already; choose a new output path")
    with progress_bar(n_ticks, "simulate") as advance:
        history = simulate_history(catalog, args.days, args.seed, progress=advance)
    with progress_bar(len(history), "write bag") as advance:
        write_history_bag(out, history, progress=advance)
    if args.csv:
        write_history_csv(Path(args.csv), history)
    print(f"{out}: {len(history)} frames over {args.days:g} plant days")
    return 0


def _cmd_plot(args: argparse.Namespace) -> int:
    from boiler_ctrl.catalog import load_catalog
    from boiler_ctrl.io.source import load_history
    from boiler_ctrl.plotting import default_plot_groups, plot_history

    catalog = load_catalog(args.catalog)
    history = load_history(catalog, bag=args.bag, csv=args.csv)
    panels = [tuple(p.split(",")) for p in args.signals] if args.signals else default_plot_groups(catalog)
    print(plot_history(history, catalog, args.out, panels))
    return 0


def _cmd_catalog(args: argparse.Namespace) -> int:
    from boiler_ctrl.catalog import load_catalog

    catalog = load_catalog(args.catalog)
    print(f"{catalog.source}: plant {catalog.plant!r}, tick {catalog.tick_s:g} s, {len(catalog.signals)} signals")
    print(
        f"  targets: {len(catalog.targets)}  controllables: {len(catalog.controllables)}  measured: {len(catalog.measured)}"
    )
    for group in catalog.groups.values():
        print(f"  group {group.name} ({group.role.value}): {len(group.members)} signals")
    print(f"  sha256 {catalog.sha256}")
    return 0


def _show_results(out: str) -> None:
    """Every benchmark writes results.md beside results.json; show it."""
    from pathlib import Path

    print((Path(out) / "results.md").read_text())


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.handler(args))
    except BoilerCtrlError as err:
        print(f"boiler-ctrl {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"boiler-ctrl {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
