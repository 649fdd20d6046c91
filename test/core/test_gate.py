from __future__ import annotations

import numpy as np

from boiler_ctrl.core.gate import Mode, SetpointGate


def _gate(catalog, mode=Mode.ON):  # type: ignore[no-untyped-def]
    return SetpointGate(catalog, catalog.max_move_per_tick, mode)


def _inside(catalog):  # type: ignore[no-untyped-def]
    return (catalog.controllable_lower + catalog.controllable_upper) / 2


def test_only_mode_on_publishes_and_the_heartbeat_counts(catalog):
    u = _inside(catalog)
    for mode, expected in ((Mode.OFF, "mode OFF"), (Mode.ADVISORY, "advisory")):
        decision = _gate(catalog, mode).decide(u, True, "", 10, 10, u)
        assert not decision.publish and expected in decision.reason
    gate = _gate(catalog)
    first = gate.decide(u, True, "", 10, 10, u)
    second = gate.decide(u, True, "", 11, 11, u)
    assert first.publish and second.publish and (first.heartbeat, second.heartbeat) == (1, 2)


def test_out_of_bounds_or_too_big_a_move_is_never_published(catalog):
    gate = _gate(catalog)
    u = _inside(catalog)
    beyond = u.copy()
    beyond[0] = catalog.controllable_upper[0] + 0.01
    decision = gate.decide(beyond, True, "", 1, 1, beyond)
    assert not decision.publish and "coal_feed_01_tph" in decision.reason and "outside" in decision.reason
    jump = u.copy()
    jump[13] += catalog.max_move_per_tick[13] * 1.01
    decision = gate.decide(jump, True, "", 1, 1, u)
    assert not decision.publish and "air_throttle_02_pct moves" in decision.reason
    assert gate.heartbeat == 0


def test_late_or_rejected_solutions_are_refused_with_reason(catalog):
    gate = _gate(catalog)
    u = _inside(catalog)
    assert gate.decide(u, True, "", 5, 6, u).reason == "late: the solution answers an older frame than the latest"
    assert (
        "optimizer fallback: OSQP: maximum iterations"
        in gate.decide(u, False, "OSQP: maximum iterations", 6, 6, u).reason
    )


def test_hold_is_entered_not_requested_and_resumes(catalog):
    gate = _gate(catalog)
    accepted, message = gate.request_mode(Mode.HOLD)
    assert not accepted and "cannot be requested" in message
    gate.shed("o2_left_pct bad for 3 reads")
    u = _inside(catalog)
    decision = gate.decide(u, True, "", 1, 1, u)
    assert not decision.publish and decision.mode is Mode.HOLD and "o2_left_pct" in decision.reason
    gate.resume()
    assert gate.decide(u, True, "", 2, 2, u).publish


def test_values_of_wrong_length_or_nan_are_refused(catalog):
    gate = _gate(catalog)
    u = _inside(catalog)
    assert "wrong length or non-finite" in gate.decide(u[:-1], True, "", 1, 1, u).reason
    bad = u.copy()
    bad[3] = np.nan
    assert "non-finite" in gate.decide(bad, True, "", 1, 1, u).reason


def test_identify_commands_like_on_and_a_hold_returns_to_it(catalog):
    gate = _gate(catalog, Mode.IDENTIFY)
    u = (catalog.controllable_lower + catalog.controllable_upper) / 2
    assert gate.decide(u, True, "", 10, 10, u).publish
    gate.shed("o2_left_pct bad for 3 reads")
    assert gate.mode is Mode.HOLD and not gate.decide(u, True, "", 20, 20, u).publish
    assert not gate.request_mode(Mode.ON)[0]  # HOLD ends by itself, into the mode asked for last
    gate.resume()
    assert gate.mode is Mode.ON
    gate.request_mode(Mode.IDENTIFY)
    gate.shed("again")
    gate.resume()
    assert gate.mode is Mode.IDENTIFY
