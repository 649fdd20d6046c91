"""Signed links: what a prediction's or solution's signature covers, that a recording's copy of a
message verifies as the sent one did, and that nothing changed, re-used or unsigned verifies."""

from __future__ import annotations

import dataclasses
import re
from typing import Any

import numpy as np
import pytest
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

from boiler_ctrl.core.link_auth import LINKS, WORD_SCANS, Kind, LinkSigner, LinkVerdict, LinkVerifier, RefusalTally
from boiler_ctrl.core.paths import msg_defs_dirs
from boiler_ctrl.io.msgtypes import typestore

UNSIGNED = {"header", "signature"}  # when it was sent, and the signature itself


def msg_fields(name: str) -> list[str]:
    """The field names of ``msg_defs/msg/NAME.msg`` in order (constants and comments left out)."""
    text = (msg_defs_dirs()[0] / "msg" / f"{name}.msg").read_text()
    fields = []
    for line in text.splitlines():
        declaration = line.split("#", 1)[0].strip()
        if declaration and "=" not in declaration:
            fields.append(re.split(r"\s+", declaration)[1])
    return fields


@pytest.mark.parametrize("name", sorted(LINKS))
def test_every_field_but_header_and_signature_is_signed(name):
    """A field added to the message and not to its link would travel unsigned: kept as a test."""
    assert [f for f, _ in LINKS[name].fields] == [f for f in msg_fields(name) if f not in UNSIGNED]


def _value(kind: Kind, store: Any, i: int) -> Any:
    return {
        Kind.TIME: store.types["builtin_interfaces/msg/Time"](sec=1_700_000_000 + i, nanosec=432 + i),
        Kind.TEXT: f"text {i}",
        Kind.TEXTS: [f"name_{i}", f"name_{i + 1}"],
        Kind.FLOATS: np.array([0.5 + i, -2.25, 1e-9]),
        Kind.FLOAT: 0.125 + i,
        Kind.INT: i + 1,
        Kind.BOOL: True,
    }[kind]


def sign(signer: LinkSigner, msg: Any) -> None:
    msg.signature = np.frombuffer(signer.signature(msg), dtype=np.uint8)


def _message(name: str) -> tuple[Any, Any, str]:
    store = typestore()
    typename = f"boiler_ctrl_msgs/msg/{name}"
    header = store.types["std_msgs/msg/Header"](
        stamp=store.types["builtin_interfaces/msg/Time"](sec=5, nanosec=6), frame_id="optimizer pid 1"
    )
    values = {f: _value(kind, store, i) for i, (f, kind) in enumerate(LINKS[name].fields)}
    msg = store.types[typename](header=header, **values, signature=np.array([], dtype=np.uint8))
    return msg, store, typename


def _changed(kind: Kind, value: Any, store: Any) -> Any:
    if kind is Kind.TIME:
        return store.types["builtin_interfaces/msg/Time"](sec=value.sec, nanosec=value.nanosec + 1)
    if kind is Kind.TEXTS:
        return [*value[:-1], value[-1] + "x"]
    if kind is Kind.FLOATS:
        return np.append(value[:-1], np.nextafter(value[-1], 1.0))
    if kind is Kind.BOOL:
        return not value
    return value + ("x" if kind is Kind.TEXT else 1)


@pytest.mark.parametrize("name", sorted(LINKS))
def test_a_recorded_copy_verifies_and_any_changed_field_does_not(name):
    key = Ed25519PrivateKey.generate()
    msg, store, typename = _message(name)
    sign(LinkSigner(key, "/unit3"), msg)
    verifier = LinkVerifier(key.public_key(), "/unit3")
    recorded = store.deserialize_cdr(store.serialize_cdr(msg, typename), typename)
    assert verifier.verify(recorded).ok
    moved_header = dataclasses.replace(recorded, header=dataclasses.replace(recorded.header, frame_id="another"))
    assert verifier.verify(moved_header).ok  # when and by which instance it was sent is not what it says
    for field, kind in LINKS[name].fields:
        changed = dataclasses.replace(recorded, **{field: _changed(kind, getattr(recorded, field), store)})
        verdict = verifier.verify(changed)
        assert not verdict.ok and "is not signed by key" in verdict.detail, field


@pytest.mark.parametrize("name", sorted(LINKS))
def test_unsigned_another_key_or_another_unit_does_not_verify(name):
    key = Ed25519PrivateKey.generate()
    msg, _, _ = _message(name)
    unsigned = LinkVerifier(key.public_key(), "/unit3").verify(msg)
    assert not unsigned.ok and unsigned.detail.endswith("is not signed")
    sign(LinkSigner(Ed25519PrivateKey.generate(), "/unit3"), msg)
    assert not LinkVerifier(key.public_key(), "/unit3").verify(msg).ok
    sign(LinkSigner(key, "/unit3"), msg)
    assert not LinkVerifier(key.public_key(), "/unit4").verify(msg).ok  # one unit's answer is not another's
    assert LinkVerifier(key.public_key(), "/unit3").verify(msg).ok


def _refused(scan_ns: int) -> LinkVerdict:
    return LinkVerdict(False, scan_ns, f"a solution for {scan_ns} is not signed")


def test_refusals_are_said_at_once_then_tallied_while_a_flood_lasts():
    tally = RefusalTally(every_s=1.0)
    first = tally.refused(_refused(5), now_s=10.0)
    assert first is not None and (first.refused, first.total, first.scans_ns) == (1, 1, (5,))
    for k in range(200):  # a flood within the second: nothing said
        assert tally.refused(_refused(5 + k % 3), now_s=10.0 + k / 1000) is None
    assert tally.due(10.5) is None
    word = tally.due(11.0)
    assert word is not None and (word.refused, word.total, word.scans_ns, word.span_ns) == (200, 201, (5, 6, 7), (5, 7))
    assert tally.due(20.0) is None  # nothing pending: nothing to say


def test_a_flood_over_many_scans_gives_their_range_and_a_node_going_down_says_what_is_left():
    tally = RefusalTally(every_s=1.0)
    tally.refused(_refused(0), now_s=0.0)
    for scan in range(1, WORD_SCANS + 10):
        tally.refused(_refused(scan * 7), now_s=0.5)
    word = tally.flush(0.6)
    assert word is not None and word.scans_ns == () and word.span_ns == (7, (WORD_SCANS + 9) * 7)
    assert word.refused == WORD_SCANS + 9 and tally.flush(0.7) is None
