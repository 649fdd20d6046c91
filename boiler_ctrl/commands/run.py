"""``boiler-ctrl run``: the node graph against the twin, a bag, a CSV or a DCS bridge."""

from __future__ import annotations

import argparse
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from boiler_ctrl.commands.common import add_csv_format, csv_format_of
from boiler_ctrl.core.pace import pace_of
from boiler_ctrl.nodes.discovery import CHOICES


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    run = sub.add_parser(
        "run",
        help="run the controller graph (twin closed loop, bag/CSV replay, or DCS bridge)",
        description="Compose predictor, optimizer and setpoint nodes with a frame source; record every topic. "
        "One process by default, one per node with --processes. Ctrl-C stops cleanly and closes the recording.",
    )
    run.add_argument("--source", choices=["sim", "bag", "csv", "dcs"], required=True)
    run.add_argument("--bag", type=Path, help="bag to replay (--source bag)")
    run.add_argument("--csv", type=Path, help="historian CSV to replay (--source csv)")
    run.add_argument("--models", type=Path, required=True, help="model file from 'boiler-ctrl train'")
    run.add_argument("--days", type=float, default=14.0, help="plant days on the twin (--source sim; default 14)")
    run.add_argument("--seed", type=int, default=1, help="twin disturbance seed")
    run.add_argument(
        "--start-day", type=float, default=0.0, help="the twin's clock starts this many days after 2026-01-01"
    )
    run.add_argument(
        "--speed",
        type=float,
        default=0.0,
        help="plant time per wall time; 0 = lockstep, as fast as the graph decides (run warns when a tick "
        "at this speed is shorter than the graph's measured decision latency)",
    )
    run.add_argument("--ticks", type=int, default=0, help="stop once this many ticks were served (any source)")
    run.add_argument("--wall-limit-s", type=float, default=0.0, help="stop after this many wall seconds (any source)")
    run.add_argument("--record", type=Path, help="rosbag2 directory to record into (new, or empty)")
    run.add_argument(
        "--mode",
        choices=["OFF", "ADVISORY", "ON", "IDENTIFY"],
        default="ADVISORY",
        help="mode at start (default ADVISORY: each solution decided and recorded, nothing commanded; switch with /controller/set_mode)",
    )
    run.add_argument("--catalog", type=Path, help="signal catalog YAML (default: the catalog inside the model file)")
    run.add_argument("--config", type=Path, help="controller YAML (default: config/controller.yaml)")
    run.add_argument(
        "--tag-map", type=Path, help="tag map YAML: DCS topics (--source dcs), historian columns (--source csv)"
    )
    add_csv_format(run, tag_map=False)
    run.add_argument("--sim-time", action="store_true", help="--source dcs: follow /clock published by the DCS side")
    run.add_argument("--state-file", type=Path, help="compensator state file (restored on restart)")
    run.add_argument("--sign-key", type=Path, help="ed25519 private key (boiler-ctrl keygen): sign the recording")
    run.add_argument(
        "--command-key",
        type=Path,
        help="ed25519 private key (boiler-ctrl keygen --commands; the .pub.pem beside it goes to the bridge and the "
        "twin): the controller's key, which signs every command, prediction and solution (its nodes take only "
        "signed ones). Needed to command with --processes (without it the links go unsigned); in one process a "
        "pair is made per run",
    )
    run.add_argument("--params", type=Path, help="ros2 params file for the nodes (default: config/graph.params.yaml)")
    run.add_argument("--processes", action="store_true", help="one process per node (restarted if it dies)")
    run.add_argument("--namespace", default="", help="ROS namespace for the whole graph (one per unit), e.g. unit2")
    run.add_argument(
        "--discovery",
        choices=list(CHOICES),
        help="where DDS discovery may go (default: the environment's ROS_AUTOMATIC_DISCOVERY_RANGE, else localhost)",
    )
    run.add_argument("--peers", default="", help="--discovery static: the peers, HOST[;HOST...]")
    run.add_argument(
        "--executor", choices=["events", "single"], default="events", help="in-process executor (default events)"
    )
    run.set_defaults(handler=handle)


def _warn_of_weak_targets(models: Path, mode: str) -> None:
    """Training's warning again where it matters: commanding on targets no better than persistence."""
    from boiler_ctrl.core.errors import BoilerCtrlError
    from boiler_ctrl.core.model import load_model

    try:
        model = load_model(models)
    except BoilerCtrlError:
        return  # the run itself says what is wrong with the file
    losers = model.no_better_than_persistence
    if losers:
        print(
            f"boiler-ctrl run: warning: mode {mode} on a model no better than persistence on its test rows for "
            f"{', '.join(losers)} ({len(losers)} of {len(model.targets)} targets): see 'boiler-ctrl train' and the "
            "README's Training section before commanding a plant on it",
            file=sys.stderr,
        )


def handle(args: argparse.Namespace) -> int:
    from boiler_ctrl.nodes.discovery import apply_discovery
    from boiler_ctrl.nodes.launcher import RunOptions, run_in_process, run_processes
    from boiler_ctrl.nodes.options import COMMANDING_MODES

    print(apply_discovery(args.discovery, args.peers), file=sys.stderr)  # before any DDS participant exists
    if args.mode in COMMANDING_MODES:
        _warn_of_weak_targets(args.models, args.mode)

    options = RunOptions(
        source=args.source,
        models=args.models,
        bag=args.bag,
        csv=args.csv,
        days=args.days,
        start_day=args.start_day,
        seed=args.seed,
        speed=args.speed,
        record=args.record,
        mode=args.mode,
        catalog=args.catalog,
        config=args.config,
        state_file=args.state_file,
        processes=args.processes,
        tag_map=args.tag_map,
        use_sim_time=args.sim_time,
        executor=args.executor,
        params_file=args.params,
        ticks=args.ticks,
        sign_key=args.sign_key,
        command_key=args.command_key,
        wall_limit_s=args.wall_limit_s,
        csv_format=csv_format_of(args, None),
        namespace=args.namespace,
    )
    with tempfile.TemporaryDirectory(prefix="boiler_ctrl_run_") as scratch:
        if args.processes:  # the source's own process writes its latencies here, for the summary
            options = replace(options, stats_file=Path(scratch) / "source.json")
        report = run_processes(options) if args.processes else run_in_process(options)
    line = f"{report.ticks} ticks served ({report.commands} commanded) in {report.wall_s:.1f} s wall"
    if report.latencies_s:
        p50, p99 = np.percentile(report.latencies_s, [50, 99]) * 1e3
        line += f", frame-to-decision latency p50 {p50:.2f} ms, p99 {p99:.2f} ms"
    if report.timeouts:
        line += f", {report.timeouts} ticks timed out"
    if report.restarts:
        line += f", restarts {report.restarts}"
    if report.bridge:
        bridge = report.bridge
        line += (
            f"; DCS bridge: {bridge.get('forwarded', 0)} forwarded, {bridge.get('refused', 0)} refused, "
            f"{bridge.get('late', 0)} late"
        )
    print(line)
    if report.tick_wall_s > 0 and report.latencies_s:
        pace = pace_of(report.tick_wall_s, report.speed, report.latencies_s)
        print(f"pace: {pace.describe()}")
        if pace.too_fast:
            print(
                "boiler-ctrl run: warning: --speed is faster than the graph decides: frames were decided late "
                "(in closed loop the plant applied those commands a tick late; the audit says so)",
                file=sys.stderr,
            )
    if args.record:
        print(f"recording: {args.record}")
    return 0
