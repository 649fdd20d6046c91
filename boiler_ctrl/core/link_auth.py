"""Signed links inside the controller: the predictor signs every prediction and the optimizer
every solution; the optimizer takes only signed predictions and the setpoint node only signed
solutions.

The safety argument first. The DDS of these wheels has no security: anyone on the domain can
publish on ``controller/solution``. A solution for the next scan that keeps to bounds, move
limits and sums passes every check of the gate and of the bridge, and the setpoint node would
sign it as a command the DCS trusts; watching who publishes (``nodes.discovery``) sees a
participant only once discovery lists it, so a hit-and-run message can come first. A signature
cannot be made without the private key: a message that does not verify never reaches the gate
(nor the solver), and is refused, named and held for (``ReasonCode.LINK_FORGED``). A genuine
message captured and sent again is the controller's own answer for its scan, and a copy for a
scan already decided is refused as before (late, or ``ALREADY_COMMANDED``).

The key is the command key (``core.command_auth``): the predictor, the optimizer and the setpoint
node are one trust domain, the controller's host; what only checks commands (the bridge, the
DCS) still holds only the public half. The schema tag is the link's own, so a signed solution is
never a valid prediction or command, and the graph's namespace is signed too (one unit's
solution is not another's).

The predictor announces the public half on /controller/run_info (``link_public_key``), so an
audit checks every recorded prediction and solution without a key file (``audit.links``); a
second key announced within one recording is itself a finding.

Signed (:func:`link_bytes`): every field of the message but its header (when it was sent, not
what it says) and its signature, in the order of :data:`LINKS`, each length-prefixed. A message
decoded from a recording (rosbags) gives the same bytes as the one the node sent (rclpy).
"""

from __future__ import annotations

import enum
import struct
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey
from cryptography.hazmat.primitives.serialization import Encoding, PublicFormat

from boiler_ctrl.core.command_auth import key_id
from boiler_ctrl.core.history import iso_from_ns


class Kind(enum.Enum):
    TIME = "time"  # builtin_interfaces/Time: signed as int64 nanoseconds
    TEXT = "text"
    TEXTS = "texts"
    FLOATS = "floats"  # float64[]
    FLOAT = "float"
    INT = "int"  # any integer field
    BOOL = "bool"


@dataclass(frozen=True)
class Link:
    topic_role: str  # what the link carries, for messages
    schema: bytes
    fields: tuple[tuple[str, Kind], ...]


_FLOATS = Kind.FLOATS
LINKS: Mapping[str, Link] = {
    "Prediction": Link(
        "prediction",
        b"boiler_ctrl.prediction/1",
        (
            ("source_stamp", Kind.TIME),
            ("target_names", Kind.TEXTS),
            ("controllable_names", Kind.TEXTS),
            ("predicted", _FLOATS),
            ("compensation", _FLOATS),
            ("error_spread", _FLOATS),
            ("margin_low", _FLOATS),
            ("margin_high", _FLOATS),
            ("window_sum", _FLOATS),
            ("window_count", _FLOATS),
            ("gain", _FLOATS),
            ("offset", _FLOATS),
            ("model_sha256", Kind.TEXT),
            ("valid", Kind.BOOL),
            ("reason", Kind.TEXT),
            ("reason_code", Kind.INT),
            ("input_state", Kind.INT),
        ),
    ),
    "Solution": Link(
        "solution",
        b"boiler_ctrl.solution/1",
        (
            ("source_stamp", Kind.TIME),
            ("names", Kind.TEXTS),
            ("values", _FLOATS),
            ("objective", Kind.FLOAT),
            ("status", Kind.TEXT),
            ("status_code", Kind.INT),
            ("iterations", Kind.INT),
            ("solve_time_s", Kind.FLOAT),
            ("accepted", Kind.BOOL),
            ("reason", Kind.TEXT),
            ("reason_code", Kind.INT),
            ("input_state", Kind.INT),
            ("test_move", _FLOATS),
        ),
    ),
}


def _text(value: str) -> bytes:
    raw = str(value).encode()
    return struct.pack("<I", len(raw)) + raw


def _field(kind: Kind, value: Any) -> bytes:
    if kind is Kind.TIME:
        return struct.pack("<q", _ns(value))
    if kind is Kind.TEXT:
        return _text(value)
    if kind is Kind.TEXTS:
        return struct.pack("<I", len(value)) + b"".join(_text(v) for v in value)
    if kind is Kind.FLOATS:
        array = np.asarray(value, dtype="<f8").reshape(-1)
        return struct.pack("<I", array.size) + array.tobytes()
    if kind is Kind.FLOAT:
        return struct.pack("<d", float(value))
    if kind is Kind.INT:
        return struct.pack("<q", int(value))
    return struct.pack("<?", bool(value))


def link_bytes(link: Link, namespace: str, msg: Any) -> bytes:
    """The bytes a link message's signature is made over."""
    parts = [link.schema, _text(namespace or "/")]
    parts += [_field(kind, getattr(msg, name)) for name, kind in link.fields]
    return b"".join(parts)


def link_of(msg: Any) -> Link:
    """The link a message travels on, by its type's name (rclpy's class or rosbags' ``__msgtype__``)."""
    name = str(getattr(msg, "__msgtype__", type(msg).__name__)).rsplit("/", 1)[-1]
    return LINKS[name]


class LinkSigner:
    """The sending half (predictor, optimizer)."""

    def __init__(self, key: Ed25519PrivateKey, namespace: str) -> None:
        self.key, self.namespace = key, namespace or "/"
        self.public_raw = raw_public(key.public_key())

    def signature(self, msg: Any) -> bytes:
        """``msg``'s signature (for its ``signature`` field)."""
        return self.key.sign(link_bytes(link_of(msg), self.namespace, msg))


@dataclass(frozen=True)
class LinkVerdict:
    ok: bool
    scan_ns: int  # the stamp of the scan the message claims to answer
    detail: str = ""  # why not, in words


class LinkVerifier:
    """The receiving half (optimizer, setpoint node)."""

    def __init__(self, public: Ed25519PublicKey, namespace: str) -> None:
        self.public, self.namespace = public, namespace or "/"
        self.key_id = key_id(public)

    def verify(self, msg: Any) -> LinkVerdict:
        link = link_of(msg)
        signature = bytes(getattr(msg, "signature", b""))
        scan_ns = _ns(msg.source_stamp)
        scan = f"a {link.topic_role} for the scan of {iso_from_ns(scan_ns)} ({scan_ns} ns)"
        if not signature:
            return LinkVerdict(False, scan_ns, f"{scan} is not signed")
        try:
            self.public.verify(signature, link_bytes(link, self.namespace, msg))
        except InvalidSignature:
            return LinkVerdict(
                False, scan_ns, f"{scan} is not signed by key {self.key_id} for namespace {self.namespace}"
            )
        return LinkVerdict(True, scan_ns)


def raw_public(public: Ed25519PublicKey) -> bytes:
    """A public key as ``run_info.link_public_key`` carries it (32 raw bytes)."""
    return public.public_bytes(Encoding.Raw, PublicFormat.Raw)


def _ns(stamp: Any) -> int:
    return int(stamp.sec) * 10**9 + int(stamp.nanosec)


WORD_SCANS = 32  # distinct scans a refusal word names one by one; beyond, it gives their range


@dataclass(frozen=True)
class RefusalWord:
    """What a receiving node says of the links it refused since it last spoke: one word for a
    flood, not one per message (a flood of words on /diagnostics is what dropped refusals from
    the recording while it kept the forgeries). ``scans_ns`` names each scan claimed when there
    are at most ``WORD_SCANS``; otherwise it is empty and ``span_ns`` gives their range."""

    refused: int  # since the last word
    total: int  # by this node, ever
    scans_ns: tuple[int, ...]
    span_ns: tuple[int, int]  # (first, last) scan claimed
    detail: str  # the last refusal's, in words


class RefusalTally:
    """Counts refused links and says when a word is due: at the first refusal, then at most every
    ``every_s`` (wall) while they go on, and what is left when asked (``due``, ``flush``)."""

    def __init__(self, every_s: float) -> None:
        self.every_s = every_s
        self.total = 0
        self.said_at_s = -float("inf")
        self._scans: set[int] = set()
        self._span: tuple[int, int] | None = None
        self._count, self._detail = 0, ""

    def refused(self, verdict: LinkVerdict, now_s: float) -> RefusalWord | None:
        self.total += 1
        self._count += 1
        self._detail = verdict.detail
        scan = verdict.scan_ns
        self._span = (min(scan, self._span[0]), max(scan, self._span[1])) if self._span else (scan, scan)
        if len(self._scans) <= WORD_SCANS:
            self._scans.add(scan)
        return self.due(now_s)

    def due(self, now_s: float) -> RefusalWord | None:
        """The word to say now, if one is pending and the last was at least ``every_s`` ago."""
        return self.flush(now_s) if self._count and now_s - self.said_at_s >= self.every_s else None

    def flush(self, now_s: float) -> RefusalWord | None:
        """The word pending, whenever the last was (a node going down says what it refused)."""
        if not self._count or self._span is None:
            return None
        named = tuple(sorted(self._scans)) if len(self._scans) <= WORD_SCANS else ()
        word = RefusalWord(self._count, self.total, named, self._span, self._detail)
        self.said_at_s, self._count, self._scans, self._span = now_s, 0, set(), None
        return word
