"""What several commands share: where plant history comes from, and showing a benchmark's result."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_history_source(parser: argparse.ArgumentParser) -> None:
    """Exactly one of --bag DIR and --csv FILE: where plant history comes from."""
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--bag", help="rosbag2 directory with PlantFrame messages")
    source.add_argument("--csv", help="historian CSV (timestamp column + one column per catalog signal)")


def show_results(out: str | Path) -> None:
    """Every benchmark writes results.md beside results.json; show it."""
    print((Path(out) / "results.md").read_text())
