"""The recorder: never an empty file, every flush reaching the file whole with its signature,
and each topic's offered QoS in metadata.yaml as rosbag2 writes it."""

from __future__ import annotations

import errno
import os
from pathlib import Path

import pytest
import yaml
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

from boiler_ctrl.core import topics
from boiler_ctrl.core.errors import RecordingError
from boiler_ctrl.io import recording
from boiler_ctrl.io.mcap_scan import Ending, scan_mcap
from boiler_ctrl.io.recording import STAGED_MAX_BYTES, OfferedQos, Recorder
from boiler_ctrl.io.signing import verify

STRING = "std_msgs/msg/String"
ATTACHMENTS = {"model.json": b"{}", "config.json": b"{}"}


def _string(text: str) -> bytes:
    from boiler_ctrl.io.msgtypes import typestore

    store = typestore()
    return bytes(store.serialize_cdr(store.types[STRING](data=text), STRING))


def test_a_recorder_that_cannot_write_its_first_bytes_leaves_no_file(tmp_path, monkeypatch):
    """Disk full as the recording opens: refused, and no empty NAME.mcap left to trip the next start."""

    def full(fd: int, data: bytes) -> int:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(recording.os, "write", full)
    with pytest.raises(RecordingError, match=r"(?i)no space left"):
        Recorder(tmp_path / "run", ATTACHMENTS)
    assert list((tmp_path / "run").iterdir()) == []


def test_every_state_the_file_passes_through_is_whole_flushes_each_signed(tmp_path, monkeypatch):
    """What a kill -9 can leave: the file as it is after any write. Each flush (the tick's
    messages, then their signature) goes in one write, so every such state is signed to its end."""
    key = Ed25519PrivateKey.generate()
    states: list[bytes] = []
    real_write = os.write
    path = tmp_path / "run" / "run.mcap"

    def write(fd: int, data: bytes) -> int:
        n = real_write(fd, data)
        if path.exists():
            states.append(path.read_bytes())
        return n

    monkeypatch.setattr(recording.os, "write", write)
    with Recorder(tmp_path / "run", ATTACHMENTS, signing_key=key) as recorder:
        for tick in range(6):
            for k in range(5):
                recorder.write("/" + topics.DIAGNOSTICS, STRING, tick * 10 + k, _string(f"tick {tick} message {k}"))
            recorder.flush()
    assert len(states) == 7  # one write per flush, and the close
    for state in states[:-1]:
        cut = tmp_path / "cut.mcap"
        cut.write_bytes(state)
        scan = scan_mcap(cut)
        assert scan.ending_kind is Ending.CUT and scan.messages
        assert verify(scan.messages, scan.metadata, scan.attachments, key.public_key()).signed == len(scan.messages)
    assert scan_mcap(path).complete


def test_a_recorder_flushes_by_itself_before_it_holds_too_much(tmp_path):
    """No decision for a long time (a setpoint node down): past STAGED_MAX_BYTES the recorder
    flushes and signs anyway, so a crash can leave no more than that unsigned."""
    key = Ed25519PrivateKey.generate()
    with Recorder(tmp_path / "run", ATTACHMENTS, signing_key=key) as recorder:
        big = _string("x" * 2**20)
        for k in range(int(STAGED_MAX_BYTES / 2**20) + 2):
            recorder.write("/" + topics.DIAGNOSTICS, STRING, k, big)
        on_disk = (tmp_path / "run" / "run.mcap").stat().st_size
        assert on_disk > STAGED_MAX_BYTES
        scan = scan_mcap(tmp_path / "run" / "run.mcap")
        assert verify(scan.messages, scan.metadata, scan.attachments, key.public_key()).signed == len(scan.messages)


def test_metadata_holds_the_offered_qos_of_each_topic(tmp_path):
    latched = OfferedQos(depth=1, transient_local=True)
    with Recorder(tmp_path / "run", ATTACHMENTS, offered_qos={topics.MODE: latched}) as recorder:
        recorder.write("/unit2/" + topics.MODE, STRING, 1, _string("ON"))
        recorder.write("/" + topics.DIAGNOSTICS, STRING, 2, _string("no QoS given"))
    info = yaml.safe_load(Path(tmp_path / "run" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    offered = {
        t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"]
        for t in info["topics_with_message_count"]
    }
    assert offered["/unit2/" + topics.MODE] == [latched.document()]
    assert latched.document()["durability"] == "transient_local" and latched.document()["history"] == "keep_last"
    assert offered["/" + topics.DIAGNOSTICS] == []
