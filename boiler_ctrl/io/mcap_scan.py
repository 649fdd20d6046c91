"""Reading a recording's MCAP file: every message, attachment, schema and metadata record, in order.

The mcap library reads the records (``StreamReader``: chunk and data-section CRCs checked,
compressed chunks included). Where it stops, the file is either **cut** (a crash: the writer
stopped in the middle of its last record) or **damaged** (a CRC that fails, a record that does not
parse, a length that points past the end of a file that was closed properly, or more unreadable
bytes than one unfinished chunk can be). A cut loses at most the tick in flight; damage anywhere
is reported as such, never taken for a crash.

Own code remains for one thing the library does not do: it reads a chunk whole or not at all,
so for a chunk cut short by a crash the complete messages at its start are read here by hand
(uncompressed chunks only: the recorder writes those).
"""

from __future__ import annotations

import io
import struct
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.exceptions import EndOfFile, McapError, RecordLengthLimitExceeded
from mcap.records import Attachment, Channel, Chunk, DataEnd, Footer, Message, Metadata, Schema
from mcap.stream_reader import CRCValidationError, StreamReader, breakup_chunk

from boiler_ctrl.core.errors import RecordingError

MAGIC = b"\x89MCAP0\r\n"
OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x03, 0x04, 0x05, 0x06
MAX_CUT_TAIL = 8 * 2**20  # a crash leaves at most one unfinished chunk (the recorder flushes each tick)


@dataclass(frozen=True)
class ScannedMessage:
    topic: str
    schema: str  # message type name, e.g. boiler_ctrl_msgs/msg/PlantFrame
    log_time_ns: int
    data: bytes
    end_offset: int  # the file offset from which the message can be read: its chunk's end (or its own record's, cut)
    sequence: int = 0  # the writer's sequence number


@dataclass(frozen=True)
class ScannedMetadata:
    name: str
    values: dict[str, str]
    after_messages: int  # how many messages of the file precede it


@dataclass
class ScanResult:
    messages: list[ScannedMessage] = field(default_factory=list)
    attachments: dict[str, bytes] = field(default_factory=dict)
    definitions: dict[str, str] = field(default_factory=dict)  # message type -> its ros2msg schema text
    metadata: list[ScannedMetadata] = field(default_factory=list)
    complete: bool = False  # the data section's end was reached
    damaged: bool = False  # unreadable for another reason than a crash cut
    end_offset: int = 0  # bytes read successfully
    file_size: int = 0
    ending: str = ""  # how the file ended, in words


class _CutError(Exception):
    """The file ends inside a record."""


class _Tracked(io.BytesIO):
    """Bytes whose read position the scan looks at between records."""


def scan_mcap(path: Path) -> ScanResult:
    """Read ``path``. Raises RecordingError only when it cannot be read at all or is not MCAP."""
    path = Path(path)
    try:
        buf = path.read_bytes()
    except OSError as err:
        raise RecordingError(f"{path}: cannot read: {err.strerror or err}") from err
    if not buf.startswith(MAGIC):
        raise RecordingError(f"{path}: not an MCAP file (no magic at the start)")
    result = ScanResult(file_size=len(buf), end_offset=len(MAGIC))
    channels: dict[int, tuple[str, str]] = {}
    schemas: dict[int, str] = {}
    stream = _Tracked(buf)
    reader = StreamReader(stream, emit_chunks=True, validate_crcs=True, record_size_limit=len(buf))
    try:
        for record in reader.records:
            end = stream.tell()
            inner = breakup_chunk(record, validate_crc=True) if isinstance(record, Chunk) else [record]
            for item in inner:
                _take(result, item, schemas, channels, end)
            result.end_offset = end
            if isinstance(record, (DataEnd, Footer)):
                result.complete = True
                result.ending = "complete (data end record reached)"
                damage = _summary_damage(buf, end)
                if damage:
                    _damaged(result, damage)
                return result
        result.ending = "cut off after the last complete record (no data end)"
    except CRCValidationError as err:
        _damaged(result, str(err))
    except (
        EndOfFile,
        RecordLengthLimitExceeded,
        McapError,
        struct.error,
        UnicodeDecodeError,
        ValueError,
        KeyError,
    ) as err:
        _ended_early(result, buf, schemas, channels, f"{type(err).__name__}: {err}")
    return result


def _take(
    result: ScanResult, record: Any, schemas: dict[int, str], channels: dict[int, tuple[str, str]], end: int
) -> None:
    if isinstance(record, Schema):
        schemas[record.id] = record.name
        if record.encoding == "ros2msg" and record.data:
            result.definitions[record.name] = bytes(record.data).decode("utf-8")
    elif isinstance(record, Channel):
        channels[record.id] = (record.topic, schemas.get(record.schema_id, ""))
    elif isinstance(record, Message):
        if record.channel_id not in channels:
            raise ValueError(f"a message on unknown channel {record.channel_id}")
        topic, schema = channels[record.channel_id]
        result.messages.append(
            ScannedMessage(topic, schema, int(record.log_time), bytes(record.data), end, int(record.sequence))
        )
    elif isinstance(record, Attachment):
        result.attachments[record.name] = bytes(record.data)
    elif isinstance(record, Metadata):
        result.metadata.append(ScannedMetadata(record.name, dict(record.metadata), len(result.messages)))


FOOTER_BYTES = 1 + 8 + 8 + 8 + 4  # opcode, length, summary start, summary offset start, summary CRC
FOOTER_OPCODE = 0x02


def _summary_damage(buf: bytes, data_end: int) -> str:
    """What is wrong with the summary section and footer after the data end ("" when sound): the
    file must end in a footer and the magic, and the summary's CRC (when the writer gave one) must
    hold. The messages are read from the data section; the summary is what readers index by."""
    footer = len(buf) - len(MAGIC) - FOOTER_BYTES
    if footer < data_end or not buf.endswith(MAGIC) or buf[footer] != FOOTER_OPCODE:
        return "summary section: no footer and closing magic after the data end"
    summary_start, _, summary_crc = struct.unpack_from("<QQI", buf, footer + 9)
    if summary_start and not data_end <= summary_start <= footer:
        return f"summary section: the footer says it starts at byte {summary_start}, outside the file's summary"
    if summary_start and summary_crc and zlib.crc32(buf[summary_start : footer + 9 + 16]) != summary_crc:
        return "summary section: CRC validation failed"
    return ""


def _damaged(result: ScanResult, what: str) -> None:
    result.damaged = True
    result.ending = f"damaged after byte {result.end_offset} of {result.file_size}: {what}"


def _ended_early(
    result: ScanResult, buf: bytes, schemas: dict[int, str], channels: dict[int, tuple[str, str]], what: str
) -> None:
    """The library could not read on: a crash cut when the record it stopped at runs past the end
    of the file (the writer stopped inside it), the file was not closed (it does not end with the
    magic) and no more is left than one unfinished chunk; damage otherwise."""
    start, left = result.end_offset, len(buf) - result.end_offset
    runs_past = left < 9 or 9 + struct.unpack_from("<Q", buf, start + 1)[0] > left
    if not runs_past:
        _damaged(result, f"the record at byte {start} does not parse ({what})")
        return
    if buf.endswith(MAGIC) and len(buf) > 2 * len(MAGIC):
        _damaged(result, f"a record claims more bytes than the closed file holds ({what})")
        return
    if left > MAX_CUT_TAIL:
        _damaged(result, f"{left:,} bytes cannot be read, more than a crash leaves ({what})")
        return
    recovered = 0
    if len(buf) >= start + 9 and buf[start] == OP_CHUNK:
        recovered = _partial_chunk(
            buf, start + 9, lambda op, content, offset: _hand(result, op, content, offset, schemas, channels)
        )
    note = f", {recovered} complete messages recovered from its unfinished chunk" if recovered else ""
    result.ending = f"cut off at byte {len(buf)}{note}; complete records up to byte {start} of {len(buf)}"


def _hand(
    result: ScanResult,
    opcode: int,
    content: bytes,
    end: int,
    schemas: dict[int, str],
    channels: dict[int, tuple[str, str]],
) -> None:
    """A record of an unfinished chunk, parsed by hand (the only records the recorder puts in chunks)."""
    if opcode == OP_SCHEMA:
        (sid,) = struct.unpack_from("<H", content, 0)
        name, p = _string(content, 2)
        encoding, p = _string(content, p)
        (n,) = struct.unpack_from("<I", content, p)
        schemas[sid] = name
        if encoding == "ros2msg" and n:
            result.definitions[name] = bytes(content[p + 4 : p + 4 + n]).decode("utf-8")
    elif opcode == OP_CHANNEL:
        cid, sid = struct.unpack_from("<HH", content, 0)
        topic, _ = _string(content, 4)
        channels[cid] = (topic, schemas.get(sid, ""))
    elif opcode == OP_MESSAGE:
        cid, sequence, log_time, _publish = struct.unpack_from("<HIQQ", content, 0)
        if cid not in channels:
            raise _CutError(f"message on unknown channel {cid}")
        topic, schema = channels[cid]
        result.messages.append(ScannedMessage(topic, schema, int(log_time), bytes(content[22:]), end, int(sequence)))


def _string(buf: bytes, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, pos)
    end = pos + 4 + n
    if end > len(buf):
        raise _CutError("string runs past the record")
    return buf[pos + 4 : end].decode("utf-8"), end


def _records(buf: bytes, start: int, stop: int) -> Iterator[tuple[int, int, int]]:
    """``(opcode, content_start, content_end)`` of each complete record in ``buf[start:stop]``."""
    pos = start
    while pos + 9 <= stop:
        opcode = buf[pos]
        (length,) = struct.unpack_from("<Q", buf, pos + 1)
        end = pos + 9 + length
        if end > stop:
            return
        yield opcode, pos + 9, end
        pos = end


def _partial_chunk(buf: bytes, start: int, handle: Callable[[int, bytes, int], None]) -> int:
    """Handle the complete records at the start of the chunk whose content begins at ``start``
    and is cut by the end of ``buf``. Returns the messages recovered."""
    if start + 32 > len(buf):
        return 0
    try:
        compression, p = _string(buf, start + 28)
    except (_CutError, struct.error, UnicodeDecodeError):
        return 0
    if compression or p + 8 > len(buf):
        return 0  # a compressed chunk cannot be read in part
    data_start = p + 8
    data = buf[data_start:]
    messages = 0
    for opcode, s, e in _records(data, 0, len(data)):
        try:
            handle(opcode, data[s:e], data_start + e)
        except (struct.error, UnicodeDecodeError, _CutError):
            break
        messages += opcode == OP_MESSAGE
    return messages
