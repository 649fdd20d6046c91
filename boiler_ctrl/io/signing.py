"""Signed recordings (optional, for sites that need them): a hash chain over every message of a
file, signed with ed25519 each time the recorder flushes.

``chain_0`` hashes the file's attachments (name and content, in name order); each message extends
it: ``chain_i = sha256(chain_(i-1) | topic | type | log time | sha256(data))``. At each flush the
recorder writes an MCAP metadata record ``boiler_ctrl.signature`` holding the message count, the
chain and the signature of both. The audit recomputes the chain from what is stored and checks
every signature with the public key: anything altered, removed, inserted or reordered breaks the
chain at its first message, whatever was re-hashed; messages after the last signature (a crash)
are unsigned: a gap when no more than a crash can leave (``audit.signatures``). Keys are PEM files (``boiler-ctrl keygen``); the private one stays with the
controller, the public one goes to whoever audits.
"""

from __future__ import annotations

import hashlib
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

from boiler_ctrl.core.errors import RecordingError
from boiler_ctrl.io.mcap_scan import ScannedMessage, ScannedMetadata

SIGNATURE_RECORD = "boiler_ctrl.signature"
CHAIN_SCHEMA = b"boiler_ctrl.chain/1"


def chain_start(attachments: Mapping[str, bytes]) -> bytes:
    digest = hashlib.sha256(CHAIN_SCHEMA)
    for name in sorted(attachments):
        digest.update(name.encode() + b"\0" + hashlib.sha256(attachments[name]).digest())
    return digest.digest()


def chain_next(chain: bytes, topic: str, msgtype: str, log_time_ns: int, data: bytes) -> bytes:
    head = f"{topic}\0{msgtype}\0".encode() + struct.pack("<Q", log_time_ns)
    return hashlib.sha256(chain + head + hashlib.sha256(data).digest()).digest()


def _signed_bytes(chain: bytes, messages: int) -> bytes:
    return CHAIN_SCHEMA + struct.pack("<Q", messages) + chain


def key_id(public: Ed25519PublicKey) -> str:
    raw = public.public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw)
    return hashlib.sha256(raw).hexdigest()[:16]


class ChainSigner:
    """The recorder's half: extend the chain per message, sign it per flush."""

    def __init__(self, key: Ed25519PrivateKey, attachments: Mapping[str, bytes]) -> None:
        self.key, self.chain, self.messages, self.signed = key, chain_start(attachments), 0, 0
        self.key_id = key_id(key.public_key())

    def add(self, topic: str, msgtype: str, log_time_ns: int, data: bytes) -> None:
        self.chain = chain_next(self.chain, topic, msgtype, log_time_ns, data)
        self.messages += 1

    def record(self) -> dict[str, str] | None:
        """The signature record for what was added since the last one (None: nothing new)."""
        if self.messages == self.signed:
            return None
        self.signed = self.messages
        signature = self.key.sign(_signed_bytes(self.chain, self.messages))
        return {
            "messages": str(self.messages),
            "chain": self.chain.hex(),
            "signature": signature.hex(),
            "key": self.key_id,
        }


@dataclass(frozen=True)
class Verification:
    signed: int  # messages covered by a valid signature
    messages: int
    problem: str  # the first thing wrong; empty when every signature holds


class ChainVerifier:
    """The auditor's half, one message at a time: recompute a file's chain and check each
    signature record against it as it comes (in bounded memory)."""

    def __init__(self, attachments: Mapping[str, bytes], public: Ed25519PublicKey) -> None:
        self.public, self.chain, self.messages, self.signed = public, chain_start(attachments), 0, 0

    def add(self, topic: str, msgtype: str, log_time_ns: int, data: bytes) -> None:
        self.chain = chain_next(self.chain, topic, msgtype, log_time_ns, data)
        self.messages += 1

    def check(self, record: ScannedMetadata) -> str:
        """What is wrong with this signature record ("" when it signs every message so far)."""
        try:
            count, stated = int(record.values["messages"]), bytes.fromhex(record.values["chain"])
            signature = bytes.fromhex(record.values["signature"])
        except (KeyError, ValueError) as err:
            return f"a signature record is malformed ({err})"
        if count != self.messages or record.after_messages != count:
            return f"a signature record for {count} messages stands after {record.after_messages}"
        try:
            self.public.verify(signature, _signed_bytes(stated, count))
        except InvalidSignature:
            return f"the signature over the first {count} messages is not the key's"
        if stated != self.chain:
            return f"the messages before number {count} are not the ones signed"
        self.signed = count
        return ""


def verify(
    messages: Sequence[ScannedMessage],
    records: Sequence[ScannedMetadata],
    attachments: Mapping[str, bytes],
    public: Ed25519PublicKey,
) -> Verification:
    """Recompute a file's chain and check each signature record against it (the file in lists:
    the audit uses :class:`ChainVerifier` as it reads)."""
    signatures = [r for r in records if r.name == SIGNATURE_RECORD]
    if not signatures:
        return Verification(0, len(messages), "not signed")
    verifier = ChainVerifier(attachments, public)
    done = 0
    for record in signatures:
        for m in messages[done : record.after_messages]:
            verifier.add(m.topic, m.schema, m.log_time_ns, m.data)
        done = max(done, record.after_messages)
        problem = verifier.check(record)
        if problem:
            return Verification(verifier.signed, len(messages), problem)
    return Verification(verifier.signed, len(messages), "")


def load_private_key(path: str | Path) -> Ed25519PrivateKey:
    key = _load(path, private=True)
    assert isinstance(key, Ed25519PrivateKey)
    return key


def load_public_key(path: str | Path) -> Ed25519PublicKey:
    key = _load(path, private=False)
    assert isinstance(key, Ed25519PublicKey)
    return key


def _load(path: str | Path, *, private: bool) -> Ed25519PrivateKey | Ed25519PublicKey:
    what = "private" if private else "public"
    if not Path(path).is_file():
        raise RecordingError(f"{path}: no such file" if not Path(path).exists() else f"{path}: not a file")
    try:
        data = Path(path).read_bytes()
        if private and b"PUBLIC KEY-----" in data:
            raise RecordingError(f"{path}: a public key; the private half (the .pem without .pub) is needed here")
        key = (
            serialization.load_pem_private_key(data, password=None)
            if private
            else serialization.load_pem_public_key(data)
        )
    except (OSError, ValueError, TypeError) as err:
        raise RecordingError(f"{path}: not an ed25519 {what} key in PEM form ({type(err).__name__})") from err
    wanted = Ed25519PrivateKey if private else Ed25519PublicKey
    if not isinstance(key, wanted):
        raise RecordingError(f"{path}: the {what} key is not ed25519")
    return key


def generate_keys(out: Path, name: str = "recording_key") -> tuple[Path, Path]:
    """A new key pair: ``out/NAME.pem`` (private, mode 600) and ``out/NAME.pub.pem``."""
    out.mkdir(parents=True, exist_ok=True)
    private_path, public_path = out / f"{name}.pem", out / f"{name}.pub.pem"
    if private_path.exists() or public_path.exists():
        raise RecordingError(f"{out}: a key pair exists already; keys are never overwritten")
    key = Ed25519PrivateKey.generate()
    private_path.write_bytes(
        key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption())
    )
    private_path.chmod(0o600)
    public_path.write_bytes(
        key.public_key().public_bytes(serialization.Encoding.PEM, serialization.PublicFormat.SubjectPublicKeyInfo)
    )
    return private_path, public_path
