"""How a file ended, in bounded memory: a crash is a cut wherever it happens, damage is damage."""

from __future__ import annotations

import struct

import pytest
from mcap.writer import Writer

from boiler_ctrl.core.errors import RecordingError
from boiler_ctrl.io.mcap_scan import MAX_RECORD_BYTES, Ending, McapFile, scan_mcap


def _mcap(path, messages: int = 20):  # type: ignore[no-untyped-def]
    with path.open("wb") as stream:
        writer = Writer(stream, chunk_size=200)
        writer.start(profile="ros2", library="test")
        writer.add_attachment(0, 0, "model.json", "application/json", b"{}")
        schema = writer.register_schema("std_msgs/msg/String", "ros2msg", b"string data")
        channel = writer.register_channel("/diagnostics", "cdr", schema)
        for i in range(messages):
            writer.add_message(channel, i, b"\x00\x01\x00\x00" + struct.pack("<I", 2) + b"x\x00", i, i)
        writer.finish()
    return path


def test_a_whole_file_reads_complete_with_its_hash(tmp_path):
    import hashlib

    path = _mcap(tmp_path / "a.mcap")
    file = McapFile(path, hashed=True)
    items = list(file)
    assert file.ending is Ending.COMPLETE and file.messages == 20 and len(items) > 20
    assert file.sha256 == hashlib.sha256(path.read_bytes()).hexdigest()


def test_a_cut_in_the_summary_keeps_every_message(tmp_path):
    path = _mcap(tmp_path / "a.mcap")
    data_end = scan_mcap(path).end_offset
    data = path.read_bytes()
    for cut in (data_end + 1, data_end + 30, len(data) - 9):
        (tmp_path / "cut.mcap").write_bytes(data[:cut])
        scan = scan_mcap(tmp_path / "cut.mcap")
        assert scan.ending_kind is Ending.SUMMARY_CUT and len(scan.messages) == 20, (cut, scan.ending)


def test_an_empty_file_is_empty_and_not_mcap_is_refused(tmp_path):
    (tmp_path / "e.mcap").write_bytes(b"")
    assert scan_mcap(tmp_path / "e.mcap").ending_kind is Ending.EMPTY
    (tmp_path / "p.mcap").write_bytes(b"\x89MCA")
    assert scan_mcap(tmp_path / "p.mcap").ending_kind is Ending.EMPTY
    (tmp_path / "x.mcap").write_bytes(b"not an mcap at all")
    with pytest.raises(RecordingError, match="not an MCAP"):
        scan_mcap(tmp_path / "x.mcap")


def test_a_record_larger_than_a_recording_holds_is_damage_not_read(tmp_path):
    path = _mcap(tmp_path / "a.mcap", messages=0)
    data = path.read_bytes()
    header_end = 8 + 9 + struct.unpack_from("<Q", data, 9)[0]
    huge = MAX_RECORD_BYTES + 1
    with (tmp_path / "h.mcap").open("wb") as stream:
        stream.write(data[:header_end] + struct.pack("<BQ", 0x09, huge))
        stream.truncate(header_end + 9 + huge)  # sparse: the claimed bytes are there, unread
    scan = scan_mcap(tmp_path / "h.mcap")
    assert scan.damaged and "more than any record" in scan.ending


def test_a_record_of_no_known_type_is_damage(tmp_path):
    path = _mcap(tmp_path / "a.mcap")
    data = bytearray(path.read_bytes())
    header_end = 8 + 9 + struct.unpack_from("<Q", data, 9)[0]
    data[header_end] = 0x00  # the record after the header
    (tmp_path / "u.mcap").write_bytes(bytes(data))
    scan = scan_mcap(tmp_path / "u.mcap")
    assert scan.damaged and "no known type" in scan.ending
