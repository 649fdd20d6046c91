"""Step 1, scan: every file of the run in the order written, every message decoded with the
recording's own message definitions, the attachments and metadata records.

A restarted recorder continues the run in ``NAME_1.mcap``, ...: each continuation is a restart.
A file cut off by a crash is read up to its last complete message and is a gap; a file damaged
anywhere (a CRC that fails, a record that does not parse) is a failure (see ``io.mcap_scan``).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from boiler_ctrl.audit.report import AuditReport
from boiler_ctrl.core import topics
from boiler_ctrl.core.errors import RecordingError
from boiler_ctrl.io.mcap_scan import ScannedMessage, ScannedMetadata, scan_mcap
from boiler_ctrl.io.msgtypes import typestore_for
from boiler_ctrl.io.recording import recording_files


@dataclass(frozen=True)
class RecordedMessage:
    topic: str
    msg: Any  # the decoded message
    log_time_ns: int
    raw: ScannedMessage  # as stored (for the signature chain)
    file_index: int = 0  # which file of the run holds it (a restarted recorder writes the next)


@dataclass(frozen=True)
class RecordedFile:
    """One MCAP file of the run, as stored."""

    name: str
    messages: list[ScannedMessage]
    metadata: list[ScannedMetadata]
    attachments: dict[str, bytes]


@dataclass(frozen=True)
class Recording:
    messages: tuple[RecordedMessage, ...]  # in recorded order, across files
    attachments: dict[str, bytes]  # the first file's: the identity the run started with
    files: tuple[RecordedFile, ...] = ()
    undecoded: Counter[str] = field(default_factory=Counter)  # per topic, messages that did not decode


def scan_recording(report: AuditReport, run_dir: Path) -> Recording:
    """Read the run; restarts, the ending, damage and undecodable messages go to ``report``.

    Raises RecordingError only when there is no MCAP file to read at all.
    """
    files = recording_files(run_dir)
    if not files:
        raise RecordingError(f"{run_dir}: no .mcap file in the recording")
    raw: list[tuple[int, ScannedMessage]] = []
    attachments: dict[str, bytes] = {}
    definitions: dict[str, str] = {}
    stored = []
    for i, path in enumerate(files):
        scan = scan_mcap(path)
        stored.append(RecordedFile(path.name, scan.messages, scan.metadata, scan.attachments))
        raw += [(i, m) for m in scan.messages]
        attachments = {**scan.attachments, **attachments}  # the first file's identity rules
        definitions = {**scan.definitions, **definitions}
        report.complete = scan.complete
        if i < len(files) - 1:
            report.restarts.append(
                f"recorder restarted: {path.name} {scan.ending}; recording continues in {files[i + 1].name}"
            )
        report.ending = f"{path.name}: {scan.ending}"
        if scan.damaged:
            report.failures.append(f"damaged: {path.name} {scan.ending}; nothing after it can be checked")
        elif not scan.complete:
            report.gaps.append(f"{path.name} {scan.ending}")
    if not (run_dir / "metadata.yaml").is_file():
        report.gaps.append("no metadata.yaml: the recorder did not close (crash); read the MCAP directly")
    decoded, undecoded = _decode(report, raw, definitions)
    return Recording(
        messages=tuple(decoded),
        attachments=attachments,
        files=tuple(stored),
        undecoded=undecoded,
    )


def _decode(
    report: AuditReport, raw: list[tuple[int, ScannedMessage]], definitions: dict[str, str]
) -> tuple[list[RecordedMessage], Counter[str]]:
    """With the recording's own message definitions: one written before a message changed decodes."""
    store = typestore_for(definitions)
    decoded, undecoded = [], Counter[str]()
    for file_index, m in raw:
        try:
            msg = store.deserialize_cdr(m.data, m.schema)
            decoded.append(RecordedMessage(topics.relative(m.topic), msg, m.log_time_ns, m, file_index))
        except Exception as err:  # a corrupt message payload must not end the audit
            undecoded[topics.relative(m.topic)] += 1
            report.failures.append(f"{m.topic}: message at byte {m.end_offset} does not decode ({type(err).__name__})")
    return decoded, undecoded
