from __future__ import annotations

import numpy as np

from boiler_ctrl.core.health import (
    FrameWatch,
    HealthBoard,
    HoldCause,
    PlantFollowWatch,
    watchdog_s,
    without_master,
)
from boiler_ctrl.core.reasons import ReasonCode

TICK_S = 432.0
S = 1_000_000_000
PLANT_T0 = 1_767_225_600 * S  # the plant's clock: 2026-01-01, seconds since the epoch


def test_the_watchdog_follows_the_catalog_s_tick():
    assert watchdog_s(0.0, 432.0) == 864.0
    assert watchdog_s(0.0, 3600.0) == 7200.0 and watchdog_s(0.0, 600.0) == 1200.0
    assert watchdog_s(50.0, 3600.0) == 50.0  # as configured


def test_no_frames_is_counted_from_the_start_never_from_time_zero():
    watch = FrameWatch(TICK_S, sim_time=True, frames_wait_s=10.0)
    watch.start(0, 0)  # sim time: the plant clock not running yet
    assert watch.no_frames(0, 5 * S) == ""
    assert "no plant clock" in watch.no_frames(0, 11 * S)
    # the plant clock starts (another unit's /clock, say) but no frame comes: ages from the clock's start
    silence = watch.silence(PLANT_T0, 12 * S)
    assert silence.frames_s == 0.0 and silence.solutions_s == 0.0
    assert watch.silence(PLANT_T0 + 100 * S, 13 * S).solutions_s == 100.0
    assert "plant time since the start" in watch.no_frames(PLANT_T0 + 900 * S, 14 * S)


def test_frames_lost_on_the_plant_clock_and_on_a_stopped_clock():
    wall = FrameWatch(TICK_S, sim_time=False, frames_wait_s=10.0)
    wall.start(PLANT_T0, 0)
    wall.frame(PLANT_T0 + 10 * S, 10 * S)
    assert wall.no_frames(PLANT_T0 + 800 * S, 800 * S) == ""  # under two ticks
    assert "since the last frame" in wall.no_frames(PLANT_T0 + 900 * S, 900 * S)
    sim = FrameWatch(TICK_S, sim_time=True, frames_wait_s=10.0)
    sim.start(0, 0)
    for k in range(5):  # a DCS side at 0.1 s (wall) per scan
        sim.frame(PLANT_T0 + k * 432 * S, k * S // 10)
    assert sim.no_frames(PLANT_T0 + 4 * 432 * S, 5 * S) == ""
    assert "stands still" in sim.no_frames(PLANT_T0 + 4 * 432 * S, 11 * S)  # the DCS side stopped


def _watch(scans: int = 2) -> PlantFollowWatch:
    # controllables: 3 feeders whose sum the master sets, 1 damper
    return PlantFollowWatch(
        ("f1", "f2", "f3", "d1"), np.array([1.5, 1.5, 1.5, 2.0]), [np.array([0, 1, 2])], TICK_S, scans, 0.05
    )


def test_the_master_s_rescaling_is_following_a_second_writer_is_not():
    command = np.array([10.0, 11.0, 12.0, 50.0])
    rescaled = np.array([10.0, 11.0, 12.0, 50.0]) * np.array([1.04, 1.04, 1.04, 1.0])  # the master's demand rose
    assert np.allclose(without_master(rescaled, command, [np.array([0, 1, 2])])[:3], command[:3])
    watch = _watch()
    assert watch.check(command, rescaled).followed
    forged = command + np.array([10.0, 0, 0, 0])
    result = watch.check(command, forged)
    assert not result.followed and watch.names[result.worst] == "f1"


def test_not_following_n_scans_in_a_row_holds_until_acknowledged():
    watch = _watch(scans=2)
    command = np.array([10.0, 11.0, 12.0, 50.0])
    other = command + np.array([0.0, 0.0, 0.0, 5.0])  # the damper did not move where commanded
    t = PLANT_T0
    assert watch.frame(t, command) is None
    watch.commanded(t, command)
    assert watch.frame(t + 432 * S, other) is None  # one scan: not yet
    watch.commanded(t + 432 * S, command)
    assert watch.frame(t + 864 * S, command) is None  # followed: the row is broken
    watch.commanded(t + 864 * S, command)
    assert watch.frame(t + 1296 * S, other) is None
    watch.commanded(t + 1296 * S, command)
    cause = watch.frame(t + 1728 * S, other)
    assert cause is not None and cause.code is ReasonCode.PLANT_NOT_FOLLOWING and "d1" in cause.detail
    assert watch.frame(t + 2160 * S, command) is cause  # latched: nothing commanded shows it follows again
    watch.acknowledge()
    assert watch.cause is None


def test_commands_applied_a_scan_late_are_not_a_plant_that_does_something_else():
    """A paced run on a busy machine: each command reaches the plant after its next scan, so the
    read-back is always the command before. Late (the pace warning and the audit name it), not a
    second writer: no hold; a read-back that is neither still holds."""
    watch = _watch(scans=2)
    commands = [np.array([10.0, 11.0, 12.0, 50.0 + 2.0 * k]) for k in range(6)]
    t = PLANT_T0
    assert watch.frame(t, commands[0]) is None
    watch.commanded(t, commands[0])
    for k in range(1, 5):
        assert watch.frame(t + k * 432 * S, commands[k - 2] if k >= 2 else commands[0]) is None, k
        watch.commanded(t + k * 432 * S, commands[k])
    elsewhere = commands[4] + np.array([0.0, 0.0, 0.0, 9.0])
    assert watch.frame(t + 5 * 432 * S, elsewhere) is None
    watch.commanded(t + 5 * 432 * S, commands[5])
    cause = watch.frame(t + 6 * 432 * S, elsewhere)
    assert cause is not None and cause.code is ReasonCode.PLANT_NOT_FOLLOWING


def test_a_scan_with_nothing_to_compare_breaks_the_row():
    watch = _watch(scans=2)
    command, other = np.array([10.0, 11.0, 12.0, 50.0]), np.array([10.0, 11.0, 12.0, 55.0])
    t = PLANT_T0
    watch.frame(t, command)
    watch.commanded(t, command)
    assert watch.frame(t + 432 * S, other) is None
    assert watch.frame(t + 864 * S, other) is None  # no command answered the frame before
    watch.commanded(t + 864 * S, command)
    assert watch.frame(t + 2 * 864 * S, other) is None  # a scan skipped: not the next one


def test_the_board_keeps_the_latest_word_of_each_watch():
    board = HealthBoard()
    assert board.health.ok
    assert board.report("frames", HoldCause(ReasonCode.NO_FRAMES, "x"))
    assert not board.report("frames", HoldCause(ReasonCode.NO_FRAMES, "x"))
    board.report("path", HoldCause(ReasonCode.FOREIGN_PUBLISHER, "y"))
    assert [c.code for c in board.health.causes] == [ReasonCode.NO_FRAMES, ReasonCode.FOREIGN_PUBLISHER]
    assert board.report("frames", None) and [c.code for c in board.health.causes] == [ReasonCode.FOREIGN_PUBLISHER]
