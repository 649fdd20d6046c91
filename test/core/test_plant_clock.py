"""The plant clock guard: which /clock edges a node under sim time takes."""

from __future__ import annotations

import pytest

from boiler_ctrl.core.errors import ConfigError
from boiler_ctrl.core.plant_clock import CONFIRM_EDGES, CONFIRM_WALL_S, MAX_STEP_SCANS, ClockGuard

S = 10**9
TICK = 432 * S
LEAD = 1296 * S
DAY = 86400 * S
T0 = 1_767_225_600 * S


def running(ticks: int = 3) -> ClockGuard:
    """A guard that has followed a plant for ``ticks`` scans (edge, then its frame)."""
    guard = ClockGuard(LEAD, TICK)
    for k in range(ticks):
        assert guard.edge(T0 + k * TICK, 0.0) is None
        assert guard.frame(T0 + k * TICK) is None
    return guard


def test_before_any_frame_every_edge_is_taken():
    guard = ClockGuard(LEAD, TICK)
    assert guard.edge(T0 + 10 * DAY, 0.0) is None
    assert guard.edge(T0, 0.0) is None
    assert guard.clock_ns == T0


def test_a_far_edge_is_refused_and_the_genuine_clock_goes_on():
    guard = running()
    now = guard.clock_ns
    assert now is not None
    refusal = guard.edge(now + 10 * DAY, 0.0)
    assert refusal is not None and refusal.from_clock_ns == 10 * DAY
    assert guard.clock_ns == now
    assert guard.edge(now + TICK, 0.0) is None and guard.clock_ns == now + TICK
    assert guard.frame(now + TICK) is None  # the genuine frame confirms nothing forged
    behind = guard.edge(now - 10 * DAY, 0.0)
    assert behind is not None and behind.from_clock_ns == -10 * DAY - TICK
    assert guard.refused == 2


def test_a_forger_interleaved_with_the_genuine_clock_is_never_taken():
    guard = running()
    for k in range(3, 30):
        assert guard.edge(T0 + k * TICK + 10 * DAY, 0.0) is not None  # the forger's, right after each genuine edge
        assert guard.edge(T0 + k * TICK, 0.0) is None
        assert guard.frame(T0 + k * TICK) is None
        assert guard.clock_ns == T0 + k * TICK


def test_a_gap_in_a_replay_is_taken_when_its_frame_comes():
    guard = running()
    later = T0 + 2 * TICK + 3 * DAY
    assert guard.edge(later, 0.0) is not None
    assert guard.frame(later) == later and guard.clock_ns == later
    assert guard.edge(later + TICK, 0.0) is None


def test_a_gap_whose_frame_came_first_is_taken_with_its_edge():
    guard = running()
    later = T0 + 2 * TICK + 3 * DAY
    assert guard.frame(later) is None  # (the node then refuses that frame as ahead of its clock)
    assert guard.edge(later, 0.0) is None and guard.clock_ns == later


def test_a_clock_that_restarted_elsewhere_is_taken_once_it_has_run_for_a_while():
    """The DCS bridge makes frames from the clock: only the clock itself can confirm a jump of it,
    by running on from it (CONFIRM_EDGES edges over CONFIRM_WALL_S wall seconds) with no edge
    near the old clock among them."""
    guard = running()
    restarted = T0 - 40 * DAY
    wall = 100.0
    for k in range(CONFIRM_EDGES + 2):
        wall += CONFIRM_WALL_S / 2
        verdict = guard.edge(restarted + k * TICK, wall)
        if verdict is None:
            break
    assert guard.clock_ns == restarted + k * TICK and guard.jumped
    assert k == CONFIRM_EDGES - 1  # the third edge, two wall seconds after the first
    assert guard.edge(restarted + (k + 1) * TICK, wall + 0.1) is None and not guard.jumped


def test_a_forger_that_confirms_itself_at_once_is_not_taken():
    """Two or more forged edges in a row, milliseconds apart (a reviewer's attack: the pair made
    the bridge's scans stop for ten days of plant time)."""
    guard = running()
    now = guard.clock_ns
    assert now is not None
    forged = now + 10 * DAY
    for k in range(10):
        assert guard.edge(forged + k * S, 50.0 + k * 0.003) is not None
    assert guard.clock_ns == now
    # a genuine edge between forged runs clears what was pending: the run starts again
    assert guard.edge(now + TICK, 50.5) is None
    assert guard.edge(forged + 20 * S, 60.0) is not None and guard.pending is not None
    assert guard.pending.edges == 1
    # repeats, or edges going back, continue nothing
    assert guard.edge(forged + 20 * S, 61.0) is not None and guard.pending.edges == 1
    assert guard.edge(forged + 19 * S, 63.0) is not None and guard.pending.edges == 1


def test_a_ladder_of_edges_each_a_little_ahead_walks_no_clock():
    """A reviewer's attack on the second guard: ten edges 1,200 s apart (each within the tolerance
    of the one before), 3 ms apart. Near the frames only the first is, and it is further than a
    scan's step."""
    guard = running()
    now = guard.clock_ns
    assert now is not None
    taken = [guard.edge(now + k * 1200 * S, 70.0 + k * 0.003) is None for k in range(1, 11)]
    assert taken == [False] * 10
    assert guard.clock_ns == now


def test_a_creep_of_one_forged_edge_per_scan_inside_the_tolerance_is_refused():
    """A reviewer's attack on the third guard, named like the DCS side: after each genuine edge
    and its frame, one edge 1,290 s ahead of that frame (inside the 1,296 s tolerance). Each was
    near the frames and taken; the DCS bridge opened its scans at them. Now each is refused, and
    the clock follows the genuine edges only, never going back."""
    guard = running()
    for k in range(3, 40):
        frame_ns = T0 + (k - 1) * TICK
        refusal = guard.edge(frame_ns + 1290 * S, 10.0 + k)
        assert refusal is not None and refusal.from_clock_ns == 1290 * S
        assert guard.edge(T0 + k * TICK, 10.2 + k) is None  # the genuine next scan
        assert guard.frame(T0 + k * TICK) is None
        assert guard.clock_ns == T0 + k * TICK
    assert guard.refused == 37


def test_a_clock_that_goes_back_is_refused_until_the_plant_confirms_it():
    """Two writers interleaved show as a clock going back; one plant never does, except in a jump
    its frames or its own run confirm."""
    guard = running()
    now = guard.clock_ns
    assert now is not None
    assert guard.edge(now + TICK // 2, 0.0) is None  # a finer clock: any step forward up to a scan and a half
    behind = guard.edge(now, 0.0)
    assert behind is not None and behind.from_clock_ns == -(TICK // 2)
    step = round(MAX_STEP_SCANS * TICK)
    assert guard.edge(now + TICK // 2 + step + S, 0.0) is not None  # past the step: not the next scan
    assert guard.clock_ns == now + TICK // 2


def test_a_scan_the_clock_skipped_is_taken_once_its_frame_or_its_run_confirms_it():
    guard = running()
    now = guard.clock_ns
    assert now is not None
    assert guard.edge(now + 2 * TICK, 1.0) is not None  # two scans on: not the next one
    assert guard.frame(now + 2 * TICK) == now + 2 * TICK  # a replay's frame confirms it
    guard = running()
    wall = 1.0
    for k in range(2, 2 + CONFIRM_EDGES):  # a DCS side's clock (the bridge has no frames but its own)
        verdict = guard.edge(now + k * TICK, wall)
        wall += CONFIRM_WALL_S
    assert verdict is None and guard.clock_ns == now + (1 + CONFIRM_EDGES) * TICK and guard.jumped


def test_the_tolerance_and_the_scan_must_be_positive():
    with pytest.raises(ConfigError, match="max_age_s"):
        ClockGuard(0, TICK)
    with pytest.raises(ConfigError, match="tick_s"):
        ClockGuard(LEAD, 0)
