"""The plant clock guard: which /clock edges a node under sim time takes."""

from __future__ import annotations

import pytest

from boiler_ctrl.core.errors import ConfigError
from boiler_ctrl.core.plant_clock import ClockGuard

S = 10**9
TICK = 432 * S
LEAD = 1296 * S
DAY = 86400 * S
T0 = 1_767_225_600 * S


def running(ticks: int = 3) -> ClockGuard:
    """A guard that has followed a plant for ``ticks`` scans (edge, then its frame)."""
    guard = ClockGuard(LEAD)
    for k in range(ticks):
        assert guard.edge(T0 + k * TICK) is None
        assert guard.frame(T0 + k * TICK) is None
    return guard


def test_before_any_frame_every_edge_is_taken():
    guard = ClockGuard(LEAD)
    assert guard.edge(T0 + 10 * DAY) is None
    assert guard.edge(T0) is None
    assert guard.clock_ns == T0


def test_a_far_edge_is_refused_and_the_genuine_clock_goes_on():
    guard = running()
    now = guard.clock_ns
    assert now is not None
    refusal = guard.edge(now + 10 * DAY)
    assert refusal is not None and refusal.from_clock_ns == 10 * DAY
    assert guard.clock_ns == now
    assert guard.edge(now + TICK) is None and guard.clock_ns == now + TICK
    assert guard.frame(now + TICK) is None  # the genuine frame confirms nothing forged
    behind = guard.edge(now - 10 * DAY)
    assert behind is not None and behind.from_clock_ns == -10 * DAY - TICK
    assert guard.refused == 2


def test_a_forger_interleaved_with_the_genuine_clock_is_never_taken():
    guard = running()
    for k in range(3, 30):
        assert guard.edge(T0 + k * TICK + 10 * DAY) is not None  # the forger's, right after each genuine edge
        assert guard.edge(T0 + (k + 1) * TICK) is None
        assert guard.frame(T0 + (k + 1) * TICK) is None
        assert guard.clock_ns == T0 + (k + 1) * TICK


def test_a_gap_in_a_replay_is_taken_when_its_frame_comes():
    guard = running()
    later = T0 + 2 * TICK + 3 * DAY
    assert guard.edge(later) is not None
    assert guard.frame(later) == later and guard.clock_ns == later
    assert guard.edge(later + TICK) is None


def test_a_gap_whose_frame_came_first_is_taken_with_its_edge():
    guard = running()
    later = T0 + 2 * TICK + 3 * DAY
    assert guard.frame(later) is None  # (the node then refuses that frame as ahead of its clock)
    assert guard.edge(later) is None and guard.clock_ns == later


def test_a_clock_that_restarted_elsewhere_is_taken_at_its_second_edge():
    """The DCS bridge makes frames from the clock: nothing but the clock itself can confirm it."""
    guard = running()
    restarted = T0 - 40 * DAY
    assert guard.edge(restarted) is not None
    assert guard.edge(restarted + TICK) is None and guard.clock_ns == restarted + TICK
    # a repeat of the same edge, or one going back, continues nothing
    assert guard.edge(restarted + 20 * DAY) is not None
    assert guard.edge(restarted + 20 * DAY) is not None
    assert guard.edge(restarted + 20 * DAY - TICK) is not None


def test_the_tolerance_must_be_positive():
    with pytest.raises(ConfigError, match="max_age_s"):
        ClockGuard(0)
