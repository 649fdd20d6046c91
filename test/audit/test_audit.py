"""Audit: a clean recording verifies, a cut one keeps every complete message, a lost message is named (the kinds of tampering: test_tamper.py)."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from boiler_ctrl.audit import EXIT_FAILED, EXIT_GAPS, EXIT_VERIFIED, audit_run, write_html
from boiler_ctrl.core import topics
from boiler_ctrl.io.mcap_scan import scan_mcap
from boiler_ctrl.io.msgtypes import typestore
from test.audit.rewriting import drop, edit, rewrite, set_item, values


def test_a_clean_recording_verifies(genuine, tmp_path):
    report = audit_run(genuine)
    assert report.verdict == "VERIFIED", report.failures[:3]
    assert report.exit_code == EXIT_VERIFIED
    assert report.ticks == 120 and report.commands >= 110
    assert report.status_counts["COMMANDED"] == report.commands
    write_html(report, tmp_path / "audit.html")
    text = (tmp_path / "audit.html").read_text()
    assert "VERIFIED" in text and text.count("data:image/png;base64") == 3


def test_no_metadata_yaml_is_handled(genuine, tmp_path):
    copy = tmp_path / "run"
    shutil.copytree(genuine, copy)
    (copy / "metadata.yaml").unlink()
    report = audit_run(copy)
    assert report.exit_code == EXIT_GAPS
    assert not report.failures
    assert any("no metadata.yaml" in g for g in report.gaps)


def _record_ends(data: bytes, messages: list) -> list[int]:  # type: ignore[type-arg]
    """Where each message's record ends in the (uncompressed) file: its data is the record's tail."""
    ends, at = [], 0
    for m in messages:
        at = data.index(m.data, at) + len(m.data)
        ends.append(at)
    return ends


def test_cut_recordings_never_crash_and_keep_every_complete_message(genuine, tmp_path):
    source = next(genuine.glob("*.mcap"))
    full = scan_mcap(source)
    data = source.read_bytes()
    ends = _record_ends(data, full.messages)
    offsets = sorted({int(x) for x in np.linspace(9, len(data) - 1, 25)} | set(ends[100:103]))  # mid-chunk too
    for cut in offsets:
        run = tmp_path / f"cut{cut}"
        run.mkdir()
        (run / "run.mcap").write_bytes(data[:cut])
        scanned = scan_mcap(run / "run.mcap")
        expected = [m.data for m, end in zip(full.messages, ends, strict=True) if end <= cut]
        assert [m.data for m in scanned.messages] == expected  # every complete message before the cut
        report = audit_run(run)  # must not raise
        assert report.exit_code in (EXIT_GAPS, EXIT_FAILED)  # no metadata.yaml, or cut off
        if cut < full.end_offset:
            assert not scanned.complete and "cut off" in scanned.ending


def test_a_prediction_missing_without_a_restart_fails_naming_the_tick_and_its_command_is_still_checked(
    genuine, tmp_path
):
    """Where no node restarted, nothing explains a lost message: a failure (with a restart, a gap)."""
    nth = 60  # a prediction in mid-run, and the command answering the same frame
    stamp = _stamps(genuine, topics.PREDICTION)[nth]
    command = _stamps(genuine, topics.SETPOINT).index(stamp)
    missing = drop(topics.PREDICTION, lambda n: n == nth)
    report = audit_run(rewrite(genuine, tmp_path / "run", missing))
    assert report.exit_code == EXIT_FAILED
    assert [f for f in report.failures if "has no prediction" in f] and len(report.failures) == 1, report.failures
    assert any("whose prediction is not in the recording" in g for g in report.gaps), report.gaps
    beyond = edit(topics.SETPOINT, command, values(set_item(0, 1e6)))
    report = audit_run(rewrite(genuine, tmp_path / "run2", lambda m: beyond(missing(m))))
    assert any("outside" in f for f in report.failures), report.failures


def _stamps(run: Path, topic: str) -> list[tuple[int, int]]:
    store = typestore()
    scan = scan_mcap(next(run.glob("*.mcap")))
    stamps = []
    for m in scan.messages:
        if topics.relative(m.topic) == topic:
            msg = store.deserialize_cdr(m.data, m.schema)
            stamps.append((msg.source_stamp.sec, msg.source_stamp.nanosec))
    return stamps
