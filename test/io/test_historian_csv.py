from __future__ import annotations

import csv
import tracemalloc
from collections.abc import Iterator

import numpy as np
import pytest

from boiler_ctrl.core.errors import DataError
from boiler_ctrl.core.history import DUPLICATE_STAMP, iso_from_ns, ns_from_iso
from boiler_ctrl.io.historian_csv import (
    BEYOND_MAX_ROWS,
    DEFAULT_FORMAT,
    OUTSIDE_WINDOW,
    CsvFormat,
    read_history_csv,
    read_history_stream,
    write_history_csv,
)
from boiler_ctrl.twin.simulate import simulate_history


def test_csv_has_the_same_rows_as_the_history(catalog, tmp_path):
    history = simulate_history(catalog, 0.5, seed=4)
    path = write_history_csv(tmp_path / "h.csv", history)
    with path.open() as handle:
        header = next(csv.reader(handle))
    assert header == ["timestamp", *catalog.names]
    back = read_history_csv(path, catalog)
    np.testing.assert_array_equal(back.stamps_ns, history.stamps_ns)
    np.testing.assert_array_equal(back.values, history.values)


def test_unsorted_csv_with_gaps_and_extra_columns_is_read(catalog, tmp_path):
    history = simulate_history(catalog, 0.5, seed=4)
    rows = list(range(len(history)))
    del rows[40:45]  # a gap
    shuffled = np.random.default_rng(0).permutation(rows)
    path = tmp_path / "messy.csv"
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["operator_note", *reversed(catalog.names), "timestamp"])
        for i in shuffled:
            writer.writerow(["ok", *reversed(history.values[i].tolist()), iso_from_ns(int(history.stamps_ns[i]))])
    back = read_history_csv(path, catalog)
    np.testing.assert_array_equal(back.stamps_ns, history.stamps_ns[rows])
    np.testing.assert_array_equal(back.values, history.values[rows])
    segments = back.segment_ids(catalog.tick_s)
    assert segments[39] == 0 and segments[40] == 1


def test_missing_column_is_named(catalog, tmp_path):
    path = tmp_path / "short.csv"
    path.write_text("timestamp," + ",".join(catalog.names[1:]) + "\n")
    with pytest.raises(DataError, match=r"short\.csv: missing the columns of 'zone1_temp_degc'"):
        read_history_csv(path, catalog)


def test_bad_timestamp_and_value_name_the_line(catalog, tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("timestamp," + ",".join(catalog.names) + "\nyesterday," + ",".join(["1"] * 49) + "\n")
    with pytest.raises(
        DataError, match=r"bad\.csv:2: time 'yesterday' in column 'timestamp' does not parse as iso8601"
    ):
        read_history_csv(path, catalog)
    path.write_text("timestamp," + ",".join(catalog.names) + "\n2026-01-01T00:00:00Z," + ",".join(["x"] * 49) + "\n")
    with pytest.raises(DataError, match=r"bad\.csv: no number at all in the columns of 'zone1_temp_degc'"):
        read_history_csv(path, catalog)


def test_historian_bad_value_markers_become_bad_values_and_leave_only_their_rows_out(catalog, tmp_path):
    from boiler_ctrl.core.features import usable_mask

    history = simulate_history(catalog, 0.5, seed=4)
    path = write_history_csv(tmp_path / "h.csv", history)
    lines = path.read_text().splitlines()
    o2 = catalog.names.index("o2_left_pct")
    marked = {5: "Bad", 6: "I/O Timeout", 7: "", 8: "No Data"}
    for row, marker in marked.items():
        cells = lines[row + 1].split(",")
        cells[1 + o2] = marker
        lines[row + 1] = ",".join(cells)
    lines[20] = ",".join(lines[20].split(",")[:10])  # a line cut short, as an export being written
    path.write_text("\n".join(lines) + "\n")
    back = read_history_csv(path, catalog)
    assert np.isnan(back.values[list(marked), o2]).all()
    assert np.isnan(back.values[19, 9:]).all() and np.isfinite(back.values[19, :9]).all()
    bad_rows = {*marked, 19}
    usable = usable_mask(back.values, catalog)
    np.testing.assert_array_equal(~usable[sorted(bad_rows)], True)
    good = [i for i in range(len(history)) if i not in bad_rows]
    np.testing.assert_array_equal(back.values[good], history.values[good])


def test_iso_round_trip():
    for stamp in (0, 1_767_225_600_000_000_000, 1_767_225_600_123_456_000):
        assert ns_from_iso(iso_from_ns(stamp)) == stamp
    assert ns_from_iso("2026-01-01T01:00:00+01:00") == 1_767_225_600_000_000_000


# --- bounded memory (issue #24, item 2): only the catalog's numbers are kept; limits refuse first


class _MadeAsRead:
    """A text stream whose lines are made as they are read (nothing of a huge line exists before
    the reader asks for it), counting the characters it served."""

    def __init__(self, lines: Iterator[str]) -> None:
        self.lines, self.pending, self.served = lines, "", 0

    def readline(self, size: int = -1) -> str:
        while "\n" not in self.pending and (size < 0 or len(self.pending) < size):
            more = next(self.lines, "")
            if not more:
                break
            self.pending += more
        end = self.pending.find("\n") + 1 or len(self.pending)
        if size >= 0:
            end = min(end, size)
        line, self.pending = self.pending[:end], self.pending[end:]
        self.served += len(line)
        return line


def _huge_line(cell: str, fields: int) -> Iterator[str]:
    for _ in range(fields // 1000):
        yield (cell + ",") * 1000
    yield "\n"


def test_a_line_longer_than_the_limit_is_refused_before_it_is_held(catalog):
    header = "timestamp," + ",".join(catalog.names) + "\n"
    first = "2026-01-01T00:00:00Z," + ",".join(["1.5"] * len(catalog.names)) + "\n"
    stream = _MadeAsRead(iter([header, first, *_huge_line("2.5", 25_000_000)]))
    limit = 10_000
    with pytest.raises(DataError, match=r"huge\.csv:3: a line longer than 10000 characters.*--max-line-chars"):
        read_history_stream(stream, "huge.csv", catalog, CsvFormat(max_line_chars=limit))
    assert stream.served <= len(header) + len(first) + limit + 2 + 4000  # the huge line was never read whole


def test_a_header_longer_than_the_limit_is_refused(catalog):
    stream = _MadeAsRead(iter(["timestamp,", *_huge_line("tag", 10_000_000)]))
    with pytest.raises(DataError, match=r"wide\.csv:1: a line longer than 5000 characters"):
        read_history_stream(stream, "wide.csv", catalog, CsvFormat(max_line_chars=5000))
    assert stream.served < 20_000


def test_a_row_with_far_more_fields_than_the_header_is_refused(catalog, tmp_path):
    path = tmp_path / "wide.csv"
    row = "2026-01-01T00:07:12Z," + ",".join(["1"] * len(catalog.names))
    path.write_text(
        "timestamp," + ",".join(catalog.names) + "\n" + row + "\n" + row.replace(":07:", ":14:") + ",9" * 20_000 + "\n"
    )
    with pytest.raises(DataError, match=rf"wide\.csv:3: 20050 fields, but the header has {len(catalog.names) + 1}"):
        read_history_csv(path, catalog)
    # an empty cell after the last column (a trailing delimiter) is no extra field
    path.write_text("timestamp," + ",".join(catalog.names) + "\n" + row + ",\n")
    assert len(read_history_csv(path, catalog)) == 1


def test_the_reader_keeps_only_the_catalogs_numbers(catalog):
    """Tracing every allocation (Python objects and numpy's) while reading 20 000 rows that carry a
    500-character note beside the catalog's 49 numbers: the peak stays below 3x the numbers the history
    holds, the notes and the text of the rows are never kept."""
    rows = 20_000
    history = simulate_history(catalog, 1, seed=4)
    cells = [",".join(repr(float(v)) for v in history.values[i]) for i in range(len(history))]
    note = "x" * 500

    def lines() -> Iterator[str]:
        yield "timestamp,note," + ",".join(catalog.names) + "\n"
        for i in range(rows):
            yield f"{iso_from_ns(1_767_225_600 * 10**9 + i * 432 * 10**9)},{note},{cells[i % len(cells)]}\n"

    tracemalloc.start()
    try:
        back = read_history_stream(_MadeAsRead(lines()), "notes.csv", catalog, DEFAULT_FORMAT, block_rows=4096)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    numbers = back.values.nbytes + back.stamps_ns.nbytes
    assert back.values.shape == (rows, len(catalog.names)) and back.values.dtype == np.float64
    assert peak < 3 * numbers, (peak, numbers)


def test_rows_spread_over_blocks_sort_and_keep_the_first_of_a_stamp(catalog, tmp_path):
    history = simulate_history(catalog, 1, seed=4)
    n = len(history)
    order = np.random.default_rng(3).permutation(n)
    repeats = order[:30]
    path = tmp_path / "shuffled.csv"
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["timestamp", *catalog.names])
        for i in order:
            writer.writerow([iso_from_ns(int(history.stamps_ns[i])), *history.values[i].tolist()])
        for i in repeats:  # a repeat later in the file, with other numbers: the first row is kept
            writer.writerow([iso_from_ns(int(history.stamps_ns[i])), *(history.values[i] + 1).tolist()])
    back = read_history_csv(path, catalog, block_rows=7)
    np.testing.assert_array_equal(back.stamps_ns, history.stamps_ns)
    np.testing.assert_array_equal(back.values, history.values)
    assert back.provenance is not None
    assert back.provenance.read == n + 30 and back.provenance.dropped == {DUPLICATE_STAMP: 30}


def test_since_until_and_max_rows_choose_a_window_and_count_what_they_leave(catalog, tmp_path):
    history = simulate_history(catalog, 1, seed=4)  # 200 rows from 2026-01-01T00:00Z, every 432 s
    n = len(history)
    path = tmp_path / "h.csv"
    lines = write_history_csv(path, history).read_text().splitlines()
    lines += lines[1:11]  # the first 10 rows again
    shuffled = [lines[0], *np.random.default_rng(1).permutation(lines[1:]).tolist()]
    path.write_text("\n".join(shuffled) + "\n")
    since, until = int(history.stamps_ns[5]), int(history.stamps_ns[150])
    window = read_history_csv(path, catalog, CsvFormat(since_ns=since, until_ns=until), block_rows=16)
    np.testing.assert_array_equal(window.stamps_ns, history.stamps_ns[5:150])  # until: not included
    assert window.provenance is not None and window.provenance.read == n + 10
    assert window.provenance.dropped == {OUTSIDE_WINDOW: 5 + 5 + (n - 150), DUPLICATE_STAMP: 5}
    latest = read_history_csv(path, catalog, CsvFormat(since_ns=since, max_rows=40), block_rows=16)
    np.testing.assert_array_equal(latest.stamps_ns, history.stamps_ns[n - 40 :])
    np.testing.assert_array_equal(latest.values, history.values[n - 40 :])
    assert latest.provenance is not None and latest.provenance.read == n + 10
    assert latest.provenance.dropped == {OUTSIDE_WINDOW: 10, BEYOND_MAX_ROWS: n - 5 - 40 + 5}
    with pytest.raises(DataError, match=r"h\.csv: no rows from 2027-01-01T00:00:00Z.*2026-01-01T00:00:00Z to "):
        read_history_csv(path, catalog, CsvFormat(since_ns=ns_from_iso("2027-01-01T00:00:00Z")))
