"""The ``boiler-ctrl`` command line. Each subcommand lives in its own module and registers here."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from boiler_ctrl.errors import BoilerCtrlError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="boiler-ctrl",
        description="Supervisory combustion controller for coal-fired boilers (ROS 2 Jazzy).",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    check = sub.add_parser("catalog", help="validate a signal catalog and print its summary")
    check.add_argument("--catalog", help="catalog YAML (default: config/signals.yaml)")
    check.set_defaults(handler=_cmd_catalog)
    return parser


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
