from __future__ import annotations

import numpy as np

from boiler_ctrl.core.config import load_config
from boiler_ctrl.core.gate import GateInput, Mode, Readback, SetpointGate
from boiler_ctrl.core.reasons import ReasonCode
from boiler_ctrl.core.setup import limits_of
from boiler_ctrl.core.validation import InputState


def _gate(catalog, mode=Mode.ON):  # type: ignore[no-untyped-def]
    return SetpointGate(limits_of(catalog, load_config(catalog)), catalog.tick_s, mode)


def _inside(catalog):  # type: ignore[no-untyped-def]
    return (catalog.controllable_lower + catalog.controllable_upper) / 2


def _tick(values, stamp, u_now, *, latest=None, accepted=True, code=ReasonCode.OPTIMUM, reason="", **more):  # type: ignore[no-untyped-def]
    latest = stamp if latest is None else latest
    return GateInput(stamp, values, accepted, code, reason, latest, u_now, **more)


def test_only_the_commanding_modes_publish_and_the_heartbeat_counts(catalog):
    u = _inside(catalog)
    for mode, expected in ((Mode.OFF, ReasonCode.MODE_OFF), (Mode.ADVISORY, ReasonCode.ADVISORY)):
        decision = _gate(catalog, mode).decide(_tick(u, 10, u))
        assert not decision.publish and decision.code is expected
    gate = _gate(catalog)
    first, second = gate.decide(_tick(u, 10, u)), gate.decide(_tick(u, 11, u))
    assert first.publish and second.publish and (first.heartbeat, second.heartbeat) == (1, 2)
    assert first.code is ReasonCode.COMMANDED


def test_out_of_bounds_or_too_big_a_move_is_never_published(catalog):
    gate = _gate(catalog)
    u = _inside(catalog)
    beyond = u.copy()
    beyond[0] = catalog.controllable_upper[0] + 0.01
    decision = gate.decide(_tick(beyond, 1, beyond))
    assert not decision.publish and decision.code is ReasonCode.FINAL_CHECK_FAILED
    assert "coal_feed_01_tph" in decision.reason  # the prose names the controllable
    jump = u.copy()
    jump[13] += catalog.max_move_per_tick[13] * 1.01
    decision = gate.decide(_tick(jump, 1, u))
    assert not decision.publish and decision.code is ReasonCode.FINAL_CHECK_FAILED
    assert "air_throttle_02_pct" in decision.reason
    assert gate.heartbeat == 0


def test_late_or_rejected_solutions_are_refused_with_their_code(catalog):
    gate = _gate(catalog)
    u = _inside(catalog)
    assert gate.decide(_tick(u, 5, u, latest=6)).code is ReasonCode.LATE_OLDER_FRAME
    moved_on = Readback(7, u.copy())
    assert gate.decide(_tick(u, 6, u, readback=moved_on)).code is ReasonCode.LATE_PLANT_MOVED_ON
    fallback = gate.decide(_tick(u, 6, u, accepted=False, code=ReasonCode.MAX_ITER, reason="OSQP gave up"))
    assert fallback.code is ReasonCode.FALLBACK and "OSQP gave up" in fallback.reason
    assert gate.decide(_tick(u, 8, None)).code is ReasonCode.NO_FRAME_SEEN


def test_a_test_move_outside_mode_identify_is_refused(catalog):
    """The optimizer superimposes test moves on what a mode message says: one that was not the
    setpoint node's must not excite the plant in mode ON (nor show as advice)."""
    u = _inside(catalog)
    for mode in (Mode.ON, Mode.ADVISORY):
        refused = _gate(catalog, mode).decide(_tick(u, 6, u, test_move=True))
        assert refused.code is ReasonCode.TEST_MOVE_OUT_OF_MODE and not refused.publish
    assert _gate(catalog, Mode.IDENTIFY).decide(_tick(u, 6, u, test_move=True)).code is ReasonCode.COMMANDED


def test_a_solution_for_a_frame_not_yet_seen_is_not_checked_against_an_older_one(catalog):
    """The solution crossed its frame on the way (two topics): the controllables the gate holds
    are an older frame's, so a move that is inside its limit from the frame it answers would be
    judged from the wrong place."""
    gate = _gate(catalog)
    u = _inside(catalog)
    decision = gate.decide(_tick(u, 9, u, latest=8))
    assert not decision.publish and decision.code is ReasonCode.NO_FRAME_SEEN
    assert "has not arrived" in decision.reason and gate.heartbeat == 0


def test_hold_is_entered_not_requested_and_resumes(catalog):
    gate = _gate(catalog)
    accepted, message = gate.request_mode(Mode.HOLD)
    assert not accepted and "cannot be requested" in message
    u = _inside(catalog)
    shed = gate.decide(_tick(u, 1, u, input_state=InputState.SHED, reason="o2_left_pct bad for 3 reads"))
    assert not shed.publish and shed.mode is Mode.HOLD and shed.code is ReasonCode.HOLD
    assert gate.hold_code is ReasonCode.INPUT_SHED and "o2_left_pct" in shed.reason
    degraded = gate.decide(_tick(u, 2, u, input_state=InputState.DEGRADED))
    assert degraded.mode is Mode.HOLD  # only a good input resumes
    assert gate.decide(_tick(u, 3, u)).publish


def test_values_of_wrong_length_or_nan_are_refused(catalog):
    gate = _gate(catalog)
    u = _inside(catalog)
    short = gate.decide(_tick(u[:-1], 1, u))
    assert short.code is ReasonCode.FINAL_CHECK_FAILED and "non-finite" in short.reason
    bad = u.copy()
    bad[3] = np.nan
    assert gate.decide(_tick(bad, 2, u)).code is ReasonCode.FINAL_CHECK_FAILED


def test_identify_commands_like_on_and_a_hold_returns_to_it(catalog):
    gate = _gate(catalog, Mode.IDENTIFY)
    u = _inside(catalog)
    assert gate.decide(_tick(u, 10, u)).publish
    gate.shed(ReasonCode.INPUT_SHED, "o2_left_pct bad for 3 reads")
    assert gate.mode is Mode.HOLD and not gate.decide(_tick(u, 20, u, input_state=InputState.SHED)).publish
    assert not gate.request_mode(Mode.ON)[0]  # HOLD ends by itself, into the mode asked for last
    gate.resume()
    assert gate.mode is Mode.ON
    gate.request_mode(Mode.IDENTIFY)
    gate.shed(ReasonCode.INPUT_SHED, "again")
    gate.resume()
    assert gate.mode is Mode.IDENTIFY


def test_every_reason_code_has_its_words():
    assert all(code.text for code in ReasonCode)


def test_an_observed_cause_holds_says_why_by_code_and_clears(catalog):
    from boiler_ctrl.core.health import Health, HoldCause

    gate = _gate(catalog)
    u = _inside(catalog)
    intruder = HoldCause(ReasonCode.FOREIGN_PUBLISHER, "controller/setpoint: /intruder publishes there")
    gate.follow_health(Health((intruder,)))
    held = gate.decide(_tick(u, 1, u))
    assert gate.mode is Mode.HOLD and not held.publish
    assert held.code is ReasonCode.FOREIGN_PUBLISHER and "/intruder" in held.reason
    assert held.reason.startswith("HOLD: ")
    assert not gate.request_mode(Mode.ON)[0]  # it ends when the cause does, not on request
    # a bad input and an observed cause together: HOLD until both are gone, the input named first
    shed = gate.decide(_tick(u, 2, u, input_state=InputState.SHED, reason="o2_left_pct bad for 3 reads"))
    assert shed.code is ReasonCode.HOLD and gate.hold_code is ReasonCode.INPUT_SHED
    assert "o2_left_pct" in gate.hold_reason and "/intruder" in gate.hold_reason
    gate.follow_health(Health())
    assert gate.mode is Mode.HOLD  # the input is still bad
    assert gate.decide(_tick(u, 3, u)).publish  # good input, no cause: commanding again


def test_an_observed_cause_in_advisory_changes_no_mode(catalog):
    from boiler_ctrl.core.health import Health, HoldCause

    gate = _gate(catalog, Mode.ADVISORY)
    gate.follow_health(Health((HoldCause(ReasonCode.NO_FRAMES, "no frame for 10 s"),)))
    u = _inside(catalog)
    assert gate.mode is Mode.ADVISORY and gate.decide(_tick(u, 1, u)).code is ReasonCode.ADVISORY


def test_a_solution_that_breaks_what_the_frame_check_found_is_refused(catalog):
    """The sums need the whole frame: the caller's FrameCheck verdict refuses like a bound."""
    gate = _gate(catalog)
    u = _inside(catalog)
    decision = gate.decide(_tick(u, 1, u, frame_check="sum of coal_feeders = 130 outside [123, 123]"))
    assert decision.code is ReasonCode.FINAL_CHECK_FAILED and "coal_feeders" in decision.reason


def test_a_message_with_other_names_or_an_unknown_input_state_is_a_fallback(catalog):
    from types import SimpleNamespace

    from boiler_ctrl.core.gate import solution_input

    u = _inside(catalog)
    good = dict(names=list(catalog.controllables), values=list(u), accepted=True, reason_code=200, reason="optimum")
    for fields, words in (({"names": ["x"] * len(u)}, "names differ"), ({"input_state": 99}, "input state 99")):
        message = SimpleNamespace(**{**good, "input_state": 0, **fields})
        tick = solution_input(catalog.controllables, message, 5, 5, u)
        decision = _gate(catalog).decide(tick)
        assert not decision.publish and decision.code is ReasonCode.FALLBACK and words in decision.reason


def test_a_frame_without_a_controllable_s_value_checks_no_move_so_nothing_goes_out(catalog):
    gate = _gate(catalog)
    u = _inside(catalog)
    blind = u.copy()
    blind[13] = np.nan
    jump = u.copy()
    jump[13] = catalog.controllable_upper[13]  # many move limits from where the plant is
    decision = gate.decide(_tick(jump, 1, blind))
    assert not decision.publish and decision.code is ReasonCode.FINAL_CHECK_FAILED
    assert "air_throttle_02_pct" in decision.reason


def test_one_command_per_scan(catalog):
    """A second solution for a scan already commanded (a copy, or another writer's) is refused."""
    gate = _gate(catalog)
    u = _inside(catalog)
    assert gate.decide(_tick(u, 5, u)).publish
    again = gate.decide(_tick(u, 5, u))
    assert not again.publish and again.code is ReasonCode.ALREADY_COMMANDED and gate.heartbeat == 1
    assert gate.decide(_tick(u, 6, u)).publish


def test_a_command_for_a_scan_the_plant_time_left_behind_ends_no_later_command(catalog):
    """A command answered a frame taken under a forged clock (scan 5000): once the newest frame is
    the plant's again (scan 7), that command does not make every scan before 5000 "commanded
    already"; a copy of a scan at or before the newest frame still is."""
    gate = _gate(catalog)
    u = _inside(catalog)
    assert gate.decide(_tick(u, 5000, u)).publish
    assert gate.decide(_tick(u, 7, u)).publish
    again = gate.decide(_tick(u, 7, u))
    assert not again.publish and again.code is ReasonCode.ALREADY_COMMANDED
