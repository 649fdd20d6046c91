"""Step 1, scan: every file of the run in the order written, read once, record by record; every
message decoded with the recording's own message definitions as it comes.

:class:`RecordingScan` is the one pass the audit makes: it yields what each file holds, in
order (:class:`FileStart`, :class:`Attachment`, :class:`Signature`, :class:`RecordedMessage` or
:class:`Undecodable`, :class:`FileEnd`), and keeps only what the report needs of the files (their names, endings and
hashes, the first file's attachments, the messages that did not decode).

A restarted recorder continues the run in ``NAME_1.mcap``, ...: each continuation is a restart.
A file cut off by a crash is read up to its last complete message and is a gap, whether the cut
is in its data or in its summary section; an empty file (a recorder that died before it wrote
anything) is a gap; a file damaged anywhere (a CRC that fails, a record that does not parse) is a
failure (see ``io.mcap_scan``).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from boiler_ctrl.audit.report import AuditReport
from boiler_ctrl.core import topics
from boiler_ctrl.core.errors import RecordingError
from boiler_ctrl.io.mcap_scan import (
    Ending,
    McapFile,
    ScannedAttachment,
    ScannedDefinition,
    ScannedMessage,
    ScannedMetadata,
)
from boiler_ctrl.io.msgtypes import StreamTypes
from boiler_ctrl.io.recording import recording_files

# what the steps read (diagnostics for the refusals of forged links); the others (the DCS
# read-back) are counted and ordered with the rest, their bytes covered by the CRCs and the
# signatures, but not decoded
READ_TOPICS = frozenset(
    {
        topics.PLANT_FRAME,
        topics.PREDICTION,
        topics.SOLUTION,
        topics.DECISION,
        topics.SETPOINT,
        topics.RUN_INFO,
        topics.MODE,
        topics.COMMAND_PATH,  # the bridge's word on each command: not forwarded is not expected at the plant
        topics.DIAGNOSTICS,
    }
)


@dataclass(frozen=True)
class RecordedMessage:
    topic: str  # the graph's name, whatever the namespace
    msg: Any  # the decoded message (None: a topic no step reads)
    log_time_ns: int
    raw: ScannedMessage  # as stored (for the signature chain)
    file_index: int = 0  # which file of the run holds it (a restarted recorder writes the next)
    position: int = 0  # its place among all the run's messages, in recorded order


@dataclass(frozen=True)
class Undecodable:
    """A message whose bytes do not decode (a failure, named): still one of the file's messages."""

    raw: ScannedMessage


@dataclass(frozen=True)
class FileStart:
    index: int
    name: str


@dataclass(frozen=True)
class Attachment:
    file_index: int
    name: str
    data: bytes


@dataclass(frozen=True)
class Signature:
    """A metadata record of a file (a signature link when signed)."""

    file_index: int
    record: ScannedMetadata


@dataclass(frozen=True)
class FileEnd:
    index: int
    file: McapFile  # how it ended, its size and hash


Event = FileStart | Attachment | Signature | RecordedMessage | Undecodable | FileEnd


@dataclass
class RecordingScan:
    """The run's files read once, in order (iterate for the events). Raises RecordingError only
    when there is no MCAP file to read at all."""

    report: AuditReport
    run_dir: Path
    decoded: frozenset[str] = READ_TOPICS  # the topics whose messages are decoded
    files: list[Path] = field(init=False)
    attachments: dict[str, bytes] = field(default_factory=dict)  # the first file's: the identity the run started with
    file_hashes: dict[str, str] = field(default_factory=dict)  # name -> SHA-256, of every file read
    undecoded: Counter[str] = field(default_factory=Counter)  # per topic, messages that did not decode
    messages: int = 0

    def __post_init__(self) -> None:
        if not self.run_dir.is_dir():
            raise RecordingError(f"{self.run_dir}: no such recording folder")
        self.files = recording_files(self.run_dir)
        if not self.files:
            raise RecordingError(f"{self.run_dir}: no .mcap file in the recording")

    def __iter__(self) -> Iterator[Event]:
        report = self.report
        types = StreamTypes()
        for i, path in enumerate(self.files):
            yield FileStart(i, path.name)
            file = McapFile(path, hashed=True)
            for item in file:
                if isinstance(item, ScannedMessage):
                    yield self._decode(types, item, i)
                elif isinstance(item, ScannedMetadata):
                    yield Signature(i, item)
                elif isinstance(item, ScannedAttachment):
                    if i == 0:
                        self.attachments[item.name] = item.data
                    yield Attachment(i, item.name, item.data)
                elif isinstance(item, ScannedDefinition):
                    problem = types.define(item.name, item.text)
                    if problem:
                        report.failures.append(f"{path.name}: {problem}")
            self.file_hashes[path.name] = file.sha256
            self._ending(i, path, file)
            yield FileEnd(i, file)
        if not (self.run_dir / "metadata.yaml").is_file():
            report.gaps.append("no metadata.yaml: the recorder did not close (crash); read the MCAP directly")

    def _decode(self, types: StreamTypes, raw: ScannedMessage, file_index: int) -> RecordedMessage | Undecodable:
        relative = topics.relative(raw.topic)
        position = self.messages
        self.messages += 1
        if relative not in self.decoded:
            return RecordedMessage(relative, None, raw.log_time_ns, raw, file_index, position)
        try:
            msg = types.decode(raw.data, raw.schema)
        except Exception as err:  # a corrupt message payload must not end the audit
            self.undecoded[relative] += 1
            self.report.failures.append(
                f"{raw.topic}: message at byte {raw.end_offset} does not decode ({type(err).__name__})"
            )
            return Undecodable(raw)
        return RecordedMessage(relative, msg, raw.log_time_ns, raw, file_index, position)

    def _ending(self, i: int, path: Path, file: McapFile) -> None:
        report = self.report
        last = i == len(self.files) - 1
        report.complete = file.complete
        if not file.complete:
            report.cut_files.add(i)
        report.ending = f"{path.name}: {file.description}"
        if not last:
            report.restarts.append(
                f"recorder restarted: {path.name} {file.description}; recording continues in {self.files[i + 1].name}"
            )
        if file.ending is Ending.DAMAGED:
            report.failures.append(f"damaged: {path.name} {file.description}; nothing after it can be checked")
        elif file.ending is Ending.SUMMARY_CUT:
            report.gaps.append(f"{path.name} {file.description}: every message is there, the file was not closed")
        elif file.ending is Ending.EMPTY:
            report.gaps.append(f"{path.name} is {file.description}: a recorder that died as it started")
        elif file.ending is Ending.CUT:
            report.gaps.append(f"{path.name} {file.description}")
