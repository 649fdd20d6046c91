"""Signed commands: the setpoint node signs every command it sends; the DCS bridge (and a DCS side
that takes the command whole) verifies it and refuses unsigned, wrongly signed, replayed and
out-of-order ones.

The scheme is ed25519 (as the recordings' signatures): the private key stays with the setpoint
node, and everything that only checks (the bridge, the DCS side, an auditor) holds the public key,
so a host that verifies cannot make a command. An HMAC with a site key would be cheaper still but
puts the power to command on every host that checks.

Signed (:func:`signed_bytes`): a schema tag, the graph's namespace (a command for one unit is not
one for another), the controllables' names, the values (float64), the stamp of the scan the
command answers (ns), the heartbeat, the mode and the sequence number. The sequence only rises:
each command takes ``max(last + 1, wall clock ns)``, so a restarted setpoint node goes on above
its predecessor's (as long as the wall clock does not step back), and a verifier takes a sequence
it saw already as a replay and a lower one as out of order. A verifier that restarts has no
memory: a command captured earlier can then only pass if it answers the scan the plant is in now
(the bridge's own check refuses the rest as late), which is the command the controller sent for it.
"""

from __future__ import annotations

import hashlib
import struct
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

from boiler_ctrl.core.reasons import ReasonCode

COMMAND_SCHEMA = b"boiler_ctrl.command/1"


@dataclass(frozen=True)
class CommandFields:
    """What a signature covers."""

    namespace: str  # the graph's ROS namespace ('/' for none)
    names: tuple[str, ...]
    values: tuple[float, ...]
    answers_ns: int  # the stamp of the scan the command answers
    heartbeat: int
    mode: int
    sequence: int


def signed_bytes(fields: CommandFields) -> bytes:
    """The bytes a command's signature is made over (lengths prefixed: no two commands share them)."""
    names = "\0".join(fields.names).encode()
    head = struct.pack("<I", len(fields.namespace.encode())) + fields.namespace.encode()
    head += struct.pack("<I", len(names)) + names + struct.pack("<I", len(fields.values))
    values = np.asarray(fields.values, dtype="<f8").tobytes()
    tail = struct.pack("<qQBQ", fields.answers_ns, fields.heartbeat, fields.mode, fields.sequence)
    return COMMAND_SCHEMA + head + values + tail


def key_id(public: Ed25519PublicKey) -> str:
    """A short name of a public key, for messages (the first 16 hex digits of its SHA-256)."""
    raw = public.public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw)
    return hashlib.sha256(raw).hexdigest()[:16]


class CommandSigner:
    """The setpoint node's half."""

    def __init__(self, key: Ed25519PrivateKey) -> None:
        self.key, self.last_sequence = key, 0
        self.key_id = key_id(key.public_key())

    def next_sequence(self, wall_ns: int) -> int:
        self.last_sequence = max(self.last_sequence + 1, int(wall_ns))
        return self.last_sequence

    def sign(self, fields: CommandFields) -> bytes:
        return self.key.sign(signed_bytes(fields))


@dataclass(frozen=True)
class Verdict:
    code: ReasonCode  # FORWARDED (signed, new), or why not
    detail: str = ""

    @property
    def ok(self) -> bool:
        return self.code is ReasonCode.FORWARDED


class CommandVerifier:
    """The checking half: the signature, and a sequence that only rises (a copy of one of the
    last :data:`REMEMBERED` is named a replay, anything else below the last is out of order)."""

    REMEMBERED = 256

    def __init__(self, public: Ed25519PublicKey, namespace: str) -> None:
        self.public, self.namespace = public, namespace or "/"
        self.key_id = key_id(public)
        self.last_sequence: int | None = None
        self.seen: deque[int] = deque(maxlen=self.REMEMBERED)

    def verify(
        self,
        names: Sequence[str],
        values: Sequence[float],
        answers_ns: int,
        heartbeat: int,
        mode: int,
        sequence: int,
        signature: bytes,
    ) -> Verdict:
        """Check one command; a good signature's sequence is taken as seen (a copy of it, whatever
        became of the first, is a replay)."""
        if not signature:
            return Verdict(ReasonCode.COMMAND_UNSIGNED, f"heartbeat {heartbeat}, no signature")
        fields = CommandFields(
            self.namespace, tuple(names), tuple(float(v) for v in values), answers_ns, heartbeat, mode, sequence
        )
        try:
            self.public.verify(bytes(signature), signed_bytes(fields))
        except InvalidSignature:
            return Verdict(
                ReasonCode.SIGNATURE_INVALID,
                f"heartbeat {heartbeat}: not signed by key {self.key_id} for {self.namespace}",
            )
        last = self.last_sequence
        if sequence in self.seen:
            return Verdict(ReasonCode.COMMAND_REPLAYED, f"sequence {sequence} (heartbeat {heartbeat}) seen already")
        if last is not None and sequence < last:
            return Verdict(ReasonCode.COMMAND_OUT_OF_ORDER, f"sequence {sequence} (heartbeat {heartbeat}) after {last}")
        self.last_sequence = sequence
        self.seen.append(sequence)
        return Verdict(ReasonCode.FORWARDED)
