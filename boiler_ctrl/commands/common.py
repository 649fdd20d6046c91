"""What several commands share: where plant history comes from, and showing a benchmark's result."""

from __future__ import annotations

import argparse
from pathlib import Path

from boiler_ctrl.core.catalog import Catalog
from boiler_ctrl.core.history import PlantHistory
from boiler_ctrl.core.tagmap import load_historian_columns
from boiler_ctrl.io.historian_csv import (
    AMBIGUOUS_HELP,
    EPOCH_UNITS,
    ISO_8601,
    MAX_LINE_CHARS,
    TIMESTAMP_COLUMN,
    Ambiguous,
    CsvFormat,
    bound_ns,
)
from boiler_ctrl.io.source import load_history

MAX_ROWS_HELP = "keep only the latest N rows (stamps) of the window (default: all)"


def add_history_source(
    parser: argparse.ArgumentParser, *, required: bool = True, max_rows_help: str = MAX_ROWS_HELP
) -> None:
    """One of --bag DIR and --csv FILE (exactly one when ``required``): where plant history comes
    from; and how the CSV is written and which of its rows to read."""
    source = parser.add_mutually_exclusive_group(required=required)
    source.add_argument("--bag", help="rosbag2 directory with PlantFrame messages")
    source.add_argument("--csv", help="historian CSV (a time column + one column per catalog signal)")
    add_csv_format(parser, max_rows_help=max_rows_help)


def add_csv_format(
    parser: argparse.ArgumentParser, *, tag_map: bool = True, max_rows_help: str = MAX_ROWS_HELP
) -> None:
    """How a historian CSV is written and which of its rows to read; with ``tag_map``, also
    --tag-map (whose 'historian' section names the columns), which a command with its own --tag-map
    leaves out."""
    fmt = parser.add_argument_group("historian CSV format and window")
    if tag_map:
        fmt.add_argument("--tag-map", default="", help="YAML tag map; its 'historian' section maps signals to columns")
    fmt.add_argument("--time-column", default=TIMESTAMP_COLUMN, help="name of the time column ('' for an empty header)")
    fmt.add_argument(
        "--time-format",
        default=ISO_8601,
        help=f"{ISO_8601} (default), {', '.join(EPOCH_UNITS)}, or a strftime pattern such as '%%m/%%d/%%Y %%H:%%M'",
    )
    fmt.add_argument("--timezone", default="UTC", help="IANA zone of times written without an offset (default UTC)")
    fmt.add_argument("--delimiter", default=None, help="field delimiter (default: detected among , ; tab |)")
    fmt.add_argument("--decimal", choices=[".", ","], default=None, help="decimal mark (default: detected)")
    fmt.add_argument(
        "--ambiguous", choices=[a.value for a in Ambiguous], default=Ambiguous.REFUSE.value, help=AMBIGUOUS_HELP
    )
    fmt.add_argument(
        "--since", default="", help="read rows from this ISO 8601 time on (without an offset: in --timezone)"
    )
    fmt.add_argument("--until", default="", help="read rows before this ISO 8601 time (not included)")
    fmt.add_argument("--max-rows", type=int, default=0, help=max_rows_help)
    fmt.add_argument(
        "--max-line-chars",
        type=int,
        default=MAX_LINE_CHARS,
        help=f"refuse a line longer than this, before it is read whole (default {MAX_LINE_CHARS})",
    )


def csv_format_of(args: argparse.Namespace, catalog: Catalog | None) -> CsvFormat:
    """The CSV format and window the options describe; its columns from the tag map when
    ``catalog`` is given (else left to the reader of the tag map). Raises ConfigError for a bad tag
    map or window."""
    delimiter = "\t" if args.delimiter in ("tab", "\\t") else args.delimiter
    return CsvFormat(
        time_column=args.time_column,
        time_format=args.time_format,
        timezone=args.timezone,
        delimiter=delimiter,
        decimal=args.decimal,
        columns=load_historian_columns(args.tag_map or "", catalog.names) if catalog is not None else {},
        ambiguous=Ambiguous(args.ambiguous),
        since_ns=bound_ns(args.since, args.timezone, "--since") if args.since else None,
        until_ns=bound_ns(args.until, args.timezone, "--until") if args.until else None,
        max_rows=args.max_rows,
        max_line_chars=args.max_line_chars,
    )


def history_of(args: argparse.Namespace, catalog: Catalog) -> PlantHistory:
    """The history --bag or --csv names. Raises DataError or ConfigError."""
    return load_history(catalog, bag=args.bag, csv=args.csv, csv_format=csv_format_of(args, catalog))


def show_results(out: str | Path) -> None:
    """Every benchmark writes results.md beside results.json; show it."""
    print((Path(out) / "results.md").read_text())
