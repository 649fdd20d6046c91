from __future__ import annotations

import csv

import numpy as np
import pytest

from boiler_ctrl.core.errors import DataError
from boiler_ctrl.core.history import iso_from_ns, ns_from_iso
from boiler_ctrl.io.historian_csv import read_history_csv, write_history_csv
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
