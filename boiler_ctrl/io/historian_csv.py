"""Historian CSV export: a time column, then one column per signal.

Writing uses ``timestamp`` (ISO 8601, UTC) and the catalog names. Reading accepts what real
historians produce: another time column name and format (:class:`CsvFormat`), naive local times
in a named zone, ``;`` or tab delimiters and decimal commas (detected), historian tag names mapped
to catalog signals, rows out of order, repeated stamps, gaps, extra columns (ignored), columns in
any order, cells marked bad (read as NaN, a bad value, counted where rows are used). A missing
column, a column without a single number, or an unparsable time is a clear error.
"""

from __future__ import annotations

import csv
import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

import numpy as np

from boiler_ctrl.core.catalog import Catalog
from boiler_ctrl.core.errors import DataError, RecordingError
from boiler_ctrl.core.history import NS_PER_S, PlantHistory, iso_from_ns, ns_from_iso
from boiler_ctrl.core.names import name_list
from boiler_ctrl.io.staging import complete_or_nothing

TIMESTAMP_COLUMN = "timestamp"
ISO_8601 = "iso8601"
EPOCH_UNITS = {"epoch_s": NS_PER_S, "epoch_ms": NS_PER_S // 1000}
DELIMITERS = (",", ";", "\t", "|")
SNIFF_BYTES = 64 * 1024
_DECIMAL_COMMA = re.compile(r"[-+]?\d+,\d+")
_DECIMAL_POINT = re.compile(r"[-+]?\d*\.\d+(e[-+]?\d+)?", re.IGNORECASE)


@dataclass(frozen=True)
class CsvFormat:
    """How an export is written. ``delimiter``/``decimal`` None: detected from the file's start.
    ``columns``: catalog signal -> the historian's column name (the tag map's ``historian``)."""

    time_column: str = TIMESTAMP_COLUMN
    time_format: str = ISO_8601  # iso8601, epoch_s, epoch_ms or a strftime pattern
    timezone: str = "UTC"  # of times written without an offset
    delimiter: str | None = None
    decimal: str | None = None
    columns: Mapping[str, str] = field(default_factory=dict)


DEFAULT_FORMAT = CsvFormat()


def write_history_csv(out: Path, history: PlantHistory, progress: Callable[[int], None] | None = None) -> Path:
    """Write ``history`` as a historian CSV at ``out`` (must not exist). Raises RecordingError."""
    with complete_or_nothing(Path(out)) as scratch:
        try:
            with scratch.open("w", newline="", encoding="utf-8") as handle:
                writer = csv.writer(handle)
                writer.writerow([TIMESTAMP_COLUMN, *history.names])
                for i, stamp_ns in enumerate(history.stamps_ns.tolist()):
                    writer.writerow([iso_from_ns(stamp_ns), *(repr(float(v)) for v in history.values[i])])
                    if progress is not None:
                        progress(1)
        except OSError as err:
            raise RecordingError(f"{out}: cannot write CSV: {err.strerror or err}") from err
    return Path(out)


def read_history_csv(path: Path, catalog: Catalog, fmt: CsvFormat = DEFAULT_FORMAT) -> PlantHistory:
    """Read a historian CSV into a catalog-ordered, time-sorted history, as ``fmt`` says the file
    is written (delimiter and decimal mark detected when not given).

    Raises DataError naming the file, and the column or line, that is wrong.
    """
    path = Path(path)
    try:
        with path.open(newline="", encoding="utf-8-sig") as handle:
            sample = handle.read(SNIFF_BYTES)
            handle.seek(0)
            delimiter = fmt.delimiter or detect_delimiter(sample)
            decimal = fmt.decimal or detect_decimal(sample, delimiter)
            reader = csv.reader(handle, delimiter=delimiter)
            header = next(reader, None)
            if header is None:
                raise DataError(f"{path}: empty file")
            header = [h.strip() for h in header]
            t_col, cols = _header_columns(path, header, catalog, fmt, delimiter)
            parse_time = time_parser(fmt.time_format, fmt.timezone)
            number = _number if decimal == "." else _comma_number
            stamps: list[int] = []
            rows: list[list[float]] = []
            for line_no, row in enumerate(reader, start=2):
                if not row or all(not cell.strip() for cell in row):
                    continue
                cell = row[t_col] if t_col < len(row) else ""
                try:
                    stamps.append(parse_time(cell))
                except (ValueError, OverflowError) as err:
                    raise DataError(
                        f"{path}:{line_no}: time {cell!r} in column {fmt.time_column!r} does not parse as "
                        f"{fmt.time_format} ({err}); --time-format names the format"
                    ) from err
                # historians write "Bad", "I/O Timeout", "No Data" or nothing for a bad read: such a
                # cell is a bad value (NaN), so its row is left out of learning and counted there
                rows.append([number(row[c]) if c < len(row) else math.nan for c in cols])
    except OSError as err:
        raise DataError(f"{path}: cannot read CSV: {err.strerror or err}") from err
    except UnicodeDecodeError as err:
        raise DataError(f"{path}: not UTF-8 text ({err.reason} at byte {err.start})") from err
    except csv.Error as err:
        raise DataError(f"{path}: not a readable CSV: {err}") from err
    if not rows:
        raise DataError(f"{path}: no data rows")
    values = np.asarray(rows, dtype=float)
    unreadable = [name for name, column in zip(catalog.names, values.T, strict=True) if not np.isfinite(column).any()]
    if unreadable:
        raise DataError(
            f"{path}: no number at all in the columns of {name_list(unreadable)} (catalog {catalog.source}; "
            f"read with delimiter {delimiter!r} and decimal mark {decimal!r})"
        )
    return PlantHistory.from_unsorted(catalog.names, np.asarray(stamps), values, source=str(path))


def _header_columns(
    path: Path, header: list[str], catalog: Catalog, fmt: CsvFormat, delimiter: str
) -> tuple[int, list[int]]:
    """The time column's index and each catalog signal's column index. Raises DataError."""
    if fmt.time_column not in header:
        raise DataError(
            f"{path}: no time column {fmt.time_column!r} (read with delimiter {delimiter!r}; the header has "
            f"{name_list(header)}); name it with --time-column"
        )
    wanted = [fmt.columns.get(n, n) for n in catalog.names]
    missing = [
        f"{n} (column {c!r})" if c != n else n for n, c in zip(catalog.names, wanted, strict=True) if c not in header
    ]
    if missing:
        raise DataError(
            f"{path}: missing the columns of {name_list(missing)} (catalog {catalog.source}); map historian "
            "tags to catalog signals in the 'historian' section of the --tag-map file"
        )
    return header.index(fmt.time_column), [header.index(c) for c in wanted]


def detect_delimiter(sample: str) -> str:
    """The candidate that splits the header into the most fields and every sample line into as many."""
    lines = [line for line in sample.splitlines()[:20] if line.strip()]
    best, best_fields = ",", 1
    for candidate in DELIMITERS:
        counts = [len(row) for row in csv.reader(lines, delimiter=candidate)]
        body = counts[1:-1] if len(counts) > 2 else counts[1:]  # the last sampled line may be cut
        if counts and counts[0] > best_fields and all(c == counts[0] for c in body):
            best, best_fields = candidate, counts[0]
    return best


def detect_decimal(sample: str, delimiter: str) -> str:
    """``,`` when the delimiter is not a comma and the sample's numbers use a decimal comma only."""
    if delimiter == ",":
        return "."
    cells = [cell.strip() for line in sample.splitlines()[1:20] for cell in line.split(delimiter)]
    comma = sum(bool(_DECIMAL_COMMA.fullmatch(c)) for c in cells)
    point = sum(bool(_DECIMAL_POINT.fullmatch(c)) for c in cells)
    return "," if comma > 0 and point == 0 else "."


def time_parser(time_format: str, timezone: str) -> Callable[[str], int]:
    """A function from a time cell to integer ns since the epoch, for ``time_format`` (``iso8601``,
    ``epoch_s``, ``epoch_ms`` or a strftime pattern); a time without an offset is in ``timezone``
    (an IANA name). Raises DataError for an unknown zone; the parser raises ValueError."""
    try:
        zone = ZoneInfo(timezone)
    except (ZoneInfoNotFoundError, ValueError) as err:
        raise DataError(f"unknown time zone {timezone!r} (an IANA name such as UTC or Europe/Berlin)") from err
    if time_format == ISO_8601:
        return lambda cell: ns_from_iso(cell, zone)
    if time_format in EPOCH_UNITS:
        unit_ns = EPOCH_UNITS[time_format]
        return lambda cell: _epoch_ns(cell, unit_ns)
    if "%" not in time_format:
        raise DataError(
            f"time format {time_format!r} is none of {ISO_8601}, {', '.join(EPOCH_UNITS)} or a strftime pattern"
        )

    def strftime_ns(cell: str) -> int:
        parsed = datetime.strptime(cell.strip(), time_format)
        if parsed.tzinfo is None:
            parsed = parsed.replace(tzinfo=zone)
        return int(parsed.replace(microsecond=0).timestamp()) * NS_PER_S + parsed.microsecond * 1000

    return strftime_ns


def _epoch_ns(cell: str, unit_ns: int) -> int:
    value = float(cell)
    if not math.isfinite(value):
        raise ValueError("not a finite number")
    return round(value * unit_ns)


def _number(cell: str) -> float:
    try:
        return float(cell)
    except ValueError:
        return math.nan


def _comma_number(cell: str) -> float:
    return _number(cell.replace(",", ".")) if "." not in cell else math.nan
