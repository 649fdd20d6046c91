from __future__ import annotations

from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

from boiler_ctrl.core.command_auth import CommandFields, CommandSigner, CommandVerifier
from boiler_ctrl.core.reasons import ReasonCode

NAMES = ("coal_feed_01_tph", "air_throttle_01_pct")


def _signed(signer: CommandSigner, values=(10.0, 50.0), answers=1000, heartbeat=1, wall=5, namespace="/unit2"):  # type: ignore[no-untyped-def]
    sequence = signer.next_sequence(wall)
    fields = CommandFields(namespace, NAMES, tuple(values), answers, heartbeat, 2, sequence)
    return dict(
        names=NAMES, values=values, answers_ns=answers, heartbeat=heartbeat, mode=2, sequence=sequence
    ), signer.sign(fields)


def test_a_signed_command_passes_once_and_in_order_only():
    key = Ed25519PrivateKey.generate()
    signer, verifier = CommandSigner(key), CommandVerifier(key.public_key(), "/unit2")
    first, first_sig = _signed(signer, heartbeat=1)
    second, second_sig = _signed(signer, heartbeat=2)
    assert verifier.verify(**first, signature=first_sig).code is ReasonCode.FORWARDED
    assert verifier.verify(**second, signature=second_sig).code is ReasonCode.FORWARDED
    # a copy of either is a replay, whichever it is
    assert verifier.verify(**second, signature=second_sig).code is ReasonCode.COMMAND_REPLAYED
    assert verifier.verify(**first, signature=first_sig).code is ReasonCode.COMMAND_REPLAYED
    # one signed before the last seen, never seen here: out of order
    late_signer = CommandSigner(key)
    older, older_sig = _signed(late_signer, heartbeat=3, wall=1)
    assert verifier.verify(**older, signature=older_sig).code is ReasonCode.COMMAND_OUT_OF_ORDER


def test_unsigned_altered_other_key_and_other_unit_are_refused():
    key = Ed25519PrivateKey.generate()
    signer, verifier = CommandSigner(key), CommandVerifier(key.public_key(), "/unit2")
    command, signature = _signed(signer)
    assert verifier.verify(**command, signature=b"").code is ReasonCode.COMMAND_UNSIGNED
    altered = {**command, "values": (20.0, 50.0)}  # feeder 1 +10 t/h, the signature kept
    assert verifier.verify(**altered, signature=signature).code is ReasonCode.SIGNATURE_INVALID
    other_scan = {**command, "answers_ns": 2000}
    assert verifier.verify(**other_scan, signature=signature).code is ReasonCode.SIGNATURE_INVALID
    stranger = CommandSigner(Ed25519PrivateKey.generate())
    forged, forged_sig = _signed(stranger)
    assert verifier.verify(**forged, signature=forged_sig).code is ReasonCode.SIGNATURE_INVALID
    for_unit1, unit1_sig = _signed(signer, namespace="/unit1")
    assert verifier.verify(**for_unit1, signature=unit1_sig).code is ReasonCode.SIGNATURE_INVALID
    assert verifier.verify(**command, signature=signature).ok  # the real one still passes


def test_the_sequence_rises_across_a_restart_from_the_wall_clock():
    key = Ed25519PrivateKey.generate()
    before = CommandSigner(key)
    sequences = [before.next_sequence(1_000 + i // 10) for i in range(30)]  # several per clock tick
    assert sequences == sorted(set(sequences))
    restarted = CommandSigner(key)  # a new process: seeded from the wall clock, later than the last
    assert restarted.next_sequence(2_000) > sequences[-1]
