"""Audit: a clean recording verifies; each kind of tampering is caught and named; cut-off files."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from boiler_ctrl.audit import EXIT_FAILED, EXIT_GAPS, EXIT_VERIFIED, audit_run, write_html
from boiler_ctrl.core import topics
from boiler_ctrl.io.mcap_scan import scan_mcap
from boiler_ctrl.io.msgtypes import typestore
from boiler_ctrl.io.recording import ATTACHMENT_MODEL, Recorder


@pytest.fixture(scope="module")
def recording(model_file, tmp_path_factory) -> Path:  # type: ignore[no-untyped-def]
    from boiler_ctrl.nodes.launcher import RunOptions, run_in_process

    run_dir = tmp_path_factory.mktemp("rec") / "run"
    run_in_process(RunOptions(source="sim", models=model_file, days=0.6, seed=9, record=run_dir, mode="ON"))
    return run_dir


def _rewrite(
    src: Path,
    dst: Path,
    mutate_message: Callable[[str, Any, int], bool] | None = None,
    mutate_attachments: Callable[[dict[str, bytes]], None] | None = None,
    drop: Callable[[str, int], bool] | None = None,
) -> Path:
    """Copy a recording message by message, letting the caller alter one or leave some out;
    returns the new run dir."""
    scan = scan_mcap(next(src.glob("*.mcap")))
    attachments = dict(scan.attachments)
    if mutate_attachments:
        mutate_attachments(attachments)
    store = typestore()
    done = False
    with Recorder(dst, attachments) as recorder:
        for i, m in enumerate(scan.messages):
            if drop and drop(m.topic, i):
                continue
            data = m.data
            if mutate_message and not done:
                msg = store.deserialize_cdr(m.data, m.schema)
                if mutate_message(m.topic, msg, i):
                    data = store.serialize_cdr(msg, m.schema)
                    done = True
            recorder.write(m.topic, m.schema, m.log_time_ns, data)
    assert mutate_message is None or done, "nothing was altered"
    return dst


def test_a_clean_recording_verifies(recording, tmp_path):
    report = audit_run(recording)
    assert report.verdict == "VERIFIED", report.failures[:3]
    assert report.exit_code == EXIT_VERIFIED
    assert report.ticks == 120 and report.commands >= 110
    assert report.status_counts["published"] == report.commands
    write_html(report, tmp_path / "audit.html")
    text = (tmp_path / "audit.html").read_text()
    assert "VERIFIED" in text and text.count("data:image/png;base64") == 3


def test_a_changed_setpoint_is_caught(recording, tmp_path):
    def bump(topic: str, msg: Any, i: int) -> bool:
        if topic == topics.SETPOINT and i > 300:
            msg.values = msg.values.copy()
            msg.values[3] += 0.2
            return True
        return False

    report = audit_run(_rewrite(recording, tmp_path / "run", bump))
    assert report.exit_code == EXIT_FAILED
    assert any("differs from the solution it answers" in f for f in report.failures)


def test_a_command_outside_bounds_is_caught(recording, tmp_path):
    def beyond(topic: str, msg: Any, i: int) -> bool:
        if topic == topics.SETPOINT and i > 300:
            msg.values = msg.values.copy()
            msg.values[0] = 99.0
            return True
        return False

    report = audit_run(_rewrite(recording, tmp_path / "run", beyond))
    assert any("coal_feed_01_tph = 99 outside bounds" in f for f in report.failures), report.failures[:3]


def test_a_changed_model_is_caught(recording, tmp_path):
    def alter(attachments: dict[str, bytes]) -> None:
        document = json.loads(attachments[ATTACHMENT_MODEL])
        document["targets"][0]["intercept"] += 1.0
        attachments[ATTACHMENT_MODEL] = json.dumps(document).encode()

    report = audit_run(_rewrite(recording, tmp_path / "run", mutate_attachments=alter))
    assert report.exit_code == EXIT_FAILED
    assert any("content hash mismatch" in f for f in report.failures)


def test_a_model_rehashed_after_tampering_is_caught(recording, tmp_path):
    from boiler_ctrl.core.hashing import sha256_json

    def alter(attachments: dict[str, bytes]) -> None:
        document = json.loads(attachments[ATTACHMENT_MODEL])
        document["targets"][0]["intercept"] += 1.0
        document.pop("sha256")
        document["sha256"] = sha256_json(document)
        attachments[ATTACHMENT_MODEL] = json.dumps(document).encode()

    report = audit_run(_rewrite(recording, tmp_path / "run", mutate_attachments=alter))
    assert any("run_info 0 announces model" in f for f in report.failures)


def test_a_changed_frame_value_is_caught(recording, tmp_path):
    def heat(topic: str, msg: Any, i: int) -> bool:
        if topic == topics.PLANT_FRAME and i > 200:
            msg.values = msg.values.copy()
            msg.values[0] += 25.0
            return True
        return False

    report = audit_run(_rewrite(recording, tmp_path / "run", heat))
    assert report.exit_code == EXIT_FAILED
    assert report.first_difference and "prediction of" in report.first_difference


def test_no_metadata_yaml_is_handled(recording, tmp_path):
    copy = tmp_path / "run"
    shutil.copytree(recording, copy)
    (copy / "metadata.yaml").unlink()
    report = audit_run(copy)
    assert report.exit_code == EXIT_GAPS
    assert not report.failures
    assert any("no metadata.yaml" in g for g in report.gaps)


def test_cut_recordings_never_crash_and_keep_every_complete_message(recording, tmp_path):
    source = next(recording.glob("*.mcap"))
    full = scan_mcap(source)
    data = source.read_bytes()
    offsets = sorted(
        {int(x) for x in np.linspace(9, len(data) - 1, 25)} | {m.end_offset for m in full.messages[100:103]}
    )
    for cut in offsets:
        run = tmp_path / f"cut{cut}"
        run.mkdir()
        (run / "run.mcap").write_bytes(data[:cut])
        scanned = scan_mcap(run / "run.mcap")
        expected = [m.data for m in full.messages if m.end_offset <= cut]
        assert [m.data for m in scanned.messages] == expected  # every complete message before the cut
        report = audit_run(run)  # must not raise
        assert report.exit_code in (EXIT_GAPS, EXIT_FAILED)  # no metadata.yaml, or cut off
        if cut < full.end_offset:
            assert not scanned.complete and "cut off" in scanned.ending


def test_a_prediction_the_recorder_missed_is_a_gap_and_its_command_still_checked(recording, tmp_path):
    scan = scan_mcap(next(recording.glob("*.mcap")))
    predictions = [i for i, m in enumerate(scan.messages) if m.topic == topics.PREDICTION]
    missed = predictions[len(predictions) // 2]
    report = audit_run(_rewrite(recording, tmp_path / "run", drop=lambda topic, i: i == missed))
    assert report.failures == []
    assert report.exit_code == EXIT_GAPS
    assert any("whose prediction is not in the recording" in g for g in report.gaps), report.gaps

    def out_of_bounds(topic: str, msg: Any, i: int) -> bool:
        # the command answering the frame whose prediction is missing: the next setpoint after it
        if topic == topics.SETPOINT and i > missed:
            msg.values = msg.values.copy()
            msg.values[0] = 1e6
            return True
        return False

    report = audit_run(_rewrite(recording, tmp_path / "run2", out_of_bounds, drop=lambda topic, i: i == missed))
    assert report.exit_code == EXIT_FAILED
    assert any("outside" in f for f in report.failures), report.failures
