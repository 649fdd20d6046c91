"""``boiler-ctrl catalog``: validate a signal catalog and print its summary."""

from __future__ import annotations

import argparse

from boiler_ctrl.core.catalog import load_catalog


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    check = sub.add_parser("catalog", help="validate a signal catalog and print its summary")
    check.add_argument("--catalog", help="catalog YAML (default: config/signals.yaml)")
    check.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    catalog = load_catalog(args.catalog)
    print(f"{catalog.source}: plant {catalog.plant!r}, tick {catalog.tick_s:g} s, {len(catalog.signals)} signals")
    print(
        f"  targets: {len(catalog.targets)}  controllables: {len(catalog.controllables)}  measured: {len(catalog.measured)}"
    )
    for group in catalog.groups.values():
        print(f"  group {group.name} ({group.role.value}): {len(group.members)} signals")
    print(f"  sha256 {catalog.sha256}")
    return 0
