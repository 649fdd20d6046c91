"""A tolerant MCAP reader for recordings that may have been cut off by a crash.

It reads the file directly, record by record from the start (no index, no summary, no rebuild),
descends into uncompressed chunks, and stops at the first record that is incomplete or corrupt,
saying where and why. Every message complete before the cut is returned, including those at the
start of a chunk whose end is missing. Complete files give the same messages as the mcap library.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from boiler_ctrl.core.errors import RecordingError

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_ATTACHMENT, OP_DATA_END = 0x09, 0x0F


@dataclass(frozen=True)
class ScannedMessage:
    topic: str
    schema: str  # message type name, e.g. boiler_ctrl_msgs/msg/PlantFrame
    log_time_ns: int
    data: bytes
    end_offset: int  # byte offset in the file just after this message's record (chunked: the chunk's data)


@dataclass
class ScanResult:
    messages: list[ScannedMessage] = field(default_factory=list)
    attachments: dict[str, bytes] = field(default_factory=dict)
    complete: bool = False  # DataEnd or Footer reached
    end_offset: int = 0  # bytes read successfully
    file_size: int = 0
    ending: str = ""  # how the file ended, in words


class _CutError(Exception):
    """A record runs past the available bytes or does not parse."""


def _string(buf: bytes, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, pos)
    end = pos + 4 + n
    if end > len(buf):
        raise _CutError("string runs past the record")
    return buf[pos + 4 : end].decode("utf-8"), end


def _records(buf: bytes, start: int, stop: int) -> Iterator[tuple[int, int, int, int]]:
    """Yield ``(opcode, content_start, content_end, record_end)`` until ``stop``; raise _CutError on a partial record."""
    pos = start
    while pos < stop:
        if pos + 9 > stop:
            raise _CutError(f"record header at byte {pos} is incomplete")
        opcode = buf[pos]
        (length,) = struct.unpack_from("<Q", buf, pos + 1)
        end = pos + 9 + length
        if end > stop:
            raise _CutError(f"record 0x{opcode:02x} at byte {pos} needs {length} bytes, {stop - pos - 9} present")
        yield opcode, pos + 9, end, end
        pos = end


def scan_mcap(path: Path) -> ScanResult:
    """Read every complete message and attachment of ``path``. Raises RecordingError only when the
    file cannot be read at all or is not MCAP."""
    path = Path(path)
    try:
        buf = path.read_bytes()
    except OSError as err:
        raise RecordingError(f"{path}: cannot read: {err.strerror or err}") from err
    result = ScanResult(file_size=len(buf))
    if not buf.startswith(MAGIC):
        raise RecordingError(f"{path}: not an MCAP file (no magic at the start)")
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}
    pos = len(MAGIC)
    result.end_offset = pos

    def handle(opcode: int, content: bytes, end_offset: int) -> None:
        if opcode == OP_SCHEMA:
            (sid,) = struct.unpack_from("<H", content, 0)
            name, _ = _string(content, 2)
            schemas[sid] = name
        elif opcode == OP_CHANNEL:
            cid, sid = struct.unpack_from("<HH", content, 0)
            topic, _ = _string(content, 4)
            channels[cid] = (topic, schemas.get(sid, ""))
        elif opcode == OP_MESSAGE:
            cid, _seq, log_time, _pub = struct.unpack_from("<HIQQ", content, 0)
            if cid not in channels:
                raise _CutError(f"message on unknown channel {cid}")
            topic, schema = channels[cid]
            result.messages.append(ScannedMessage(topic, schema, int(log_time), bytes(content[22:]), end_offset))

    try:
        while pos < len(buf):
            if pos + 9 > len(buf):
                raise _CutError(f"record header at byte {pos} is incomplete")
            opcode = buf[pos]
            (length,) = struct.unpack_from("<Q", buf, pos + 1)
            start, stop = pos + 9, pos + 9 + length
            if stop > len(buf):
                if opcode == OP_CHUNK:
                    recovered = _chunk(buf, start, len(buf), handle, partial=True)
                    raise _CutError(
                        f"chunk at byte {pos} is incomplete ({recovered} complete messages recovered from it, CRC not checkable)"
                    )
                raise _CutError(f"record 0x{opcode:02x} at byte {pos} needs {length} bytes, {len(buf) - start} present")
            if opcode == OP_CHUNK:
                _chunk(buf, start, stop, handle)
            elif opcode == OP_ATTACHMENT:
                _log, _create = struct.unpack_from("<QQ", buf, start)
                name, p = _string(buf, start + 16)
                _media, p = _string(buf, p)
                (n,) = struct.unpack_from("<Q", buf, p)
                result.attachments[name] = bytes(buf[p + 8 : p + 8 + n])
            elif opcode in (OP_DATA_END, OP_FOOTER):
                result.complete = True
                result.end_offset = stop
                result.ending = "complete (data end record reached)"
                return result
            else:
                handle(opcode, buf[start:stop], stop)
            result.end_offset = pos = stop
        result.ending = f"cut off at byte {len(buf)} after the last complete record (no data end, no summary)"
    except _CutError as cut:
        result.ending = f"cut off: {cut}; complete records up to byte {result.end_offset} of {len(buf)}"
    except (struct.error, UnicodeDecodeError) as err:
        result.ending = f"corrupt record after byte {result.end_offset}: {err}"
    return result


def _chunk(buf: bytes, start: int, stop: int, handle, partial: bool = False) -> int:  # type: ignore[no-untyped-def]
    """Handle the records of a chunk; with ``partial``, those complete before ``stop``. Returns messages seen."""
    if start + 32 > stop:
        return 0
    _t0, _t1, _size, crc = struct.unpack_from("<QQQI", buf, start)
    compression, p = _string(buf, start + 28)
    if compression:
        raise _CutError(
            f"chunk at byte {start - 9} is {compression}-compressed; the recorder writes uncompressed chunks"
        )
    if p + 8 > stop:
        return 0
    (n,) = struct.unpack_from("<Q", buf, p)
    data_start = p + 8
    data_end = min(data_start + n, stop)
    if not partial and data_start + n > stop:
        raise _CutError(f"chunk at byte {start - 9} is shorter than it says")
    data = buf[data_start:data_end]
    if not partial and crc and zlib.crc32(data) != crc:
        raise _CutError(f"chunk at byte {start - 9} fails its CRC")
    messages = 0
    try:
        for opcode, s, e, _ in _records(data, 0, len(data)):
            handle(opcode, data[s:e], data_start + e)
            messages += opcode == OP_MESSAGE
    except _CutError:
        if not partial:
            raise
    return messages
