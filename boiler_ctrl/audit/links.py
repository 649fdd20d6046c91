"""Step 2c, the controller's links: every recorded prediction and solution must carry the
signature of the key the predictor announced on /controller/run_info (``core.link_auth``).

One that does not is either a forger's, sent on the network, or one altered in the recording.
The node that receives a link refuses what is not signed and says so on /diagnostics, naming the
scans (the optimizer for predictions, the setpoint node for solutions; reason code LINK_FORGED,
values ``scans_ns``, or for a flood over many scans their range ``scans_from_ns`` to
``scans_to_ns``; recordings made before words were tallied give one ``scan_ns`` each): a message
that node's recorded word refused is a forgery the controller took
no part in, named under ``forgeries``; one without that word is a failure (altered after
recording, or a refusal that was never said). Either way it is kept out of the ticks, so the
decision of its scan is checked against the controller's own answer. A second key announced
within one recording is a failure (the links would prove nothing).

Without an announced key: solutions that carry signatures mean the announcement was taken out (a
failure); solutions of a definition with a signature field and none in it are a graph run
without a key, which cannot command, so commands beside them are a failure; a recording whose
solutions have no signature field was made before links were signed and is not checked here.
"""

from __future__ import annotations

from typing import Any

from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PublicKey

from boiler_ctrl.audit.report import AuditReport
from boiler_ctrl.audit.scan import RecordedMessage
from boiler_ctrl.audit.ticks import stamp_ns
from boiler_ctrl.core import topics
from boiler_ctrl.core.command_auth import key_id
from boiler_ctrl.core.history import iso_from_ns
from boiler_ctrl.core.link_auth import LinkVerifier, raw_public
from boiler_ctrl.core.reasons import ReasonCode

LINKED = (topics.PREDICTION, topics.SOLUTION)
REFUSED_BY = {"optimizer": topics.PREDICTION, "setpoint": topics.SOLUTION}  # who checks which link
KEPT = 100_000  # forgeries remembered until the end (beyond: failures at once)


class LinkCheck:
    def __init__(self, report: AuditReport) -> None:
        self.report = report
        self.public: Ed25519PublicKey | None = None
        self.verifiers: dict[str, LinkVerifier] = {}  # by the namespace a message was recorded under
        self.forged: list[tuple[str, int, str]] = []  # (topic, scan, what), decided at the end
        self.refused: set[tuple[str, int]] = set()  # (topic, scan) the receiving node said it refused
        self.refused_spans: list[tuple[str, int, int]] = []  # (topic, first, last): a flood's word
        self.verified = 0
        self.before_key = {"signed": 0, "unsigned": 0}  # solutions (with a signature field) before any key

    def message(self, m: RecordedMessage) -> bool:
        """False for a prediction or solution the controller did not sign, which no later step sees."""
        if m.topic == topics.RUN_INFO:
            self._announced(bytes(getattr(m.msg, "link_public_key", b"")))
        elif m.topic == topics.DIAGNOSTICS:
            self._refusals(m.msg)
        elif m.topic in LINKED and self.public is None:
            if m.topic == topics.SOLUTION and hasattr(m.msg, "signature"):
                self.before_key["signed" if len(m.msg.signature) else "unsigned"] += 1
        elif m.topic in LINKED and self.public is not None:
            namespace = m.raw.topic[: -len(m.topic) - 1] or "/"  # the graph's namespace is signed too
            verifier = self.verifiers.setdefault(namespace, LinkVerifier(self.public, namespace))
            verdict = verifier.verify(m.msg)
            if not verdict.ok:
                scan = stamp_ns(m.msg.source_stamp)
                what = f"{verdict.detail} (on {m.raw.topic}, recorded at {iso_from_ns(m.log_time_ns)})"
                if len(self.forged) < KEPT:
                    self.forged.append((m.topic, scan, what))
                else:
                    self.report.failures.append(f"integrity: {what}")
                return False
            self.verified += 1
        return True

    def finish(self) -> None:
        report = self.report
        for topic, scan, what in self.forged:
            if (topic, scan) in self.refused or any(t == topic and a <= scan <= b for t, a, b in self.refused_spans):
                report.forgeries.append(f"{what}: a forger's, refused by the controller (its word is recorded)")
            else:
                report.failures.append(
                    f"integrity: {what}, and no word of the controller refusing it: altered after it was "
                    "recorded, or a refusal never said"
                )
        signed, unsigned = self.before_key["signed"], self.before_key["unsigned"]
        if self.public is not None:
            early = f"; {signed + unsigned} solutions recorded before the key was announced, not checked"
            report.links = (
                f"signed by key {key_id(self.public)}: {self.verified} predictions and solutions verified"
                + (early if signed + unsigned else "")
            )
        elif signed:
            report.links = "signed, with no key announced"
            report.failures.append(
                f"integrity: {signed} solutions carry a signature but the predictor announced no key: "
                "the announcement was taken out of /controller/run_info"
            )
        elif unsigned:
            report.links = "unsigned (the predictor announced no key)"
            if report.commands:  # a setpoint node that commands has the key, and takes only signed solutions
                report.failures.append(
                    f"integrity: {report.commands} commands on solutions that carry no signature, in a recording "
                    "whose predictor announced no key: a graph that commands signs its links"
                )
        else:
            report.links = "recorded before links were signed"

    def _refusals(self, msg: Any) -> None:
        for status in getattr(msg, "status", ()):
            values = {kv.key: kv.value for kv in status.values}
            topic = REFUSED_BY.get(str(status.name).rsplit("/", 1)[-1])
            if topic and values.get("reason_code") == str(int(ReasonCode.LINK_FORGED)):
                try:  # a refusal that names no scan explains none
                    if "scans_from_ns" in values:
                        self.refused_spans.append((topic, int(values["scans_from_ns"]), int(values["scans_to_ns"])))
                    scans = values.get("scans_ns") or values.get("scan_ns", "")
                    self.refused.update((topic, int(scan)) for scan in scans.split(",") if scan)
                except (KeyError, ValueError):
                    continue

    def _announced(self, key: bytes) -> None:
        if not key or (self.public is not None and key == raw_public(self.public)):
            return
        try:
            public = Ed25519PublicKey.from_public_bytes(key)
        except ValueError:
            self.report.failures.append(f"integrity: /controller/run_info announces a link key of {len(key)} bytes")
            return
        if self.public is not None:
            self.report.failures.append(
                f"integrity: /controller/run_info announces a second key for the controller's links ({key_id(public)} "
                f"after {key_id(self.public)}): one recording has one controller key"
            )
            return
        self.public = public
