"""Step 1, scan: every file of the run in the order written, every message decoded, the attachments.

A restarted recorder continues the run in ``NAME_1.mcap``, ...: each continuation is a restart. A
file cut off by a crash is read up to its last complete record (see ``io.mcap_scan``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from boiler_ctrl.audit.report import AuditReport
from boiler_ctrl.core.errors import RecordingError
from boiler_ctrl.io.mcap_scan import ScannedMessage, scan_mcap
from boiler_ctrl.io.msgtypes import typestore
from boiler_ctrl.io.recording import recording_files


@dataclass(frozen=True)
class RecordedMessage:
    topic: str
    msg: Any  # the decoded message
    log_time_ns: int


@dataclass(frozen=True)
class Recording:
    messages: tuple[RecordedMessage, ...]  # in recorded order, across files
    attachments: dict[str, bytes]  # the first file's: the identity the run started with


def scan_recording(report: AuditReport, run_dir: Path) -> Recording:
    """Read the run; restarts, the ending and undecodable messages go to ``report``.

    Raises RecordingError only when there is no MCAP file to read at all.
    """
    files = recording_files(run_dir)
    if not files:
        raise RecordingError(f"{run_dir}: no .mcap file in the recording")
    raw: list[ScannedMessage] = []
    attachments: dict[str, bytes] = {}
    for i, path in enumerate(files):
        scan = scan_mcap(path)
        raw += scan.messages
        attachments = {**scan.attachments, **attachments}  # the first file's identity rules
        report.complete = scan.complete
        if i < len(files) - 1:
            report.restarts.append(
                f"recorder restarted: {path.name} {scan.ending}; recording continues in {files[i + 1].name}"
            )
        report.ending = f"{path.name}: {scan.ending}"
        if not scan.complete:
            report.gaps.append(f"{path.name} {scan.ending}")
    if not (run_dir / "metadata.yaml").is_file():
        report.gaps.append("no metadata.yaml: the recorder did not close (crash); read the MCAP directly")
    return Recording(tuple(_decode(report, raw)), attachments)


def _decode(report: AuditReport, raw: list[ScannedMessage]) -> list[RecordedMessage]:
    store = typestore()
    decoded = []
    for m in raw:
        try:
            decoded.append(RecordedMessage(m.topic, store.deserialize_cdr(m.data, m.schema), m.log_time_ns))
        except Exception as err:  # a corrupt message payload must not end the audit
            report.failures.append(f"{m.topic}: message at byte {m.end_offset} does not decode ({type(err).__name__})")
    return decoded
