"""``boiler-ctrl layout``: the Foxglove Studio layout for a plant's recordings."""

from __future__ import annotations

import argparse
from pathlib import Path

from boiler_ctrl.core.catalog import load_catalog
from boiler_ctrl.io.foxglove import write_layout


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    layout = sub.add_parser(
        "layout",
        help="write a Foxglove layout for recordings and the live graph: per group what is advised, commanded "
        "and at the plant, predictions against what came, mode and reason, diagnostics (works in ADVISORY)",
    )
    layout.add_argument("--out", required=True, help="layout JSON to write")
    layout.add_argument("--catalog", help="catalog YAML (default: config/signals.yaml)")
    layout.add_argument("--namespace", default="", help="the unit's namespace, as given to run --namespace")
    layout.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    print(write_layout(load_catalog(args.catalog), Path(args.out), args.namespace))
    return 0
