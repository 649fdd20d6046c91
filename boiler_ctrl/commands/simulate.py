"""``boiler-ctrl simulate``: the twin under base control, written as a bag (and a historian CSV)."""

from __future__ import annotations

import argparse
from pathlib import Path

from boiler_ctrl.commands.progress import progress_bar
from boiler_ctrl.core.catalog import Catalog, load_catalog
from boiler_ctrl.core.errors import RecordingError
from boiler_ctrl.core.history import PlantHistory
from boiler_ctrl.io.bag import write_history_bag
from boiler_ctrl.io.historian_csv import write_history_csv
from boiler_ctrl.twin.simulate import simulate_history, ticks_for_days


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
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
    sim.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    write_simulated_history(load_catalog(args.catalog), args.days, args.seed, Path(args.out), args.csv)
    return 0


def write_simulated_history(
    catalog: Catalog, days: float, seed: int, out: Path, csv: str | Path | None = None
) -> PlantHistory:
    """Simulate ``days`` and write the bag at ``out`` (and the CSV). Raises RecordingError if either exists."""
    n_ticks = ticks_for_days(catalog, days)
    for target in (out, Path(csv) if csv else None):
        if target is not None and target.exists():
            raise RecordingError(f"{target}: exists already; choose a new output path")
    with progress_bar(n_ticks, "simulate") as advance:
        history = simulate_history(catalog, days, seed, progress=advance)
    with progress_bar(len(history), "write bag") as advance:
        write_history_bag(out, history, progress=advance)
    if csv:
        write_history_csv(Path(csv), history)
    print(f"{out}: {len(history)} frames over {days:g} plant days")
    return history
