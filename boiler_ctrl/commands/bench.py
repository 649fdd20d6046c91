"""``boiler-ctrl bench ...``: each benchmark writes results.json and results.md to --out and shows them.

A benchmark reports what it measured, target met or not, and exits 0; only a benchmark that could
not measure (bad input, a run that failed) exits otherwise (2, through the usual error path).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from boiler_ctrl.commands.common import add_history_source, csv_format_of, history_of, show_results
from boiler_ctrl.commands.progress import progress_bar
from boiler_ctrl.core.catalog import load_catalog
from boiler_ctrl.core.config import load_config
from boiler_ctrl.core.errors import ConfigError
from boiler_ctrl.core.model import load_model
from boiler_ctrl.core.training import check_interval
from boiler_ctrl.io.bag import read_history_bag
from boiler_ctrl.twin.plants import PLANTS


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    bench = sub.add_parser("bench", help="benchmarks: each writes results.json and results.md to --out")
    bench_sub = bench.add_subparsers(dest="bench", required=True, metavar="BENCH")
    twin = bench_sub.add_parser("twin", help="time a 65-day twin simulation (target: under 10 s)")
    twin.add_argument("--out", required=True, help="folder for results.json and results.md")
    twin.add_argument("--days", type=float, default=65.0)
    twin.add_argument("--catalog", help="catalog YAML (default: config/signals.yaml)")
    twin.set_defaults(handler=_twin)
    pred = bench_sub.add_parser(
        "prediction", help="the paper's Table 2 (model x data type), the compensation window study, zone-1 plot"
    )
    add_history_source(pred)
    pred.add_argument("--out", required=True, help="folder for results.json, results.md and the pictures")
    pred.add_argument("--catalog", help="catalog YAML (default: config/signals.yaml)")
    pred.set_defaults(handler=_prediction)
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
    opt.set_defaults(handler=_optimizer)
    bench_train = bench_sub.add_parser(
        "training",
        help="time training (search included) and one run-time prediction; or, with --big-csv, the peak memory "
        "and time of reading a generated export of that size as train and run --source csv read it",
    )
    add_history_source(bench_train, required=False)
    bench_train.add_argument(
        "--big-csv",
        type=float,
        nargs="?",
        const=2.0,
        default=0.0,
        metavar="GB",
        help="generate a historian export of GB gigabytes (default 2) in --out, read it in a child process per "
        "path (with --since/--until/--max-rows when given), report peak RSS and time; no --bag/--csv then",
    )
    bench_train.add_argument("--out", required=True, help="folder for results.json and results.md")
    bench_train.add_argument("--catalog", help="catalog YAML (default: config/signals.yaml)")
    bench_train.set_defaults(handler=_training)
    graph = bench_sub.add_parser("graph", help="graph latency, ticks per second (one process and per node), memory")
    graph.add_argument("--models", required=True, help="model file from 'boiler-ctrl train'")
    graph.add_argument("--out", required=True, help="folder for results.json and results.md")
    graph.add_argument("--days", type=float, default=7.0, help="plant days for the as-fast-as-possible run")
    graph.set_defaults(handler=_graph)
    dcs = bench_sub.add_parser(
        "dcs", help="N runs of the DCS closed loop with random start timing: in phase, plant-side moves, ticks"
    )
    dcs.add_argument("--models", required=True, help="model file from 'boiler-ctrl train'")
    dcs.add_argument("--out", required=True, help="folder for results.json and results.md")
    dcs.add_argument("--runs", type=int, default=20)
    dcs.add_argument("--days", type=float, default=3.0, help="plant days per run")
    dcs.set_defaults(handler=_dcs)
    control = bench_sub.add_parser(
        "control",
        help="base control, the controller and the true-gain QP per seed, on the twin or the second plant: "
        "fraction of oracle",
    )
    control.add_argument("--plant", choices=sorted(PLANTS), default="twin", help="the simulated plant (default twin)")
    control.add_argument("--models", help="model file from 'boiler-ctrl train' (trained on the plant)")
    control.add_argument(
        "--history-seeds",
        help="instead of --models: simulate a base-control history of each seed, train on it, and run each (H1,H2,...)",
    )
    control.add_argument("--history-days", type=float, default=65.0, help="days of each simulated history")
    control.add_argument("--out", required=True, help="folder for results.json, results.md and the pictures")
    control.add_argument("--days", type=float, default=14.0, help="plant days per seed")
    control.add_argument("--seeds", default="1001,1002,1003", help="comma-separated disturbance seeds")
    control.add_argument("--config", help="controller YAML (default: the plant's own)")
    control.add_argument(
        "--identify-days",
        type=float,
        default=0.0,
        help="first run this many plant days in identification mode and retrain (needs --history or --history-seeds)",
    )
    control.add_argument("--history", help="the bag the model was trained on (for --identify-days)")
    control.add_argument(
        "--reidentify-days",
        type=float,
        default=0.0,
        help="then a second identification with the identified model and a region grown by the bounded step",
    )
    control.set_defaults(handler=_control)
    bench_audit = bench_sub.add_parser(
        "audit",
        help="record D plant days closed loop, then time the audit and its peak memory (targets: 65 days "
        "< 30 s; any length, and a 1.5 GB junk file, < 300 MB RSS)",
    )
    bench_audit.add_argument("--models", required=True, help="model file from 'boiler-ctrl train'")
    bench_audit.add_argument("--out", required=True, help="folder for results.json and results.md")
    bench_audit.add_argument("--days", type=float, default=65.0, help="plant days recorded (a year: 365)")
    bench_audit.add_argument(
        "--synthesise",
        action="store_true",
        help="make the recording with the graph's core stages and message conversions, without running the "
        "graph (a year on the graph takes most of an hour)",
    )
    bench_audit.set_defaults(handler=_audit)


def _seeds(text: str | None) -> list[int]:
    return [int(s) for s in str(text or "").split(",") if s.strip()]


def _control(args: argparse.Namespace) -> int:
    from boiler_ctrl.bench import control

    spec = PLANTS[args.plant]
    catalog = spec.catalog()
    config = load_config(catalog, args.config) if args.config else spec.config(catalog)
    seeds, history_seeds = _seeds(args.seeds), _seeds(args.history_seeds)
    if bool(args.models) == bool(history_seeds):
        raise ConfigError("give exactly one of --models (with --history for identification) and --history-seeds")
    if args.reidentify_days and not args.identify_days:
        raise ConfigError("--reidentify-days needs --identify-days")
    per_tick = 86400 / catalog.tick_s
    runs_per_seed = 3 + bool(args.identify_days) + bool(args.reidentify_days)
    identifying = args.identify_days + args.reidentify_days
    trials = max(len(history_seeds), 1)
    ticks = round(trials * ((runs_per_seed * len(seeds) * args.days + identifying) * per_tick))
    ticks += round(len(history_seeds) * args.history_days * per_tick)
    with progress_bar(ticks, "ticks") as advance:
        if args.models:
            history = read_history_bag(Path(args.history), catalog) if args.history else None
            if args.identify_days and history is None:
                raise ConfigError("--identify-days needs --history (the bag the model was trained on)")
            trial_list = [(str(args.models), load_model(Path(args.models), catalog), history)]
        else:
            trial_list = []
            for h in history_seeds:
                history = spec.history(catalog, args.history_days, h)
                advance(len(history))
                trial_list.append(
                    (str(h), control.train_model(catalog, history, f"{spec.name} history seed {h}"), history)
                )
        control.run(
            catalog,
            config,
            trial_list,
            args.days,
            seeds,
            Path(args.out),
            advance,
            identify_days=args.identify_days,
            reidentify_days=args.reidentify_days,
            spec=spec,
        )
    show_results(args.out)
    return 0


def _twin(args: argparse.Namespace) -> int:
    from boiler_ctrl.bench import twin

    twin.run(load_catalog(args.catalog), Path(args.out), days=args.days)
    show_results(args.out)
    return 0


def _prediction(args: argparse.Namespace) -> int:
    from boiler_ctrl.bench import prediction

    catalog = load_catalog(args.catalog)
    history = history_of(args, catalog)
    check_interval(history, catalog)  # as train does: a model of the wrong step is no benchmark
    with progress_bar(11, "models") as advance:
        prediction.run(history, catalog, Path(args.out), progress=advance, source=str(args.bag or args.csv))
    show_results(args.out)
    return 0


def _optimizer(args: argparse.Namespace) -> int:
    from boiler_ctrl.bench import optimizer

    catalog = load_catalog(args.catalog)
    config = load_config(catalog, args.config)
    model = load_model(Path(args.models), catalog)
    history = history_of(args, catalog)
    optimizer.run(
        history,
        catalog,
        config,
        model,
        Path(args.out),
        slsqp_every=args.slsqp_every,
        heuristic_ticks=args.heuristic_ticks,
        heuristic_budget_s=args.heuristic_budget_s,
    )
    show_results(args.out)
    return 0


def _training(args: argparse.Namespace) -> int:
    from boiler_ctrl.bench import training

    catalog = load_catalog(args.catalog)
    if args.big_csv:
        if args.bag or args.csv:
            raise ConfigError("--big-csv reads the export it generates: give no --bag or --csv with it")
        if args.big_csv < 0:
            raise ConfigError(f"--big-csv must be a positive size in GB, found {args.big_csv:g}")
        with progress_bar(round(args.big_csv * 10**9), "bytes of the export written") as advance:
            fmt = csv_format_of(args, catalog)
            training.run_big_csv(catalog, args.catalog, Path(args.out), args.big_csv, fmt, progress=advance)
    else:
        if not (args.bag or args.csv):
            raise ConfigError("bench training needs --bag DIR or --csv FILE (or --big-csv GB)")
        training.run(history_of(args, catalog), catalog, Path(args.out))
    show_results(args.out)
    return 0


def _graph(args: argparse.Namespace) -> int:
    from boiler_ctrl.bench import graph

    graph.run(Path(args.models), Path(args.out), days=args.days)
    show_results(args.out)
    return 0


def _dcs(args: argparse.Namespace) -> int:
    from boiler_ctrl.bench import dcs

    dcs.run(Path(args.models), Path(args.out), runs=args.runs, days=args.days)
    show_results(args.out)
    return 0


def _audit(args: argparse.Namespace) -> int:
    from boiler_ctrl.bench import audit

    audit.run(Path(args.models), Path(args.out), days=args.days, synthesise=args.synthesise)
    show_results(args.out)
    return 0
