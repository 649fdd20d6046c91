"""Frames from tags that arrive one by one: one scan per frame, whatever the order and timing."""

from __future__ import annotations

import math

import numpy as np

from boiler_ctrl.core.assembly import FrameAssembler, TagQuality

TICK = 432 * 10**9
T0 = 1_767_225_600 * 10**9


def clocked(n: int = 4, settle_s: float = 5.0, startup_timeout_s: float = 10_000.0) -> FrameAssembler:
    return FrameAssembler(n, use_clock=True, settle_s=settle_s, startup_timeout_s=startup_timeout_s)


def scan(assembler: FrameAssembler, k: int, tags: list[int], wall: float = 0.0) -> list:
    """Clock edge of scan k, then the given tags with the value k*10 + tag."""
    out = assembler.on_clock(T0 + k * TICK, wall)
    for i in tags:
        out += assembler.on_tag(i, k * 10.0 + i, T0 + k * TICK, wall)
    return out


def test_a_complete_scan_goes_out_when_its_last_tag_arrives():
    a = clocked()
    assert scan(a, 0, [2, 0, 1]) == []
    (frame,) = a.on_tag(3, 3.0, T0, 0.0)
    assert frame.stamp_ns == T0 and frame.complete and frame.reason == "every tag arrived"
    assert frame.values.tolist() == [0.0, 1.0, 2.0, 3.0] and frame.age_s.tolist() == [0.0] * 4


def test_joining_mid_scan_gives_no_frame_until_a_whole_scan_came():
    a = clocked()
    assert scan(a, 0, [2, 3]) == []  # the first half of scan 0 was lost
    frames = scan(a, 1, [0, 1, 2, 3])
    assert len(frames) == 1 and frames[0].stamp_ns == T0 + TICK
    assert frames[0].values.tolist() == [10.0, 11.0, 12.0, 13.0]  # nothing of scan 0
    assert a.dropped_at_startup == 1


def test_tags_before_the_first_clock_start_no_start_up_timeout():
    """Under sim time the node's clock reads 0 until the first /clock; tags that race it (DDS
    keeps no order across topics, more so on a busy machine) must not start the start-up timeout
    at plant time 0, which made the first partial scan go out with tags never received."""
    a = clocked(startup_timeout_s=1_000.0)
    assert a.on_tag(2, 2.0, 0, 0.0) == []  # before any clock edge: sim time still 0
    assert scan(a, 0, [3]) == []  # joined mid-scan: tags 0 and 1 of scan 0 never came
    frames = scan(a, 1, [0, 1, 2, 3])
    assert len(frames) == 1 and frames[0].stamp_ns == T0 + TICK and frames[0].complete, frames


def test_a_tag_that_stops_is_stale_with_its_age_and_its_last_value():
    a = clocked()
    scan(a, 0, [0, 1, 2, 3])
    assert scan(a, 1, [0, 1, 3]) == []
    frames = scan(a, 2, [0, 1, 3])  # the edge of scan 2 ends scan 1
    assert [f.stamp_ns for f in frames] == [T0 + TICK]
    one = frames[0]
    assert one.quality.tolist() == [0, 0, TagQuality.STALE, 0] and one.values[2] == 2.0 and one.age_s[2] == 432.0
    (two,) = scan(a, 3, [])
    assert two.stamp_ns == T0 + 2 * TICK and two.values.tolist() == [20.0, 21.0, 2.0, 23.0] and two.age_s[2] == 864.0


def test_a_value_that_comes_after_its_scan_went_out_is_never_fresh_in_a_later_scan():
    a = clocked(settle_s=1.0)
    scan(a, 0, [0, 1, 2, 3])
    scan(a, 1, [0, 1, 2], wall=10.0)
    (late_scan,) = a.on_timer(T0 + TICK, 11.5)  # settle time passed: scan 1 out without tag 3
    assert late_scan.quality[3] == TagQuality.STALE
    assert a.on_tag(3, 13.0, T0 + TICK, 11.6) == []  # tag 3 of scan 1, late
    (two,) = scan(a, 2, [0, 1, 2]) + a.on_timer(T0 + 2 * TICK, 100.0)
    assert two.quality[3] == TagQuality.STALE and two.values[3] == 13.0 and two.age_s[3] == 432.0


def test_never_received_tags_are_missing_after_the_start_up_timeout():
    a = clocked(startup_timeout_s=600.0)
    assert scan(a, 0, [0, 1, 2]) == []  # 432 s after the first message: still waiting for tag 3
    (frame,) = scan(a, 1, [0, 1, 2]) + scan(a, 2, [])  # 864 s: out, with tag 3 missing
    assert frame.stamp_ns == T0 + TICK and frame.quality[3] == TagQuality.MISSING
    assert math.isnan(frame.values[3]) and math.isnan(frame.age_s[3])


def test_the_current_scan_follows_the_clock_before_any_tag():
    a = clocked()
    scan(a, 0, [0, 1, 2, 3])
    a.on_clock(T0 + TICK, 0.0)
    assert a.current_scan_ns == T0 + TICK  # a command for scan 0 is now late


def test_a_clock_that_does_not_move_forward_is_no_edge():
    a = clocked()
    scan(a, 0, [0, 1])
    assert a.on_clock(T0, 0.0) == [] and a.on_clock(T0 - TICK, 0.0) == []
    assert a.scan_ns == T0


def test_a_jump_back_the_clock_guard_confirmed_is_an_edge():
    """A DCS side restarted at an earlier time: once its clock is confirmed (core.plant_clock), the
    scans follow it; without that the bridge would wait for the old time to come round again."""
    a = clocked()
    for k in range(3):
        scan(a, k, [0, 1, 2, 3])
    earlier = T0 - 40 * 86400 * 10**9
    assert a.on_clock(earlier, 0.0) == []  # not confirmed: no edge
    assert a.on_clock(earlier, 0.0, jumped=True) == []
    out = [f for i in range(4) for f in a.on_tag(i, float(i), earlier, 0.0)]
    assert [f.stamp_ns for f in out] == [earlier] and out[0].complete


def test_without_a_clock_a_tag_arriving_again_begins_the_next_scan():
    a = FrameAssembler(3, use_clock=False, settle_s=5.0, startup_timeout_s=0.0)
    out = []
    for t, (i, v) in enumerate([(0, 1.0), (1, 2.0), (0, 3.0), (1, 4.0), (2, 5.0)]):
        out += a.on_tag(i, v, T0 + t * 10**9, float(t))
    first, second = out
    assert first.stamp_ns == T0 and first.quality.tolist() == [0, 0, TagQuality.MISSING]
    assert second.stamp_ns == T0 + 2 * 10**9 and second.complete
    assert np.array_equal(second.values, [3.0, 4.0, 5.0])
