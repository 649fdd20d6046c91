"""The audit against a hostile reviewer: one genuine recording, then each kind of alteration (edit,
delete, duplicate, reorder, attachment swap, re-hash, truncation, mid-file damage) applied to a
copy, and the verdict each must get. Plus: the genuine recording verifies while the CPUs are busy,
and verifies again when its chunks are zstd-compressed.
"""

from __future__ import annotations

import multiprocessing
import shutil
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest
import yaml
from mcap.writer import CompressionType

from boiler_ctrl.audit import audit_run
from boiler_ctrl.core import topics
from boiler_ctrl.io.mcap_scan import scan_mcap
from boiler_ctrl.io.msgtypes import typestore
from boiler_ctrl.io.recording import ATTACHMENT_MODEL
from test.audit.rewriting import (
    Messages,
    add,
    config,
    drop,
    duplicate,
    edit,
    forge_command,
    model,
    rewrite,
    set_item,
    swap,
    unkeyed,
    unsigned_links,
    values,
    widen_bounds,
    write_mcap,
)


@dataclass(frozen=True)
class Tamper:
    name: str
    messages: Callable[[Messages], Messages] = lambda m: m
    attachments: Callable[[dict[str, bytes]], None] = lambda a: None
    keep_metadata: bool = False
    expected: str = "FAILED"
    says: str = ""  # words one failure (or gap) must hold


TAMPERING = [
    Tamper("a target in a frame", edit(topics.PLANT_FRAME, 40, values(add(0, 25.0))), says="prediction of"),
    Tamper("a controllable in a frame", edit(topics.PLANT_FRAME, 40, values(add(11, 0.4))), says="re-decision"),
    Tamper(
        "a prediction's offset, links unsigned",
        unkeyed(edit(topics.PREDICTION, 40, values(add(0, 1.0), "offset"))),
        says="prediction of",
    ),
    # with the links signed, any of those is found before re-derivation: the signature
    Tamper(
        "a prediction's offset",
        edit(topics.PREDICTION, 40, values(add(0, 1.0), "offset")),
        says="altered after it was recorded",
    ),
    Tamper(
        "a solution's objective",
        edit(topics.SOLUTION, 40, lambda m: setattr(m, "objective", m.objective - 1.0)),
        says="altered after it was recorded",
    ),
    Tamper(
        "the link key taken out of run_info",
        unkeyed(lambda m: m),
        says="the announcement was taken out",
    ),
    Tamper(
        "every link signature and the key taken out (a graph without a key commands nothing)",
        unsigned_links,
        says="a graph that commands signs its links",
    ),
    Tamper(
        "the link key in run_info swapped",
        edit(topics.RUN_INFO, 1, lambda m: setattr(m, "link_public_key", np.full(32, 7, np.uint8))),
        says="a second key for the controller's links",
    ),
    Tamper(
        "a prediction's compensation",
        unkeyed(edit(topics.PREDICTION, 40, values(set_item(2, 3.0), "compensation"))),
        says="compensation",
    ),
    Tamper("a solution's value", edit(topics.SOLUTION, 40, values(add(3, 0.5))), says="solution"),
    Tamper(
        "a solution's objective, links unsigned",
        unkeyed(edit(topics.SOLUTION, 40, lambda m: setattr(m, "objective", m.objective - 1.0))),
        says="objective",
    ),
    Tamper("a command's value", edit(topics.SETPOINT, 40, values(add(3, 0.2))), says="differs from the solution"),
    Tamper("a command outside bounds", edit(topics.SETPOINT, 40, values(set_item(0, 99.0))), says="outside limits"),
    Tamper(
        "a bit of a command's heartbeat",
        edit(topics.SETPOINT, 40, lambda m: setattr(m, "heartbeat", m.heartbeat ^ 4)),
        says="heartbeat",
    ),
    Tamper("a command's mode", edit(topics.SETPOINT, 40, lambda m: setattr(m, "mode", 1)), says="mode"),
    Tamper("a decision's mode", edit(topics.DECISION, 40, lambda m: setattr(m, "mode", 0)), says="decision"),
    Tamper("a decision's reason emptied", edit(topics.DECISION, 1, lambda m: setattr(m, "reason", "")), says="reason"),
    # what the replay cannot re-derive is still checked (issue #23, row 3)
    Tamper(
        "a command's setpoint instance changed",
        edit(topics.SETPOINT, 40, lambda m: setattr(m.header, "frame_id", "setpoint pid 1 started 0")),
        says="frame_id",
    ),
    Tamper(
        "a command's reason text changed",
        edit(topics.SETPOINT, 40, lambda m: setattr(m, "reason", "optimum; approved by the shift lead")),
        says="reason",
    ),
    Tamper(
        "a decision's setpoint instance changed",
        edit(topics.DECISION, 40, lambda m: setattr(m.header, "frame_id", "setpoint pid 1 started 0")),
        says="no restart is recorded",
    ),
    Tamper(
        "a decision in a mode that is none", edit(topics.DECISION, 40, lambda m: setattr(m, "mode", 99)), says="no mode"
    ),
    Tamper(
        "a solution of another optimizer instance between two of the genuine one",
        edit(topics.SOLUTION, 40, lambda m: setattr(m.header, "frame_id", "optimizer pid 1 started 0")),
        says="two writers of solutions at once",
    ),
    Tamper(
        "a decision's reason text changed, its code kept",
        edit(topics.DECISION, 40, lambda m: setattr(m, "reason", m.reason + "; approved by the shift lead")),
        says="decision reason recorded",
    ),
    Tamper(
        "a solution's reason text changed, its code kept",
        unkeyed(edit(topics.SOLUTION, 40, lambda m: setattr(m, "reason", "approved by the shift lead"))),
        says="solution reason recorded",
    ),
    Tamper(
        "a prediction's reason text changed, its code kept",
        unkeyed(edit(topics.PREDICTION, 0, lambda m: setattr(m, "reason", "model checked by hand"))),
        says="prediction reason recorded",
    ),
    Tamper(
        "a prediction's predictor instance changed",
        edit(topics.PREDICTION, 40, lambda m: setattr(m.header, "frame_id", "predictor pid 1 started 0")),
        says="never announced",
    ),
    Tamper("a command forged 0.2 of a move limit away", forge_command(40), says="solution"),
    Tamper("one command deleted", drop(topics.SETPOINT, lambda n: n == 40), says="command"),
    Tamper("every command deleted", drop(topics.SETPOINT, lambda n: True), says="command"),
    Tamper("one decision deleted", drop(topics.DECISION, lambda n: n == 40), says="decision"),
    Tamper("one frame deleted", drop(topics.PLANT_FRAME, lambda n: n == 40), says="frame"),
    Tamper("one prediction deleted", drop(topics.PREDICTION, lambda n: n == 40), says="prediction"),
    Tamper("one solution deleted", drop(topics.SOLUTION, lambda n: n == 40), says="solution"),
    Tamper("the run_info deleted", drop(topics.RUN_INFO, lambda n: True), says="run_info"),
    Tamper("the mode messages deleted", drop(topics.MODE, lambda n: True), says="mode"),
    Tamper("a frame duplicated", duplicate(topics.PLANT_FRAME, 40), says="frame"),
    Tamper("a command duplicated", duplicate(topics.SETPOINT, 40), says="command"),
    Tamper("two frames swapped", swap(topics.PLANT_FRAME, 40), says="frame"),
    Tamper("two commands swapped", swap(topics.SETPOINT, 40), says="reordered"),
    Tamper("catalog bounds widened", attachments=config(lambda d: widen_bounds(d["catalog"])), says="catalog"),
    Tamper(
        "move limits widened",
        attachments=config(
            lambda d: (
                d["controller"].setdefault("constraints", {}).setdefault("move_limits", {}).update(coal_feed_01_tph=1.4)
            )
        ),
        says="configuration",
    ),
    Tamper(
        "the model edited",
        attachments=model(lambda d: d["targets"][0].__setitem__("intercept", 0.0), rehash=False),
        says="hash",
    ),
    Tamper(
        "the model edited and re-hashed",
        attachments=model(lambda d: d["targets"][0].__setitem__("intercept", 0.0), rehash=True),
        says="model",
    ),
    Tamper(
        "the model's catalog edited and re-hashed",
        attachments=model(lambda d: widen_bounds(d["catalog"]["document"]), rehash=True),
        says="model",
    ),
    Tamper("the model attachment deleted", attachments=lambda a: a.pop(ATTACHMENT_MODEL), says="attachment"),
    Tamper(
        "the last 40 ticks cut, the file closed, metadata.yaml kept",
        drop(topics.PLANT_FRAME, lambda n: n >= 80),
        keep_metadata=True,
        says="metadata.yaml",
    ),
]


@pytest.mark.parametrize("tamper", TAMPERING, ids=[t.name for t in TAMPERING])
def test_tampering_gets_its_verdict(genuine, tmp_path, tamper):
    altered = rewrite(genuine, tmp_path / "run", tamper.messages, tamper.attachments, tamper.keep_metadata)
    report = audit_run(altered)
    assert report.verdict == tamper.expected, (report.failures[:5], report.gaps[:5])
    assert any(tamper.says in line for line in report.failures + report.gaps), (report.failures[:8], report.gaps[:5])


def test_a_genuine_copy_verifies(genuine, tmp_path):
    """The rewriter itself alters nothing: the control for every case above."""
    assert audit_run(rewrite(genuine, tmp_path / "run")).verdict == "VERIFIED"


def test_a_byte_flipped_in_the_middle_fails_and_is_not_taken_for_a_crash(genuine, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(genuine, run)
    mcap = next(run.glob("*.mcap"))
    data = bytearray(mcap.read_bytes())
    data[len(data) // 2] ^= 0x10
    mcap.write_bytes(bytes(data))
    report = audit_run(run)
    assert report.verdict == "FAILED", report.gaps[:3]
    assert any("damaged" in f for f in report.failures), report.failures[:3]


@pytest.mark.parametrize("from_end", [12, 40, 400], ids=["footer", "summary end", "summary index"])
def test_a_byte_flipped_in_the_summary_section_fails(genuine, tmp_path, from_end):
    """After the data end come the summary (the index readers such as ros2 bag and Foxglove go by)
    and the footer with its CRC: damage there is damage too."""
    run = tmp_path / "run"
    shutil.copytree(genuine, run)
    mcap = next(run.glob("*.mcap"))
    data = bytearray(mcap.read_bytes())
    data[len(data) - from_end] ^= 0x10
    mcap.write_bytes(bytes(data))
    report = audit_run(run)
    assert report.verdict == "FAILED", report.gaps[:3]
    assert any("summary section" in f for f in report.failures), report.failures[:3]


@pytest.mark.parametrize("fraction", [0.3, 0.55, 0.8, 0.97])
def test_a_cut_at_the_end_is_a_gap_and_never_verified(genuine, tmp_path, fraction):
    run = tmp_path / "run"
    run.mkdir()
    data = next(genuine.glob("*.mcap")).read_bytes()
    (run / "run.mcap").write_bytes(data[: int(len(data) * fraction)])
    report = audit_run(run)
    assert report.verdict == "VERIFIED_WITH_GAPS", report.failures[:3]
    assert 0 < report.ticks < 120


def test_a_zstd_compressed_copy_verifies(genuine, tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    scan = scan_mcap(next(genuine.glob("*.mcap")))
    store = typestore()
    records = (
        (m.topic, m.schema, store.generate_msgdef(m.schema, ros_version=2)[0], m.log_time_ns, m.data)
        for m in scan.messages
    )
    write_mcap(run / "run.mcap", scan.attachments, records, CompressionType.ZSTD, "mcap compress")
    metadata = yaml.safe_load((genuine / "metadata.yaml").read_text())
    metadata["rosbag2_bagfile_information"]["relative_file_paths"] = ["run.mcap"]
    (run / "metadata.yaml").write_text(yaml.safe_dump(metadata))
    report = audit_run(run)
    assert report.verdict == "VERIFIED", (report.failures[:3], report.gaps[:3])
    assert report.ticks == 120


def _spin(seconds: float) -> None:
    import time

    end = time.monotonic() + seconds
    while time.monotonic() < end:
        pass


def test_the_genuine_recording_verifies_while_the_cpus_are_busy(genuine):
    workers = [multiprocessing.Process(target=_spin, args=(60.0,)) for _ in range(4)]
    for w in workers:
        w.start()
    try:
        verdicts = {audit_run(genuine).verdict for _ in range(2)}
    finally:
        for w in workers:
            w.terminate()
            w.join()
    assert verdicts == {"VERIFIED"}
