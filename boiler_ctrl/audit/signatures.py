"""Step 2b, signatures: with the controller's public key, every file's chain of messages must be
the signed one (see ``io.signing``). Anything altered or re-hashed without the private key fails;
messages after the last signature of a file cut by a crash are a gap. Without a key, a signed
recording is only said to be signed.
"""

from __future__ import annotations

from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PublicKey

from boiler_ctrl.audit.report import AuditReport
from boiler_ctrl.audit.scan import Recording
from boiler_ctrl.io.signing import SIGNATURE_RECORD, key_id, verify


def check_signatures(report: AuditReport, recording: Recording, public: Ed25519PublicKey | None) -> None:
    signed_files = [f for f in recording.files if any(r.name == SIGNATURE_RECORD for r in f.metadata)]
    if public is None:
        report.signature = "signed, not verified (no --verify-key)" if signed_files else "not signed"
        return
    report.signature = f"verified with key {key_id(public)}"
    for file in recording.files:
        result = verify(file.messages, file.metadata, file.attachments, public)
        if result.problem:
            report.failures.append(f"signature: {file.name}: {result.problem}")
            report.signature = "FAILED"
        elif result.signed < result.messages:
            unsigned = result.messages - result.signed
            (report.gaps if not report.complete or file is not recording.files[-1] else report.failures).append(
                f"signature: {file.name}: the last {unsigned} messages are not signed"
            )
