"""The pace check: when a paced source sends frames faster than the graph decides them."""

from __future__ import annotations

from boiler_ctrl.core.pace import MIN_SAMPLE, WARM_UP_TICKS, pace_of

TICK_WALL_S = 0.0216  # 432 s at --speed 20000


def test_a_frame_decided_later_than_a_tick_after_the_warm_up_is_too_fast_at_once():
    warm_up = [0.5] * WARM_UP_TICKS  # start-up costs: long, and no verdict on the pace
    assert not pace_of(TICK_WALL_S, 20_000, warm_up).too_fast
    pace = pace_of(TICK_WALL_S, 20_000, [*warm_up, 0.010, 0.030])
    assert pace.too_fast and (pace.late, pace.decided) == (1, 2)
    assert pace.latency_p99_s is None  # too few decisions for a p99: the late frame is said alone
    assert "1 of 2 frames were decided after the next one went out" in pace.describe()


def test_the_p99_after_the_warm_up_gives_the_speed_the_graph_keeps_up_with():
    latencies = [0.5] * WARM_UP_TICKS + [0.010] * (MIN_SAMPLE - 1) + [0.040]
    pace = pace_of(TICK_WALL_S, 20_000, latencies)
    assert pace.too_fast and pace.late == 1
    assert pace.latency_p99_s is not None and 0.010 < pace.latency_p99_s <= 0.040
    assert pace.fastest_speed is not None and pace.fastest_speed < 20_000
    assert "--speed" in pace.describe() and "or less" in pace.describe()


def test_a_pace_the_graph_keeps_up_with_and_lockstep_are_not_too_fast():
    steady = [0.5] * WARM_UP_TICKS + [0.010] * 100
    assert not pace_of(TICK_WALL_S, 20_000, steady).too_fast
    assert not pace_of(0.0, 0.0, [*steady, 5.0]).too_fast  # lockstep: the next frame waits
