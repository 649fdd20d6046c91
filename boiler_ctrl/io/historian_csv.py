"""Historian CSV export: a ``timestamp`` column (ISO 8601), then one column per signal.

Reading accepts what real historians produce: rows out of order, gaps, extra columns (ignored),
columns in any order, cells marked bad (read as NaN, a bad value). A missing catalog column, a
catalog column without a single number, or an unparsable time is a clear error.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np

from boiler_ctrl.core.catalog import Catalog
from boiler_ctrl.core.errors import DataError, RecordingError
from boiler_ctrl.core.history import PlantHistory, iso_from_ns, ns_from_iso
from boiler_ctrl.core.names import name_list
from boiler_ctrl.io.staging import complete_or_nothing

TIMESTAMP_COLUMN = "timestamp"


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


def read_history_csv(path: Path, catalog: Catalog) -> PlantHistory:
    """Read a historian CSV into a catalog-ordered, time-sorted history.

    Raises DataError naming the file, and the column or line, that is wrong.
    """
    path = Path(path)
    try:
        with path.open(newline="", encoding="utf-8-sig") as handle:
            reader = csv.reader(handle)
            header = next(reader, None)
            if header is None:
                raise DataError(f"{path}: empty file")
            header = [h.strip() for h in header]
            if TIMESTAMP_COLUMN not in header:
                raise DataError(f"{path}: no {TIMESTAMP_COLUMN!r} column")
            missing = [n for n in catalog.names if n not in header]
            if missing:
                raise DataError(f"{path}: missing catalog columns {name_list(missing)} (catalog {catalog.source})")
            t_col = header.index(TIMESTAMP_COLUMN)
            cols = [header.index(n) for n in catalog.names]
            stamps: list[int] = []
            rows: list[list[float]] = []
            for line_no, row in enumerate(reader, start=2):
                if not row or all(not cell.strip() for cell in row):
                    continue
                try:
                    stamps.append(ns_from_iso(row[t_col]))
                except (ValueError, IndexError) as err:
                    raise DataError(
                        f"{path}:{line_no}: bad timestamp {row[t_col] if t_col < len(row) else ''!r}"
                    ) from err
                # historians write "Bad", "I/O Timeout", "No Data" or nothing for a bad read: such a
                # cell is a bad value (NaN), so its row is left out of learning, as any bad data is
                rows.append([_number(row[c]) if c < len(row) else math.nan for c in cols])
    except OSError as err:
        raise DataError(f"{path}: cannot read CSV: {err.strerror or err}") from err
    if not rows:
        raise DataError(f"{path}: no data rows")
    values = np.asarray(rows, dtype=float)
    unreadable = [name for name, column in zip(catalog.names, values.T, strict=True) if not np.isfinite(column).any()]
    if unreadable:
        raise DataError(
            f"{path}: no number at all in the catalog columns {name_list(unreadable)} (catalog {catalog.source})"
        )
    return PlantHistory.from_unsorted(catalog.names, np.asarray(stamps), values)


def _number(cell: str) -> float:
    try:
        return float(cell)
    except ValueError:
        return math.nan
