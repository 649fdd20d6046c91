"""Reading a recording's MCAP file record by record, in bounded memory: every message,
attachment, schema and metadata record, in order, and how the file ended.

:class:`McapFile` reads from the file, one record at a time (a record is read whole only when it is
no larger than :data:`MAX_RECORD_BYTES`, and parsed inside its own bytes, so a length that lies
cannot make it read on); chunk CRCs, the data-section CRC and the summary CRC are checked with
the mcap library's record classes. How the file ends is an :class:`Ending`:

* ``COMPLETE``: closed properly (data end, summary, footer, closing magic);
* ``CUT``: a crash stopped the writer in its data section: every complete record is read, and the
  complete messages at the start of a chunk the crash left unfinished are read by hand (the
  library reads a chunk whole or not at all; uncompressed chunks only, which the recorder writes);
* ``SUMMARY_CUT``: a crash while closing: the data section is complete (its CRC holds), the summary
  after it stops in the middle, as a crash leaves it; every message is read;
* ``EMPTY``: the file holds nothing (or only part of the magic): a recorder that died before it
  wrote anything;
* ``DAMAGED``: anything else (a CRC that fails, a record that does not parse or is of no known
  type, a record larger than any a recording holds, a length that points past the end of a file
  that was closed properly, more unreadable bytes than one unfinished chunk can be).

A cut loses at most the tick in flight; damage anywhere is reported as such, never taken for a crash.
:func:`scan_mcap` collects a whole (small) file for readers that want lists.
"""

from __future__ import annotations

import enum
import hashlib
import io
import os
import struct
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Message,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.stream_reader import CRCValidationError, breakup_chunk

from boiler_ctrl.core.documents import MODEL_MAX_BYTES
from boiler_ctrl.core.errors import RecordingError

MAGIC = b"\x89MCAP0\r\n"
OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x03, 0x04, 0x05, 0x06
MAX_CUT_TAIL = 8 * 2**20  # a crash leaves at most one unfinished flush (the recorder writes one per tick)
# the largest record a recording holds is the model: as an attachment, and inside /controller/run_info
MAX_RECORD_BYTES = MODEL_MAX_BYTES + 16 * 2**20
READ_BLOCK = 2**20
HEADER_BYTES = 9  # opcode, length
FOOTER_BYTES = HEADER_BYTES + 8 + 8 + 4  # summary start, summary offset start, summary CRC
_READERS: dict[int, Callable[[ReadDataStream, int], Any]] = {
    Opcode.ATTACHMENT: lambda s, n: Attachment.read(s),
    Opcode.ATTACHMENT_INDEX: lambda s, n: AttachmentIndex.read(s),
    Opcode.CHANNEL: lambda s, n: Channel.read(s),
    Opcode.CHUNK: lambda s, n: Chunk.read(s),
    Opcode.CHUNK_INDEX: lambda s, n: ChunkIndex.read(s),
    Opcode.DATA_END: lambda s, n: DataEnd.read(s),
    Opcode.FOOTER: lambda s, n: Footer.read(s),
    Opcode.HEADER: lambda s, n: Header.read(s),
    Opcode.MESSAGE: Message.read,
    Opcode.MESSAGE_INDEX: lambda s, n: MessageIndex.read(s),
    Opcode.METADATA: lambda s, n: Metadata.read(s),
    Opcode.METADATA_INDEX: lambda s, n: MetadataIndex.read(s),
    Opcode.SCHEMA: lambda s, n: Schema.read(s),
    Opcode.STATISTICS: lambda s, n: Statistics.read(s),
    Opcode.SUMMARY_OFFSET: lambda s, n: SummaryOffset.read(s),
}
SUMMARY_OPCODES = frozenset(
    {
        Opcode.SCHEMA,
        Opcode.CHANNEL,
        Opcode.CHUNK_INDEX,
        Opcode.ATTACHMENT_INDEX,
        Opcode.METADATA_INDEX,
        Opcode.STATISTICS,
        Opcode.SUMMARY_OFFSET,
        Opcode.FOOTER,
    }
)


class Ending(enum.Enum):
    COMPLETE = "complete"
    CUT = "cut"
    SUMMARY_CUT = "summary cut"
    EMPTY = "empty"
    DAMAGED = "damaged"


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


@dataclass(frozen=True)
class ScannedAttachment:
    name: str
    data: bytes


@dataclass(frozen=True)
class ScannedDefinition:
    """A message type's ros2msg definition (with its dependencies), as an MCAP schema holds it."""

    name: str
    text: str


Scanned = ScannedMessage | ScannedMetadata | ScannedAttachment | ScannedDefinition


class _CutError(Exception):
    """The file ends inside a record."""


class _DamageError(Exception):
    """The file cannot be read on for another reason than a crash."""


class _Reader:
    """Sequential reads of a file, hashed as they go (the whole file's SHA-256 comes out of the
    same pass); ``pread`` looks elsewhere without moving."""

    def __init__(self, handle: IO[bytes], size: int, hashed: bool) -> None:
        self.handle, self.size, self.position = handle, size, 0
        self.digest = hashlib.sha256() if hashed else None

    def read(self, n: int) -> bytes:
        data = self.handle.read(n)
        if self.digest is not None:
            self.digest.update(data)
        self.position += len(data)
        return data

    def pread(self, n: int, offset: int) -> bytes:
        return os.pread(self.handle.fileno(), n, offset)

    def finish_hash(self) -> str:
        """The SHA-256 of the whole file: what was read, then the rest, in blocks ("" unhashed)."""
        if self.digest is None:
            return ""
        while self.position < self.size:
            block = self.read(READ_BLOCK)
            if not block:
                break
        return self.digest.hexdigest()


class McapFile:
    """Iterate one file's records (:data:`Scanned`) in order; afterwards :attr:`ending`, what it
    says in words (:attr:`description`), the counts and, when ``hashed``, the whole file's
    :attr:`sha256`. Raises RecordingError only when the file cannot be opened."""

    def __init__(self, path: Path, hashed: bool = False) -> None:
        self.path = Path(path)
        self.hashed = hashed
        self.ending = Ending.DAMAGED
        self.description = "not read"
        self.file_size = 0
        self.end_offset = 0  # bytes of complete records read
        self.messages = 0
        self.sha256 = ""
        self._schemas: dict[int, str] = {}
        self._channels: dict[int, tuple[str, str]] = {}

    @property
    def complete(self) -> bool:
        return self.ending is Ending.COMPLETE

    @property
    def damaged(self) -> bool:
        return self.ending is Ending.DAMAGED

    def __iter__(self) -> Iterator[Scanned]:
        try:
            handle = self.path.open("rb", buffering=READ_BLOCK)
        except OSError as err:
            raise RecordingError(f"{self.path}: cannot read: {err.strerror or err}") from err
        with handle:
            self.file_size = os.fstat(handle.fileno()).st_size
            reader = _Reader(handle, self.file_size, self.hashed)
            try:
                yield from self._records(reader)
            finally:
                self.sha256 = reader.finish_hash()

    def _records(self, reader: _Reader) -> Iterator[Scanned]:
        magic = reader.read(len(MAGIC))
        if magic != MAGIC:
            if MAGIC.startswith(magic) and self.file_size == len(magic):
                self._end(Ending.EMPTY, f"empty ({self.file_size} bytes): the recorder wrote nothing into it")
            else:
                self._end(Ending.DAMAGED, "not an MCAP file (no magic at the start)")
            return
        crc = zlib.crc32(magic)
        self.end_offset = len(MAGIC)
        while True:
            start = reader.position
            crc_before = crc
            try:
                header = reader.read(HEADER_BYTES)
                if not header:
                    self._end(Ending.CUT, "cut off after the last complete record (no data end)")
                    return
                if len(header) < HEADER_BYTES:
                    raise _CutError()
                opcode, length = struct.unpack("<BQ", header)
                if opcode not in _READERS:
                    raise _DamageError(f"the record at byte {start} is of no known type (opcode 0x{opcode:02x})")
                if start + HEADER_BYTES + length > self.file_size:
                    raise _CutError()
                if length > MAX_RECORD_BYTES:
                    raise _DamageError(
                        f"the record at byte {start} claims {length:,} bytes, more than any record of a recording "
                        f"({MAX_RECORD_BYTES:,})"
                    )
                content = reader.read(length)
                crc = zlib.crc32(content, zlib.crc32(header, crc))
                record = _parse(opcode, content, start)
            except _CutError:
                yield from self._cut_at(reader, start)
                return
            except _DamageError as err:
                self._damaged_after(str(err))
                return
            end = reader.position
            if isinstance(record, DataEnd):
                if record.data_section_crc and record.data_section_crc != crc_before:
                    self._damaged_after("crc validation failed in DataEnd: the data section's CRC does not hold")
                    return
                self.end_offset = end
                self._summary(reader, end)
                return
            if isinstance(record, Footer):  # a file without a data end record (allowed by MCAP)
                self.end_offset = end
                self._end(Ending.COMPLETE, "complete (footer reached)")
                return
            try:
                inner = breakup_chunk(record, validate_crc=True) if isinstance(record, Chunk) else [record]
                items = [self._take(item, end) for item in inner]
            except CRCValidationError as err:
                self._damaged_after(str(err))
                return
            except (McapError, EndOfFile, struct.error, UnicodeDecodeError, ValueError, KeyError) as err:
                self._damaged_after(f"the record at byte {start} does not parse ({type(err).__name__}: {err})")
                return
            self.end_offset = end
            for item in items:
                if item is not None:
                    yield item

    def _take(self, record: Any, end: int) -> Scanned | None:
        if isinstance(record, Schema):
            self._schemas[record.id] = record.name
            if record.encoding == "ros2msg" and record.data:
                return ScannedDefinition(record.name, bytes(record.data).decode("utf-8"))
        elif isinstance(record, Channel):
            self._channels[record.id] = (record.topic, self._schemas.get(record.schema_id, ""))
        elif isinstance(record, Message):
            if record.channel_id not in self._channels:
                raise ValueError(f"a message on unknown channel {record.channel_id}")
            topic, schema = self._channels[record.channel_id]
            self.messages += 1
            return ScannedMessage(topic, schema, int(record.log_time), bytes(record.data), end, int(record.sequence))
        elif isinstance(record, Attachment):
            return ScannedAttachment(record.name, bytes(record.data))
        elif isinstance(record, Metadata):
            return ScannedMetadata(record.name, dict(record.metadata), self.messages)
        return None

    def _end(self, ending: Ending, description: str) -> None:
        self.ending, self.description = ending, description

    def _damaged_after(self, what: str) -> None:
        self._end(Ending.DAMAGED, f"damaged after byte {self.end_offset} of {self.file_size}: {what}")

    def _closed(self, reader: _Reader) -> bool:
        """The file ends with the magic: it was closed (a crash leaves no closing magic)."""
        return self.file_size > 2 * len(MAGIC) and reader.pread(len(MAGIC), self.file_size - len(MAGIC)) == MAGIC

    def _cut_at(self, reader: _Reader, start: int) -> Iterator[Scanned]:
        """The record at ``start`` runs past the end of the file: a crash cut when the file was
        not closed and no more is left than one unfinished flush; damage otherwise."""
        left = self.file_size - start
        if self._closed(reader):
            self._damaged_after(f"the record at byte {start} claims more bytes than the closed file holds")
            return
        if left > MAX_CUT_TAIL:
            self._damaged_after(f"{left:,} bytes cannot be read, more than a crash leaves")
            return
        tail = reader.pread(left, start)
        found: list[Scanned] = []
        if len(tail) >= HEADER_BYTES and tail[0] == OP_CHUNK:
            _partial_chunk(
                tail, HEADER_BYTES, lambda op, content, offset: self._hand(found, op, content, start + offset)
            )
        recovered = sum(isinstance(item, ScannedMessage) for item in found)
        note = f", {recovered} complete messages recovered from its unfinished chunk" if recovered else ""
        self._end(
            Ending.CUT,
            f"cut off at byte {self.file_size}{note}; complete records up to byte {start} of {self.file_size}",
        )
        yield from found

    def _hand(self, found: list[Scanned], opcode: int, content: bytes, end: int) -> None:
        """A record of an unfinished chunk, parsed by hand (the only records the recorder puts in chunks)."""
        if opcode == OP_SCHEMA:
            (sid,) = struct.unpack_from("<H", content, 0)
            name, p = _string(content, 2)
            encoding, p = _string(content, p)
            (n,) = struct.unpack_from("<I", content, p)
            self._schemas[sid] = name
            if encoding == "ros2msg" and n:
                found.append(ScannedDefinition(name, bytes(content[p + 4 : p + 4 + n]).decode("utf-8")))
        elif opcode == OP_CHANNEL:
            cid, sid = struct.unpack_from("<HH", content, 0)
            topic, _ = _string(content, 4)
            self._channels[cid] = (topic, self._schemas.get(sid, ""))
        elif opcode == OP_MESSAGE:
            cid, sequence, log_time, _publish = struct.unpack_from("<HIQQ", content, 0)
            if cid not in self._channels:
                raise _UnfinishedRecordError(f"message on unknown channel {cid}")
            topic, schema = self._channels[cid]
            self.messages += 1
            found.append(ScannedMessage(topic, schema, int(log_time), bytes(content[22:]), end, int(sequence)))

    def _summary(self, reader: _Reader, data_end: int) -> None:
        """After the data end: the summary section and the footer. Closed (the magic at the end):
        the footer must be there and the summary's CRC (when the writer gave one) must hold. Not
        closed: a crash while closing, if what is there are complete summary records and one cut
        short; damage otherwise. The messages are read from the data section; the summary is what
        readers index by."""
        size = self.file_size
        if not self._closed(reader):
            problem = self._summary_records(reader, data_end)
            if problem:
                self._damaged_after(f"summary section: {problem}")
            else:
                self._end(
                    Ending.SUMMARY_CUT,
                    f"cut off at byte {size} inside its summary section (a crash while closing); the data section "
                    f"is complete up to byte {data_end}",
                )
            return
        footer = size - len(MAGIC) - FOOTER_BYTES
        head = reader.pread(FOOTER_BYTES, footer) if footer >= data_end else b""
        if len(head) < FOOTER_BYTES or head[0] != Opcode.FOOTER:
            self._damaged_after("summary section: no footer and closing magic after the data end")
            return
        summary_start, _, summary_crc = struct.unpack_from("<QQI", head, HEADER_BYTES)
        if summary_start and not data_end <= summary_start <= footer:
            self._damaged_after(
                f"summary section: the footer says it starts at byte {summary_start}, outside the file's summary"
            )
            return
        if summary_start and summary_crc:
            crc, position, stop = 0, summary_start, footer + HEADER_BYTES + 16
            while position < stop:
                block = reader.pread(min(READ_BLOCK, stop - position), position)
                if not block:
                    break
                crc = zlib.crc32(block, crc)
                position += len(block)
            if crc != summary_crc:
                self._damaged_after("summary section: CRC validation failed")
                return
        self._end(Ending.COMPLETE, "complete (data end record reached)")

    def _summary_records(self, reader: _Reader, start: int) -> str:
        """What is wrong with an unclosed summary section ("" when it is complete records of
        summary kinds and one cut short, as a crash while closing leaves it)."""
        position = start
        while position < self.file_size:
            header = reader.pread(HEADER_BYTES, position)
            if len(header) < HEADER_BYTES:
                return ""
            opcode, length = struct.unpack("<BQ", header)
            if opcode not in SUMMARY_OPCODES:
                return f"the record at byte {position} is not a summary record (opcode 0x{opcode:02x})"
            position += HEADER_BYTES + length
        return ""


class _UnfinishedRecordError(Exception):
    """A record of an unfinished chunk cannot be read: recovery stops there."""


def _parse(opcode: int, content: bytes, start: int) -> Any:
    """A record from its own bytes: a length inside it that lies cannot make it read on."""
    stream = ReadDataStream(io.BytesIO(content))
    try:
        return _READERS[opcode](stream, len(content))
    except (EndOfFile, McapError, struct.error, UnicodeDecodeError, ValueError, KeyError) as err:
        raise _DamageError(f"the record at byte {start} does not parse ({type(err).__name__}: {err})") from err


def _string(buf: bytes, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, pos)
    end = pos + 4 + n
    if end > len(buf):
        raise _UnfinishedRecordError("string runs past the record")
    return buf[pos + 4 : end].decode("utf-8"), end


def _records(buf: bytes, start: int, stop: int) -> Iterator[tuple[int, int, int]]:
    """``(opcode, content_start, content_end)`` of each complete record in ``buf[start:stop]``."""
    pos = start
    while pos + HEADER_BYTES <= stop:
        opcode = buf[pos]
        (length,) = struct.unpack_from("<Q", buf, pos + 1)
        end = pos + HEADER_BYTES + length
        if end > stop:
            return
        yield opcode, pos + HEADER_BYTES, end
        pos = end


def _partial_chunk(buf: bytes, start: int, handle: Callable[[int, bytes, int], None]) -> int:
    """Handle the complete records at the start of the chunk whose content begins at ``start``
    and is cut by the end of ``buf``. Returns the messages recovered."""
    if start + 32 > len(buf):
        return 0
    try:
        compression, p = _string(buf, start + 28)
    except (_UnfinishedRecordError, struct.error, UnicodeDecodeError):
        return 0
    if compression or p + 8 > len(buf):
        return 0  # a compressed chunk cannot be read in part
    data_start = p + 8
    data = buf[data_start:]
    messages = 0
    for opcode, s, e in _records(data, 0, len(data)):
        try:
            handle(opcode, data[s:e], data_start + e)
        except (struct.error, UnicodeDecodeError, _UnfinishedRecordError):
            break
        messages += opcode == OP_MESSAGE
    return messages


@dataclass
class ScanResult:
    messages: list[ScannedMessage] = field(default_factory=list)
    attachments: dict[str, bytes] = field(default_factory=dict)
    definitions: dict[str, str] = field(default_factory=dict)  # message type -> its ros2msg schema text
    metadata: list[ScannedMetadata] = field(default_factory=list)
    ending_kind: Ending = Ending.DAMAGED
    end_offset: int = 0  # bytes of complete records read
    file_size: int = 0
    ending: str = ""  # how the file ended, in words

    @property
    def complete(self) -> bool:
        """The file was closed properly (its data end, summary and footer are there)."""
        return self.ending_kind is Ending.COMPLETE

    @property
    def damaged(self) -> bool:
        return self.ending_kind is Ending.DAMAGED


def scan_mcap(path: Path) -> ScanResult:
    """Read ``path`` whole into lists (for small files: the audit streams with :class:`McapFile`).
    Raises RecordingError when it cannot be read at all or is not MCAP."""
    file = McapFile(path)
    result = ScanResult()
    for item in file:
        if isinstance(item, ScannedMessage):
            result.messages.append(item)
        elif isinstance(item, ScannedMetadata):
            result.metadata.append(item)
        elif isinstance(item, ScannedAttachment):
            result.attachments[item.name] = item.data
        else:
            result.definitions[item.name] = item.text
    if file.ending is Ending.DAMAGED and file.description.startswith("not an MCAP"):
        raise RecordingError(f"{path}: {file.description}")
    result.ending_kind, result.ending = file.ending, file.description
    result.end_offset, result.file_size = file.end_offset, file.file_size
    return result
