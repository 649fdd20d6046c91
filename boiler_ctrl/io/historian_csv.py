"""Historian CSV export: a time column, then one column per signal.

Writing uses ``timestamp`` (ISO 8601, UTC) and the catalog names. Reading accepts what real
historians produce: another time column name and format (:class:`CsvFormat`), naive local times
in a named zone, ``;`` or tab delimiters and decimal commas (detected), historian tag names mapped
to catalog signals, rows out of order, repeated stamps, gaps, extra columns (ignored), columns in
any order, cells marked bad (read as NaN, a bad value, counted where rows are used). A missing
column, a column without a single number, or an unparsable time is a clear error.

Reading streams: an export of any size is read line by line into int64 stamps and float64 columns
of the catalog's signals only, in numpy blocks (no Python object per cell outlives its chunk, no
text is kept), then sorted once by a scatter that frees each block as it goes. A line longer than
``max_line_chars`` is refused before more of it is read; ``since_ns``/``until_ns`` and
``max_rows`` keep a window of a long export (the rows left are counted, by reason).

A local time that the zone's clock change skips (the spring gap) or repeats (the autumn fold) is
refused with its lines named, or read as ``ambiguous`` says (:data:`AMBIGUOUS_HELP`).
"""

from __future__ import annotations

import csv
import itertools
import math
import operator
import re
from collections import Counter, deque
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime, tzinfo
from enum import StrEnum
from pathlib import Path
from typing import Protocol
from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

import numpy as np

from boiler_ctrl.core.catalog import Catalog
from boiler_ctrl.core.errors import ConfigError, DataError, RecordingError
from boiler_ctrl.core.history import (
    DUPLICATE_STAMP,
    NS_PER_S,
    PlantHistory,
    Provenance,
    first_of_each_stamp,
    iso_from_ns,
)
from boiler_ctrl.core.names import name_list
from boiler_ctrl.io.staging import complete_or_nothing

TIMESTAMP_COLUMN = "timestamp"
ISO_8601 = "iso8601"
EPOCH_UNITS = {"epoch_s": NS_PER_S, "epoch_ms": NS_PER_S // 1000}
DELIMITERS = (",", ";", "\t", "|")
SNIFF_BYTES = 64 * 1024  # the delimiter and decimal mark are detected on the header and up to
SNIFF_LINES = 20  # this many lines after it, whole lines, within about this many characters
MAX_LINE_CHARS = 2**20  # a line of a historian export is a few kB; one of a MiB is not an export
# numpy blocks of at least this many bytes: malloc maps and unmaps such blocks whole, so a block
# freed while the rows are sorted goes back to the system at once (smaller ones stay in the heap)
BLOCK_BYTES = 64 * 2**20
FIRST_BLOCK_ROWS = 4096  # blocks grow from this to BLOCK_BYTES as rows come: a small file stays small
CHUNK_CELLS = 2**16  # text cells parsed into numbers at a time (a few MB of Python strings)
SHOWN_LINES = 10  # lines named in a message, then a count
OUTSIDE_WINDOW = "outside the window --since/--until"
BEYOND_MAX_ROWS = "older than the latest --max-rows rows"
_DECIMAL_COMMA = re.compile(r"[-+]?\d+,\d+")
_DECIMAL_POINT = re.compile(r"[-+]?\d*\.\d+(e[-+]?\d+)?", re.IGNORECASE)
_EPOCH = datetime(1970, 1, 1, tzinfo=UTC)
_INT64 = np.iinfo(np.int64)


class Ambiguous(StrEnum):
    """How a local time written without an offset is read when the zone's clock change makes it
    nonexistent (the gap) or ambiguous (the fold); see :data:`AMBIGUOUS_HELP`."""

    REFUSE = "refuse"
    EARLIER = "earlier"
    LATER = "later"
    INFER = "infer"


AMBIGUOUS_HELP = (
    "local times (written without an offset) at a clock change of --timezone: 'refuse' (default) names "
    "the rows; 'earlier'/'later' read each as the earlier/later of the two instants it can mean: in "
    "the fold (the hour repeated when clocks go back) its first (summer time) or second (standard "
    "time) occurrence, in the gap (the hour skipped when clocks go forward) the wall time moved back "
    "or on by the gap (New York, 02:30 on the spring day: 01:30 EST or 03:30 EDT); 'infer' reads a "
    "fold written twice in time order, each time as the earliest instant not before the row above "
    "(refused: a gap, a fold row first in the file, out of order, or repeating the row above). A "
    "time written with an offset or Z is never ambiguous"
)


@dataclass(frozen=True)
class CsvFormat:
    """How an export is written, and which of its rows to read. ``delimiter``/``decimal`` None:
    detected from the file's start. ``columns``: catalog signal -> the historian's column name
    (the tag map's ``historian``). ``since_ns``/``until_ns``: keep rows at or after / before these
    instants; ``max_rows``: keep only the latest this many stamps (0: all). ``max_line_chars``: a
    longer line is refused."""

    time_column: str = TIMESTAMP_COLUMN
    time_format: str = ISO_8601  # iso8601, epoch_s, epoch_ms or a strftime pattern
    timezone: str = "UTC"  # of times written without an offset
    delimiter: str | None = None
    decimal: str | None = None
    columns: Mapping[str, str] = field(default_factory=dict)
    ambiguous: Ambiguous = Ambiguous.REFUSE
    since_ns: int | None = None
    until_ns: int | None = None
    max_rows: int = 0
    max_line_chars: int = MAX_LINE_CHARS

    def __post_init__(self) -> None:
        if self.max_rows < 0:
            raise ConfigError(f"--max-rows must not be negative, found {self.max_rows}")
        if self.max_line_chars < 1:
            raise ConfigError(f"--max-line-chars must be positive, found {self.max_line_chars}")
        if self.since_ns is not None and self.until_ns is not None and self.until_ns <= self.since_ns:
            raise ConfigError(
                f"--until {iso_from_ns(self.until_ns)} is not after --since {iso_from_ns(self.since_ns)}: no row "
                "could be read"
            )

    @property
    def selects_rows(self) -> bool:
        return self.since_ns is not None or self.until_ns is not None or self.max_rows > 0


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


class TextLines(Protocol):
    def readline(self, size: int = -1, /) -> str: ...


def read_history_csv(
    path: Path, catalog: Catalog, fmt: CsvFormat = DEFAULT_FORMAT, *, block_rows: int = 0
) -> PlantHistory:
    """Read a historian CSV into a catalog-ordered, time-sorted history, as ``fmt`` says the file
    is written (delimiter and decimal mark detected when not given) and which rows to keep.
    ``block_rows``: the most rows of a numpy block (0: about BLOCK_BYTES of them).

    Raises DataError naming the file, and the column or line, that is wrong.
    """
    path = Path(path)
    try:
        with path.open(newline="", encoding="utf-8-sig") as handle:
            return read_history_stream(handle, str(path), catalog, fmt, block_rows=block_rows)
    except OSError as err:
        raise DataError(f"{path}: cannot read CSV: {err.strerror or err}") from err


def read_history_stream(
    stream: TextLines, name: str, catalog: Catalog, fmt: CsvFormat = DEFAULT_FORMAT, *, block_rows: int = 0
) -> PlantHistory:
    """:func:`read_history_csv` on any text stream that has ``readline(size)``; ``name`` stands
    for it in messages. Raises DataError."""
    lines = _BoundedLines(stream, name, fmt.max_line_chars)
    try:
        sample = "".join(lines.look_ahead(SNIFF_LINES + 1, SNIFF_BYTES))
        delimiter = fmt.delimiter or detect_delimiter(sample)
        decimal = fmt.decimal or detect_decimal(sample, delimiter)
        records = lines.records(delimiter)
        header = next(records, None)
        if header is None:
            raise DataError(f"{name}: empty file")
        header = [h.strip() for h in header]
        t_col, cols = _header_columns(name, header, catalog, fmt, delimiter)
        table = _RowTable(name, catalog, fmt, block_rows)
        _read_rows(records, lines, table, t_col, cols, len(header), decimal, delimiter)
    except UnicodeDecodeError as err:  # decoded a block at a time: the line is where it surfaced
        raise DataError(f"{name}: not UTF-8 text ({err.reason}), near line {lines.lines_read + 1}") from err
    except csv.Error as err:
        raise DataError(f"{name}:{lines.number}: not a readable CSV: {err}") from err
    return table.history(delimiter, decimal)


class _BoundedLines:
    """The stream's physical lines, one at a time; a line longer than ``limit`` characters is
    refused (DataError naming it and the limit) having read at most ``limit + 2`` of it.
    ``number``: the last line handed out (as csv.reader's ``line_num`` counts)."""

    def __init__(self, stream: TextLines, name: str, limit: int) -> None:
        self.stream, self.name, self.limit = stream, name, limit
        self.lines_read = 0  # from the stream (some may wait in ``ahead``)
        self.number = 0
        self.ahead: deque[str] = deque()

    def __iter__(self) -> Iterator[str]:
        return self

    def __next__(self) -> str:
        line = self.ahead.popleft() if self.ahead else self._read()
        if not line:
            raise StopIteration
        self.number += 1
        return line

    def look_ahead(self, count: int, chars: int) -> list[str]:
        """Up to ``count`` lines (fewer once ``chars`` characters are read), kept to be read again."""
        while len(self.ahead) < count and sum(map(len, self.ahead)) < chars:
            line = self._read()
            if not line:
                break
            self.ahead.append(line)
        return list(self.ahead)

    def records(self, delimiter: str) -> Iterator[list[str]]:
        """The CSV records: a line without a quote split at the delimiter (what csv.reader makes of
        it, in a third of the time), a line with one read by csv.reader, with the lines a quoted
        cell runs over."""
        for line in self:
            if '"' in line:
                yield next(csv.reader(itertools.chain([line], self), delimiter=delimiter), [])
            else:
                yield line.rstrip("\r\n").split(delimiter)

    def _read(self) -> str:
        line = self.stream.readline(self.limit + 2)  # the line and its \r\n
        if line:
            self.lines_read += 1
            if len(line) > self.limit and len(line.rstrip("\r\n")) > self.limit:
                raise DataError(
                    f"{self.name}:{self.lines_read}: a line longer than {self.limit} characters, refused before it is "
                    "read whole (no historian writes such a row; if this export does, raise the limit with "
                    "--max-line-chars)"
                )
        return line


def _read_rows(
    records: Iterator[list[str]],
    lines: _BoundedLines,
    table: _RowTable,
    t_col: int,
    cols: list[int],
    n_header: int,
    decimal: str,
    delimiter: str,
) -> None:
    """Every data row of ``records`` into ``table``, a chunk at a time: only the time cell and the
    catalog's cells are taken from a row, and the row is let go."""
    width = len(cols)
    wanted = (t_col, *cols)
    need = max(wanted) + 1
    pick_cells: Callable[[list[str]], Sequence[str]] = (
        operator.itemgetter(*cols) if width > 1 else lambda r: (r[cols[0]],)
    )
    chunk_rows = max(16, CHUNK_CELLS // (width + 1))
    times: list[str] = []
    cells: list[str] = []
    line_numbers: list[int] = []
    for fields in records:
        n = len(fields)
        row = fields
        if n < need:  # a line cut short (an export being written), or a blank one
            if all(not cell.strip() for cell in fields):
                continue
            row = fields + [""] * (need - n)  # its missing cells are bad values
        elif n > n_header and any(cell.strip() for cell in row[n_header:]):
            raise DataError(
                f"{table.name}:{lines.number}: {n} fields, but the header has {n_header}: a delimiter "
                f"{delimiter!r} inside a cell would put every cell after it under the wrong column (quote the cell, "
                "or export with another delimiter)"
            )
        time_cell = row[t_col]
        if not time_cell.strip() and all(not cell.strip() for cell in row):
            continue
        times.append(time_cell)
        cells.extend(pick_cells(row))
        line_numbers.append(lines.number)
        if len(times) >= chunk_rows:
            table.add(times, cells, line_numbers, decimal)
            times, cells, line_numbers = [], [], []
    if times:
        table.add(times, cells, line_numbers, decimal)


class _RowTable:
    """The rows kept so far, in the file's order: int64 stamps and catalog-ordered float64 values in
    numpy blocks, nothing else. With ``max_rows``, compacted to the latest stamps whenever the
    blocks hold more than ``max_rows`` plus a block; each kept row then carries how many rows of
    its stamp it stands for, so that the accounting does not depend on when that happened."""

    def __init__(self, name: str, catalog: Catalog, fmt: CsvFormat, block_rows: int) -> None:
        self.name, self.catalog, self.fmt = name, catalog, fmt
        self.width = len(catalog.names)
        self.block_rows = block_rows or max(FIRST_BLOCK_ROWS, BLOCK_BYTES // (8 * self.width))
        self.parse_time = time_parser(fmt.time_format, fmt.timezone)
        self.clock = _ClockChanges(fmt.ambiguous, fmt.timezone)
        self.blocks: list[_Block] = []
        self.held = 0
        self.read = 0
        self.outside = 0
        self.beyond = 0
        self.cutoff_ns: int | None = None  # with max_rows: older rows can no longer be among the latest
        self.first_ns: int | None = None
        self.last_ns: int | None = None

    def add(self, times: list[str], cells: list[str], line_numbers: list[int], decimal: str) -> None:
        self.read += len(times)
        stamps, parsed = self._stamps(times, line_numbers)
        if parsed.any():
            low, high = int(stamps[parsed].min()), int(stamps[parsed].max())
            self.first_ns = low if self.first_ns is None else min(self.first_ns, low)
            self.last_ns = high if self.last_ns is None else max(self.last_ns, high)
        keep = parsed.copy()
        if self.fmt.since_ns is not None:
            keep &= stamps >= self.fmt.since_ns
        if self.fmt.until_ns is not None:
            keep &= stamps < self.fmt.until_ns
        self.outside += int(parsed.sum() - keep.sum())
        if self.cutoff_ns is not None:
            older = keep & (stamps < self.cutoff_ns)
            self.beyond += int(older.sum())
            keep &= ~older
        kept = int(keep.sum())
        if kept == 0:
            return
        if kept < len(times):
            cells = list(itertools.compress(cells, np.repeat(keep, self.width).tolist()))
            stamps = stamps[keep]
        self._append(stamps, _numbers(cells, decimal).reshape(kept, self.width))

    def _stamps(self, times: list[str], line_numbers: list[int]) -> tuple[np.ndarray, np.ndarray]:
        """The chunk's stamps (ns) and which rows have one (the others wait to be refused)."""
        parsed = np.ones(len(times), dtype=bool)
        try:
            stamps = np.fromiter(map(self.parse_time, times), dtype=np.int64, count=len(times))
        except (ValueError, OverflowError, ClockChange):  # the rare chunk: again one by one, to name the line
            stamps = np.zeros(len(times), dtype=np.int64)
            for i, (cell, line) in enumerate(zip(times, line_numbers, strict=True)):
                stamp = self._stamp(cell, line)
                if stamp is None:
                    parsed[i] = False
                else:
                    stamps[i] = self.clock.previous_ns = stamp
        else:
            self.clock.previous_ns = int(stamps[-1])
        return stamps, parsed

    def _stamp(self, cell: str, line: int) -> int | None:
        try:
            stamp = self.parse_time(cell)
        except ClockChange as change:
            resolved = self.clock.resolve(change, line, cell)
            if resolved is None:
                return None
            stamp = resolved
        except (ValueError, OverflowError) as err:
            raise DataError(
                f"{self.name}:{line}: time {cell!r} in column {self.fmt.time_column!r} does not parse as "
                f"{self.fmt.time_format} ({err}); --time-format names the format"
            ) from err
        if not _INT64.min <= stamp <= _INT64.max:
            raise DataError(f"{self.name}:{line}: time {cell!r} is beyond the years 1677-2262 of int64 ns")
        return stamp

    def _append(self, stamps: np.ndarray, values: np.ndarray) -> None:
        done = 0
        while done < stamps.size:
            if not self.blocks or self.blocks[-1].full:
                rows = min(self.block_rows, max(FIRST_BLOCK_ROWS, self.held + done))
                self.blocks.append(_Block.empty(rows, self.width))
            done += self.blocks[-1].take(stamps[done:], values[done:])
        self.held += stamps.size
        if self.fmt.max_rows and self.held > self.fmt.max_rows + self.block_rows:
            stamps, values, weights = self._gather()
            self.blocks = [_Block(stamps, values, weights, stamps.size)]
            self.held = stamps.size
            if stamps.size == self.fmt.max_rows:
                self.cutoff_ns = int(stamps[0])

    def _gather(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The blocks' rows as one table in time order, the first row of each stamp (the latest
        ``max_rows`` stamps), with the rows each stands for; frees each block once it is copied."""
        stamps = np.concatenate([b.stamps[: b.filled] for b in self.blocks]) if self.blocks else np.zeros(0, np.int64)
        weights = np.concatenate([b.row_weights() for b in self.blocks]) if self.blocks else np.zeros(0, np.int64)
        order, starts = first_of_each_stamp(stamps)
        kept = order[starts]
        per_stamp = np.add.reduceat(weights[order], starts) if starts.size else weights[:0]
        del order, weights
        if self.fmt.max_rows and kept.size > self.fmt.max_rows:
            cut = kept.size - self.fmt.max_rows
            self.beyond += int(per_stamp[:cut].sum())
            kept, per_stamp = kept[cut:], per_stamp[cut:]
        destination = np.full(stamps.size, -1, dtype=np.int64)
        destination[kept] = np.arange(kept.size)
        values = np.empty((kept.size, self.width), dtype=np.float64)
        offset = 0
        while self.blocks:
            block = self.blocks.pop(0)
            rows = destination[offset : offset + block.filled]
            offset += block.filled
            taken = rows >= 0
            if taken.all():
                values[rows] = block.values[: block.filled]
            elif taken.any():
                values[rows[taken]] = block.values[: block.filled][taken]
            del block  # its memory goes back before the next block is copied
        return stamps[kept], values, per_stamp

    def history(self, delimiter: str, decimal: str) -> PlantHistory:
        self.clock.raise_refused(self.name)
        if self.read == 0:
            raise DataError(f"{self.name}: no data rows")
        stamps, values, per_stamp = self._gather()
        if stamps.size == 0:
            since = iso_from_ns(self.fmt.since_ns) if self.fmt.since_ns is not None else "the start"
            until = iso_from_ns(self.fmt.until_ns) if self.fmt.until_ns is not None else "the end"
            raise DataError(
                f"{self.name}: no rows from {since} to {until} (--since/--until); the export's rows span "
                f"{iso_from_ns(self.first_ns or 0)} to {iso_from_ns(self.last_ns or 0)}"
            )
        unreadable = [n for j, n in enumerate(self.catalog.names) if not np.isfinite(values[:, j]).any()]
        if unreadable:
            raise DataError(
                f"{self.name}: no number at all in the columns of {name_list(unreadable)} (catalog "
                f"{self.catalog.source}; read with delimiter {delimiter!r} and decimal mark {decimal!r})"
            )
        dropped = {OUTSIDE_WINDOW: self.outside, BEYOND_MAX_ROWS: self.beyond}
        dropped[DUPLICATE_STAMP] = int(per_stamp.sum()) - stamps.size
        provenance = Provenance(self.name, self.read, {k: n for k, n in dropped.items() if n})
        return PlantHistory(self.catalog.names, stamps, values, provenance)


@dataclass
class _Block:
    stamps: np.ndarray  # (rows,) int64
    values: np.ndarray  # (rows, width) float64
    weights: np.ndarray | None  # rows of the file each row stands for (None: one each)
    filled: int = 0

    @classmethod
    def empty(cls, rows: int, width: int) -> _Block:
        # np.empty: the pages of rows not yet filled are never touched, so they cost no memory
        return cls(np.empty(rows, dtype=np.int64), np.empty((rows, width), dtype=np.float64), None)

    @property
    def full(self) -> bool:
        return self.filled >= self.stamps.size

    def take(self, stamps: np.ndarray, values: np.ndarray) -> int:
        n = min(stamps.size, self.stamps.size - self.filled)
        self.stamps[self.filled : self.filled + n] = stamps[:n]
        self.values[self.filled : self.filled + n] = values[:n]
        self.filled += n
        return n

    def row_weights(self) -> np.ndarray:
        return self.weights[: self.filled] if self.weights is not None else np.ones(self.filled, dtype=np.int64)


def _numbers(cells: list[str], decimal: str) -> np.ndarray:
    """The cells as float64; a cell that is no number (historians write "Bad", "I/O Timeout", "No
    Data" or nothing for a bad read) is a bad value, NaN, so its row is left out and counted where
    rows are used."""
    if decimal == ".":
        try:
            return np.array(cells, dtype=np.float64)  # float() on each cell, straight into the array
        except ValueError:
            return np.fromiter(map(_number, cells), dtype=np.float64, count=len(cells))
    return np.fromiter(map(_comma_number, cells), dtype=np.float64, count=len(cells))


def _header_columns(
    name: str, header: list[str], catalog: Catalog, fmt: CsvFormat, delimiter: str
) -> tuple[int, list[int]]:
    """The time column's index and each catalog signal's column index. Raises DataError."""
    if fmt.time_column not in header:
        raise DataError(
            f"{name}: no time column {fmt.time_column!r} (read with delimiter {delimiter!r}; the header has "
            f"{name_list(header)}); name it with --time-column"
        )
    wanted = [fmt.columns.get(n, n) for n in catalog.names]
    missing = [
        f"{n} (column {c!r})" if c != n else n for n, c in zip(catalog.names, wanted, strict=True) if c not in header
    ]
    if missing:
        raise DataError(
            f"{name}: missing the columns of {name_list(missing)} (catalog {catalog.source}); map historian "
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


# --- time


class ClockChange(Exception):  # noqa: N818 (not an error: the reader decides what it is)
    """A local time without an offset that the zone's clock change skips (``gap``) or repeats: the
    two instants it can mean, the offsets before and after the change applied to it."""

    def __init__(self, earlier_ns: int, later_ns: int, gap: bool) -> None:
        super().__init__(earlier_ns, later_ns, gap)
        self.earlier_ns, self.later_ns, self.gap = earlier_ns, later_ns, gap


def time_parser(time_format: str, timezone: str) -> Callable[[str], int]:
    """A function from a time cell to integer ns since the epoch, for ``time_format`` (``iso8601``,
    ``epoch_s``, ``epoch_ms`` or a strftime pattern); a time without an offset is in ``timezone``
    (an IANA name). Raises DataError for an unknown zone; the parser raises ValueError, or
    ClockChange for a local time that the zone's clocks skip or repeat."""
    zone = _zone(timezone)
    if time_format == ISO_8601:
        return lambda cell: instant_ns(datetime.fromisoformat(cell.strip().replace("Z", "+00:00")), zone)
    if time_format in EPOCH_UNITS:
        unit_ns = EPOCH_UNITS[time_format]
        return lambda cell: _epoch_ns(cell, unit_ns)
    if "%" not in time_format:
        raise DataError(
            f"time format {time_format!r} is none of {ISO_8601}, {', '.join(EPOCH_UNITS)} or a strftime pattern"
        )
    return lambda cell: instant_ns(datetime.strptime(cell.strip(), time_format), zone)


def instant_ns(moment: datetime, zone: tzinfo) -> int:
    """``moment`` in ns since the epoch; without an offset, a local time of ``zone``. Raises
    ClockChange when the zone's clock change makes that local time nonexistent or ambiguous."""
    if moment.tzinfo is not None:
        return _ns(moment)
    first, second = _ns(moment.replace(tzinfo=zone)), _ns(moment.replace(tzinfo=zone, fold=1))
    if first == second:
        return first
    # fold=0 takes the offset before the change: in a fold the earlier instant, in a gap the later
    raise ClockChange(min(first, second), max(first, second), gap=first > second)


def bound_ns(text: str, timezone: str, option: str) -> int:
    """An ISO 8601 time given as ``option`` (--since, --until): with its offset or Z, else in
    ``timezone``. Raises ConfigError for a time that does not parse, or that the zone's clock
    change skips or repeats."""
    zone = _zone(timezone)
    try:
        return instant_ns(datetime.fromisoformat(text.strip().replace("Z", "+00:00")), zone)
    except ValueError as err:
        raise ConfigError(
            f"{option} {text!r} is no ISO 8601 time, such as 2026-03-01T00:00:00Z (without an offset: in --timezone)"
        ) from err
    except ClockChange as change:
        raise ConfigError(
            f"{option} {text!r} {'does not exist' if change.gap else 'occurs twice'} in {timezone} (a clock change): "
            "give it with its offset, such as 2026-03-08T03:30:00-04:00"
        ) from change


def _zone(timezone: str) -> ZoneInfo:
    try:
        return ZoneInfo(timezone)
    except (ZoneInfoNotFoundError, ValueError) as err:
        raise DataError(f"unknown time zone {timezone!r} (an IANA name such as UTC or Europe/Berlin)") from err


def _ns(moment: datetime) -> int:
    delta = moment - _EPOCH
    return (delta.days * 86_400 + delta.seconds) * NS_PER_S + delta.microseconds * 1000


_GAP = "do not exist"
_FOLD = "occur twice"
_CLOCK_CHANGE = {_GAP: "(the clocks went forward over them)", _FOLD: "(the clocks went back over them)"}
_NO_ROW_ABOVE = "have no row above them to infer from"
_OUT_OF_ORDER = "are not in time order with the row above them"
_TOO_FAR = "are more than the repeated hour after the row above them"
_REPEATED = "repeat the instant of the row above them (a repeated row, or the hour's second pass?)"


class _ClockChanges:
    """Local times at the zone's clock changes met while reading: resolved as ``policy`` says, or
    kept (their lines and cells) to be refused once the whole file has been read."""

    def __init__(self, policy: Ambiguous, timezone: str) -> None:
        self.policy, self.timezone = policy, timezone
        self.previous_ns: int | None = None  # the instant of the row above, in the file's order (infer)
        self.counts: Counter[str] = Counter()
        self.shown: dict[str, list[str]] = {}

    def resolve(self, change: ClockChange, line: int, cell: str) -> int | None:
        """The instant ``cell`` (at ``line``) stands for, or None: refused."""
        outcome = self._outcome(change)
        if isinstance(outcome, int):
            return outcome
        self.counts[outcome] += 1
        shown = self.shown.setdefault(outcome, [])
        if len(shown) < SHOWN_LINES:
            shown.append(f"line {line} {cell.strip()!r}")
        return None

    def _outcome(self, change: ClockChange) -> int | str:
        """The instant, or why it is refused."""
        if self.policy is Ambiguous.EARLIER:
            return change.earlier_ns
        if self.policy is Ambiguous.LATER:
            return change.later_ns
        if change.gap or self.policy is Ambiguous.REFUSE:
            return _GAP if change.gap else _FOLD
        above = self.previous_ns
        if above is None:
            return _NO_ROW_ABOVE
        if above > change.later_ns:
            return _OUT_OF_ORDER
        chosen = change.earlier_ns if change.earlier_ns >= above else change.later_ns
        if chosen == above:
            return _REPEATED
        if chosen - above > change.later_ns - change.earlier_ns:
            return _TOO_FAR
        return chosen

    def raise_refused(self, name: str) -> None:
        if not self.counts:
            return
        parts = []
        for reason, count in self.counts.items():
            lines = ", ".join(self.shown[reason]) + (f" and {count - SHOWN_LINES} more" if count > SHOWN_LINES else "")
            if reason in _CLOCK_CHANGE:
                parts.append(
                    f"{count} rows at local times that {reason} in {self.timezone} {_CLOCK_CHANGE[reason]}: {lines}"
                )
            else:
                parts.append(f"{count} rows at repeated local times of {self.timezone} ({lines}) {reason}")
        advice = (
            "--ambiguous earlier or later reads each as the earlier or later instant it can mean"
            if self.policy is Ambiguous.INFER
            else "pass --ambiguous earlier or later to read each as the earlier or later instant it can mean, "
            "or infer for a repeated hour written twice in time order"
        )
        raise DataError(
            f"{name}: {'; '.join(parts)}; {advice} (see --help); or the export is not in {self.timezone} local time: "
            "pass its zone with --timezone"
        )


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
