"""Audit: a clean recording verifies, a cut one keeps every complete message, a lost message is named (the kinds of tampering: test_tamper.py)."""

from __future__ import annotations

import shutil
import struct
from pathlib import Path

import numpy as np

from boiler_ctrl.audit import EXIT_FAILED, EXIT_GAPS, EXIT_VERIFIED, audit_run, write_html
from boiler_ctrl.core import topics
from boiler_ctrl.io.mcap_scan import scan_mcap
from boiler_ctrl.io.msgtypes import typestore
from test.audit.rewriting import add, drop, edit, forge_command, rewrite, set_item, split, unkeyed, values


def test_a_clean_recording_verifies(genuine, tmp_path):
    report = audit_run(genuine)
    assert report.verdict == "VERIFIED", report.failures[:3]
    assert report.exit_code == EXIT_VERIFIED
    assert report.ticks == 120 and report.commands >= 110
    assert report.status_counts["COMMANDED"] == report.commands
    assert report.links.startswith("signed by key") and "not checked" not in report.links, report.links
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


def _begin_at_frame(first: int):  # type: ignore[no-untyped-def]
    """A recorder that could not write until the source's frame ``first``: every message before
    that frame is lost but the state it keeps and writes when it resumes (mode, run info)."""
    kept = (topics.MODE, topics.RUN_INFO)

    def transform(messages):  # type: ignore[no-untyped-def]
        frames = [i for i, m in enumerate(messages) if topics.relative(m.topic) == topics.PLANT_FRAME]
        start = frames[first]
        return [m for i, m in enumerate(messages) if i >= start or topics.relative(m.topic) in kept]

    return transform


def test_a_recording_that_begins_after_the_first_frames_is_a_gap_and_still_checks_commands(genuine, tmp_path):
    """The predictor saw frames the recording lacks (its compensator cannot be followed exactly):
    a gap naming where the recording begins, not a re-decision that differs. Found under --processes
    on a disk full from the start (test_recording_failure)."""
    late = _begin_at_frame(10)
    report = audit_run(rewrite(genuine, tmp_path / "run", late))
    assert report.verdict == "VERIFIED_WITH_GAPS", report.failures[:3]
    assert any("begins with frame 10 of its source" in g for g in report.gaps), report.gaps
    report = audit_run(rewrite(genuine, tmp_path / "forged", lambda m: forge_command(20)(late(m))))
    assert report.verdict == "FAILED", report.gaps[:3]


def test_after_a_late_beginning_the_compensation_is_checked_again_once_the_windows_refilled(genuine, tmp_path):
    """A forger who makes the recording seem to begin late (a frame number changed) gets the model
    part only checked for as long as the replay's windows hold unseen frames, not for the rest of
    the recording: a compensation forged later (offset and compensation moved together, the model
    part kept) is named. Found by an attack on the change above."""
    late = _begin_at_frame(10)

    def shift(msg):  # type: ignore[no-untyped-def]
        values(add(0, 5.0), "offset")(msg)
        values(add(0, 5.0), "compensation")(msg)

    nth = 100 - 10  # the prediction of tick 100 among those kept
    forged = unkeyed(lambda m: edit(topics.PREDICTION, nth, shift)(late(m)))  # links signed: found sooner
    report = audit_run(rewrite(genuine, tmp_path / "forged", forged))
    assert any("recorded offset" in f or "recorded compensation" in f for f in report.failures), report.failures[:5]


def test_a_solution_lost_beside_a_restart_is_a_gap_and_anywhere_else_a_failure(genuine, tmp_path):
    """The recorder restarted at frame 60 (DDS matching anew may lose the first tick's messages):
    a solution lost there is a gap; the same loss 40 ticks later fails, however the run restarted
    elsewhere (a forger's deleted solution must not hide behind a restart)."""
    beside = audit_run(split(genuine, tmp_path / "beside", 60, drop(topics.SOLUTION, lambda n: n == 60)))
    assert beside.verdict == "VERIFIED_WITH_GAPS", beside.failures[:3]
    assert any("its solution is not in the recording" in g for g in beside.gaps), beside.gaps
    far = audit_run(split(genuine, tmp_path / "far", 60, drop(topics.SOLUTION, lambda n: n == 100)))
    assert far.verdict == "FAILED"
    assert any("its solution is not in the recording" in f for f in far.failures), far.failures
    # the first tick is every node's start (its messages may race the recorder's matching); the
    # ticks after it are not: a forger deletes no first commands
    first = audit_run(rewrite(genuine, tmp_path / "first", drop(topics.SOLUTION, lambda n: n == 0)))
    assert not [f for f in first.failures if "solution" in f], first.failures[:3]
    second = audit_run(rewrite(genuine, tmp_path / "second", drop(topics.SOLUTION, lambda n: n == 2)))
    assert any("has no solution" in f for f in second.failures), second.failures[:3]
    # a file closed properly loses nothing: a continuation after it explains no loss
    clean = audit_run(split(genuine, tmp_path / "clean", 60, drop(topics.SOLUTION, lambda n: n == 60), cut=False))
    assert any("its solution is not in the recording" in f for f in clean.failures), clean.failures


def test_after_a_late_beginning_every_part_is_exact_again_once_its_window_refilled(model_file, tmp_path):
    """1.2 plant days (240 ticks), the recording begun at the source's frame 10: the replay
    derives compensation, margins and rolling windows exactly again as its windows refill (the
    longest, the 200-tick NOx permit window), and a genuine recording then verifies with that
    span named; margins forged after it are named too."""
    from boiler_ctrl.nodes.launcher import RunOptions, run_in_process

    run = tmp_path / "genuine"
    run_in_process(RunOptions(source="sim", models=model_file, days=1.2, seed=9, record=run, mode="ON"))
    late = _begin_at_frame(10)
    report = audit_run(rewrite(run, tmp_path / "late", late))
    assert report.verdict == "VERIFIED_WITH_GAPS", report.failures[:3]
    span = [g for g in report.gaps if "re-derived in part" in g]
    assert len(span) == 1 and "rolling windows from" in span[0] and "never" not in span[0], span
    opened = edit(topics.PREDICTION, 220, values(add(0, 1000.0), "margin_low"))  # tick 230: after the refill
    report = audit_run(rewrite(run, tmp_path / "forged", unkeyed(lambda m: opened(late(m)))))
    assert any("recorded floor margin" in f or "recorded ceiling margin" in f for f in report.failures), (
        report.failures[:3]
    )


def _stamps(run: Path, topic: str) -> list[tuple[int, int]]:
    store = typestore()
    scan = scan_mcap(next(run.glob("*.mcap")))
    stamps = []
    for m in scan.messages:
        if topics.relative(m.topic) == topic:
            msg = store.deserialize_cdr(m.data, m.schema)
            stamps.append((msg.source_stamp.sec, msg.source_stamp.nanosec))
    return stamps


# --- a crash is a gap wherever it happens (issue #23, row 4) ------------------------------------


def test_a_cut_in_the_summary_section_is_a_gap_with_every_message(genuine, tmp_path):
    """A crash while the recorder closed the file: the data section is whole, the summary after it
    stops halfway."""
    source = next(genuine.glob("*.mcap"))
    data_end = scan_mcap(source).end_offset
    size = source.stat().st_size
    run = tmp_path / "run"
    run.mkdir()
    (run / "run.mcap").write_bytes(source.read_bytes()[: (data_end + size) // 2])
    report = audit_run(run)
    assert report.exit_code == EXIT_GAPS, report.failures[:3]
    assert any("summary section" in g for g in report.gaps), report.gaps
    assert report.ticks == 120


def test_an_empty_continuation_file_is_a_gap(genuine, tmp_path):
    """A recorder restarted under --processes that died before it wrote anything."""
    run = tmp_path / "run"
    run.mkdir()
    data = next(genuine.glob("*.mcap")).read_bytes()
    (run / "run.mcap").write_bytes(data[: int(len(data) * 0.6)])  # the crash that restarted it
    (run / "run_1.mcap").write_bytes(b"")
    report = audit_run(run)
    assert report.exit_code == EXIT_GAPS, report.failures[:3]
    assert any("run_1.mcap is empty" in g for g in report.gaps), report.gaps
    assert any("recorder restarted" in r for r in report.restarts)


# --- any size in bounded memory (issue #23, row 5) ----------------------------------------------

RSS_LIMIT_BYTES = 300 * 2**20


def test_a_huge_file_behind_a_valid_magic_is_refused_in_bounded_memory(genuine, tmp_path):
    """1.5 GB behind a valid header: a record that claims it all (a sparse file: no disk used).
    The audit refuses it as damage without reading it into memory (peak RSS of its own process)."""
    import os
    import subprocess
    import sys

    from mcap.writer import Writer

    run = tmp_path / "huge"
    run.mkdir()
    path = run / "huge.mcap"
    with path.open("wb") as stream:
        writer = Writer(stream)
        writer.start(profile="ros2", library="forger")
    size = int(1.5 * 2**30)
    with path.open("r+b") as stream:
        stream.seek(0, os.SEEK_END)
        stream.write(struct.pack("<BQ", 0x09, size))  # an attachment record of 1.5 GB
        stream.truncate(size + stream.tell())
    # Linux counts a child's peak RSS from before its exec, when it is still a copy of its parent: a
    # test worker of 330 MB made the audit look that large. So the audit is a grandchild, started
    # by a small Python that reports its child's peak.
    starter = (
        "import resource, subprocess, sys; code = subprocess.call(sys.argv[1:]); "
        "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss); sys.exit(code)"
    )
    audit = [sys.executable, "-m", "boiler_ctrl.commands.cli", "audit", str(run)]
    proc = subprocess.run([sys.executable, "-c", starter, *audit], stdout=subprocess.PIPE, text=True, check=False)
    assert proc.returncode == EXIT_FAILED
    peak_kb = int(proc.stdout.split()[-1])
    assert peak_kb * 1024 < RSS_LIMIT_BYTES, f"peak RSS {peak_kb / 1024:.0f} MB"


# --- rosbag2 conventions (issue #23, row 8) -----------------------------------------------------


def test_metadata_offers_each_topics_qos_as_rosbag2_writes_it(genuine):
    """``ros2 bag play`` offers what metadata.yaml says: the mode and the run's identity are
    transient local (a late joiner gets the last one), the tick topics volatile."""
    import yaml
    from rosbags.highlevel import AnyReader
    from rosbags.interfaces import QosDurability

    info = yaml.safe_load((genuine / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    profiles = {
        topics.relative(t["topic_metadata"]["name"]): t["topic_metadata"]["offered_qos_profiles"]
        for t in info["topics_with_message_count"]
    }
    assert all(len(p) == 1 for p in profiles.values()), profiles
    assert profiles[topics.MODE][0]["durability"] == "transient_local"
    assert profiles[topics.RUN_INFO][0]["depth"] == 1
    assert profiles[topics.PLANT_FRAME][0]["durability"] == "volatile"
    assert {p[0]["reliability"] for p in profiles.values()} == {"reliable"}
    with AnyReader([genuine]) as reader:  # rosbags reads them as rosbag2 would
        durability = {topics.relative(c.topic): c.ext.offered_qos_profiles[0].durability for c in reader.connections}
    assert durability[topics.MODE] is QosDurability.TRANSIENT_LOCAL
    assert durability[topics.SETPOINT] is QosDurability.VOLATILE


def test_a_test_move_on_a_tick_in_mode_on_fails(genuine, model_file, tmp_path):  # type: ignore[no-untyped-def]
    """The replay re-solves a tick with a recorded test move as mode IDENTIFY does: in a run in
    mode ON even the design's own first draw is a command passed off as a test move."""
    from boiler_ctrl.core.identification import IdentificationSolver
    from boiler_ctrl.core.setup import load_setup

    setup = load_setup(model_file)
    identification = IdentificationSolver(setup.catalog, setup.config, setup.gain, setup.validity)
    draw = identification.fresh_sequence().next_move(setup.config.move_limits)

    def with_draw(msg) -> None:  # type: ignore[no-untyped-def]
        msg.test_move = draw

    forged = rewrite(genuine, tmp_path / "run", unkeyed(edit(topics.SOLUTION, 40, with_draw)))
    report = audit_run(forged)
    assert report.exit_code == EXIT_FAILED
    assert any("a test move on a tick in mode ON" in f for f in report.failures), report.failures[:5]
