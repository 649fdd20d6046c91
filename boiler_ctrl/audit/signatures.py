"""Step 2b, signatures: with the controller's public key, every file's chain of messages must be
the signed one (see ``io.signing``), computed as the file is read. Anything altered or re-hashed
without the private key fails.

Signed means complete. The recorder signs at every flush (each tick's decision) and writes the
flush's messages and their signature with one write, so a crash of the process leaves no message
unsigned, and a crash of the machine (a write cut short) at most the messages of the one flush in
flight: a stretch that holds no decision, or only one as its last message, and no more than the
recorder holds between flushes. Such a tail at the end of a file a crash cut is a gap; any longer
unsigned stretch, a signature chain that stops while messages go on, or an unsigned message in a
file that was closed, is a failure. Without a key, a signed recording is only said to be signed.
"""

from __future__ import annotations

from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PublicKey

from boiler_ctrl.audit.report import AuditReport
from boiler_ctrl.core import topics
from boiler_ctrl.io.mcap_scan import Ending, McapFile, ScannedMessage, ScannedMetadata
from boiler_ctrl.io.recording import CHUNK_BYTES, STAGED_MAX_BYTES
from boiler_ctrl.io.signing import SIGNATURE_RECORD, ChainVerifier, key_id


class SignatureCheck:
    """Fed each file's attachments, messages and metadata records in order."""

    def __init__(self, report: AuditReport, public: Ed25519PublicKey | None) -> None:
        self.report, self.public = report, public
        self.signed_files = 0
        self.start()
        report.signature = f"verified with key {key_id(public)}" if public is not None else "not signed"

    def _unsigned_reset(self) -> None:
        self.tail_decisions = 0  # decisions among the messages after the last valid signature
        self.tail_after_decision = 0  # of those, messages after a decision
        self.tail_bytes = 0  # their bytes, but the last one's
        self.last_bytes = 0

    def start(self) -> None:
        """A new file: its own chain, from its own attachments."""
        self.verifier: ChainVerifier | None = None
        self.attachments: dict[str, bytes] = {}
        self.problem = ""
        self.has_signature = False
        self._unsigned_reset()

    def attachment(self, name: str, data: bytes) -> None:
        self.attachments[name] = data

    def message(self, raw: ScannedMessage) -> None:
        if self.public is None or self.problem:
            return
        if self.verifier is None:
            self.verifier = ChainVerifier(self.attachments, self.public)
        self.verifier.add(raw.topic, raw.schema, raw.log_time_ns, raw.data)
        if self.tail_decisions:
            self.tail_after_decision += 1
        if topics.relative(raw.topic) == topics.DECISION:
            self.tail_decisions += 1
        self.tail_bytes += self.last_bytes
        self.last_bytes = len(raw.data)

    def metadata(self, record: ScannedMetadata) -> None:
        if record.name != SIGNATURE_RECORD:
            return
        self.has_signature = True
        if self.public is None or self.problem:
            return
        if self.verifier is None:
            self.verifier = ChainVerifier(self.attachments, self.public)
        self.problem = self.verifier.check(record)
        if not self.problem:
            self._unsigned_reset()

    def end(self, file: McapFile) -> None:
        report, name = self.report, file.path.name
        self.signed_files += self.has_signature
        if self.public is None:
            report.signature = "signed, not verified (no --verify-key)" if self.signed_files else "not signed"
            return
        verifier = self.verifier
        messages = verifier.messages if verifier is not None else 0
        signed = verifier.signed if verifier is not None else 0
        if self.problem:
            report.failures.append(f"signature: {name}: {self.problem}")
            report.signature = "FAILED"
            return
        unsigned = messages - signed
        if not unsigned:
            return
        what = f"signature: {name}: the last {unsigned} messages are not signed"
        if not self.has_signature and file.ending is not Ending.CUT:
            report.failures.append(f"signature: {name}: not signed")
            report.signature = "FAILED"
        elif file.ending is not Ending.CUT:
            report.failures.append(
                f"{what}, in a file that was closed (or cut while closing): the recorder signs every flush"
            )
            report.signature = "FAILED"
        elif self.tail_decisions > 1 or self.tail_after_decision or self.tail_bytes > STAGED_MAX_BYTES + CHUNK_BYTES:
            report.failures.append(
                f"{what}: more than one flush of the recorder ({self.tail_decisions} decisions), more than a crash "
                "leaves unsigned: signatures were removed"
            )
            report.signature = "FAILED"
        else:
            report.gaps.append(f"{what}: the flush a crash cut short")
