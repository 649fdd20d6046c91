"""Local times as historians write them (issue #25, item 4): an export in America/New_York wall time
across the spring-forward gap and the fall-back fold. A local time that does not exist, or that
occurs twice, is refused with its lines named unless ``ambiguous`` says how to read it; a time
written with an offset is never ambiguous."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta
from pathlib import Path
from zoneinfo import ZoneInfo

import numpy as np
import pytest

from boiler_ctrl.core.errors import DataError
from boiler_ctrl.core.history import DUPLICATE_STAMP, NS_PER_S
from boiler_ctrl.io.historian_csv import Ambiguous, CsvFormat, read_history_csv

ZONE = "America/New_York"
NEW_YORK = ZoneInfo(ZONE)
STEP = timedelta(minutes=10)


def _write(path: Path, catalog, walls: list[str]) -> Path:  # type: ignore[no-untyped-def]
    """One row per wall time; every cell of row i holds i (so a test can tell which row was kept)."""
    lines = ["timestamp," + ",".join(catalog.names)]
    lines += [f"{wall}," + ",".join([str(i)] * len(catalog.names)) for i, wall in enumerate(walls)]
    path.write_text("\n".join(lines) + "\n")
    return path


def _ns(moment: datetime) -> int:
    return round(moment.timestamp()) * NS_PER_S


def _spring_walls() -> list[str]:
    """2026-03-08 00:00 to 03:50 every 10 minutes of wall clock, as a historian whose clock was not
    moved forward writes it: 02:00 to 02:50 do not exist in New York that night."""
    start = datetime(2026, 3, 8, 0, 0)
    return [(start + k * STEP).isoformat() for k in range(24)]


def _fall_instants() -> list[datetime]:
    """2026-11-01 04:00Z to 07:50Z every 10 minutes: New York's 01:00 to 01:50 twice (EDT, then EST)."""
    start = datetime(2026, 11, 1, 4, 0, tzinfo=UTC)
    return [start + k * STEP for k in range(24)]


def _fall_walls() -> list[str]:
    return [moment.astimezone(NEW_YORK).replace(tzinfo=None).isoformat() for moment in _fall_instants()]


def test_the_spring_forward_gap_is_refused_with_its_lines_named(catalog, tmp_path):
    path = _write(tmp_path / "spring.csv", catalog, _spring_walls())
    with pytest.raises(DataError) as info:
        read_history_csv(path, catalog, CsvFormat(timezone=ZONE))
    message = str(info.value)
    assert "spring.csv" in message and ZONE in message and "do not exist" in message
    assert "6 rows" in message
    for line in range(14, 20):  # data rows 12..17 (02:00..02:50) are lines 14..19
        assert f"line {line}" in message
    assert "'2026-03-08T02:00:00'" in message and "--ambiguous" in message


def test_the_fall_back_fold_is_refused_with_its_lines_named(catalog, tmp_path):
    path = _write(tmp_path / "fall.csv", catalog, _fall_walls())
    with pytest.raises(DataError) as info:
        read_history_csv(path, catalog, CsvFormat(timezone=ZONE))
    message = str(info.value)
    assert "fall.csv" in message and ZONE in message and "twice" in message
    assert "12 rows" in message  # 01:00..01:50 in daylight time, then again in standard time
    assert "line 8" in message and "'2026-11-01T01:00:00'" in message and "--ambiguous" in message


def test_earlier_and_later_in_the_gap_move_the_wall_time_by_the_gap(catalog, tmp_path):
    path = _write(tmp_path / "spring.csv", catalog, _spring_walls())
    gap_row = 13  # 02:10, which does not exist
    for choice, wall in (
        (Ambiguous.EARLIER, datetime(2026, 3, 8, 1, 10)),
        (Ambiguous.LATER, datetime(2026, 3, 8, 3, 10)),
    ):
        history = read_history_csv(path, catalog, CsvFormat(timezone=ZONE, ambiguous=choice))
        expected = _ns(wall.replace(tzinfo=NEW_YORK))  # 01:10 EST or 03:10 EDT: both exist once
        row = int(np.searchsorted(history.stamps_ns, expected))
        assert history.stamps_ns[row] == expected
        # the wall times moved onto rows the export has already: the first in the file is kept
        assert history.values[row, 0] == min(gap_row, 7 if choice is Ambiguous.EARLIER else 19)
        assert history.provenance is not None
        assert history.provenance.dropped == {DUPLICATE_STAMP: 6}
        assert history.provenance.read == 24


def test_earlier_and_later_in_the_fold_take_one_occurrence(catalog, tmp_path):
    path = _write(tmp_path / "fall.csv", catalog, _fall_walls())
    instants = [_ns(m) for m in _fall_instants()]
    earlier = read_history_csv(path, catalog, CsvFormat(timezone=ZONE, ambiguous=Ambiguous.EARLIER))
    later = read_history_csv(path, catalog, CsvFormat(timezone=ZONE, ambiguous=Ambiguous.LATER))
    # both passes of 01:00..01:50 land on one occurrence: the first pass's rows are kept
    np.testing.assert_array_equal(earlier.stamps_ns, instants[:12] + instants[18:])
    np.testing.assert_array_equal(later.stamps_ns, instants[:6] + instants[12:])
    np.testing.assert_array_equal(later.values[6:12, 0], np.arange(6, 12))
    for history in (earlier, later):
        assert history.provenance is not None and history.provenance.dropped == {DUPLICATE_STAMP: 6}


def test_infer_reads_a_fold_written_twice_in_order(catalog, tmp_path):
    path = _write(tmp_path / "fall.csv", catalog, _fall_walls())
    history = read_history_csv(path, catalog, CsvFormat(timezone=ZONE, ambiguous=Ambiguous.INFER))
    np.testing.assert_array_equal(history.stamps_ns, [_ns(m) for m in _fall_instants()])
    np.testing.assert_array_equal(history.values[:, 0], np.arange(24))
    assert history.provenance is not None and history.provenance.dropped == {}


def test_infer_refuses_what_the_order_cannot_tell(catalog, tmp_path):
    walls = _fall_walls()
    fmt = CsvFormat(timezone=ZONE, ambiguous=Ambiguous.INFER)
    # sorted by the local time's text: each time of the fold twice in a row, a repeated row or the
    # second pass, which the order cannot tell apart
    by_text = _write(tmp_path / "by_text.csv", catalog, sorted(walls))
    with pytest.raises(DataError, match=r"by_text\.csv: .*line 9 '2026-11-01T01:00:00'.*repeat"):
        read_history_csv(by_text, catalog, fmt)
    # the fold's rows appended after the rest: out of time order
    appended = _write(tmp_path / "appended.csv", catalog, walls[:6] + walls[18:] + walls[6:18])
    with pytest.raises(DataError, match=r"appended\.csv: .*line 14 '2026-11-01T01:00:00'.*time order"):
        read_history_csv(appended, catalog, fmt)
    starts = _write(tmp_path / "starts_in_fold.csv", catalog, walls[14:])  # nothing before it to go by
    with pytest.raises(DataError, match=r"starts_in_fold\.csv: .*line 2 '2026-11-01T01:20:00'"):
        read_history_csv(starts, catalog, fmt)
    gap = _write(tmp_path / "spring.csv", catalog, _spring_walls())  # a gap has no order to go by
    with pytest.raises(DataError, match=r"spring\.csv: 6 rows .* do not exist"):
        read_history_csv(gap, catalog, fmt)


@pytest.mark.parametrize("time_format", ["iso8601", "%Y-%m-%d %H:%M:%S%z"])
def test_times_written_with_an_offset_are_never_ambiguous(catalog, tmp_path, time_format):
    instants = _fall_instants()
    if time_format == "iso8601":
        walls = [m.astimezone(NEW_YORK).isoformat() for m in instants]
    else:
        walls = [m.astimezone(NEW_YORK).strftime(time_format) for m in instants]
    path = _write(tmp_path / "offsets.csv", catalog, walls)
    history = read_history_csv(path, catalog, CsvFormat(timezone=ZONE, time_format=time_format))
    np.testing.assert_array_equal(history.stamps_ns, [_ns(m) for m in instants])


def test_a_strftime_export_in_local_time_is_checked_too(catalog, tmp_path):
    walls = [datetime.fromisoformat(w).strftime("%m/%d/%Y %H:%M") for w in _fall_walls()]
    path = _write(tmp_path / "fall.csv", catalog, walls)
    fmt = CsvFormat(timezone=ZONE, time_format="%m/%d/%Y %H:%M")
    with pytest.raises(DataError, match=r"fall\.csv: 12 rows .* twice .*line 8 '11/01/2026 01:00'"):
        read_history_csv(path, catalog, fmt)
    history = read_history_csv(
        path, catalog, CsvFormat(timezone=ZONE, time_format="%m/%d/%Y %H:%M", ambiguous=Ambiguous.INFER)
    )
    np.testing.assert_array_equal(history.stamps_ns, [_ns(m) for m in _fall_instants()])
