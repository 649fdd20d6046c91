"""The ``boiler-ctrl`` entry point: one subcommand per module of this package, each registering its
own parser and handler. Nothing imports this module back."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

from boiler_ctrl.commands import audit, bench, catalog, demo, faults, keygen, layout, plot, run, simulate, train
from boiler_ctrl.core.errors import BoilerCtrlError

COMMANDS = (catalog, simulate, plot, train, run, audit, keygen, layout, faults, demo, bench)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="boiler-ctrl",
        description="Supervisory combustion controller for coal-fired boilers (ROS 2 Jazzy).",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in COMMANDS:
        command.add_parser(sub)
    return parser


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
    except BrokenPipeError:  # `boiler-ctrl audit RUN | head -1`: the reader has what it wanted
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
