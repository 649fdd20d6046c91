"""The DCS bridge's own check of each command (the last hop), with its own state."""

from __future__ import annotations

import numpy as np
import pytest

from boiler_ctrl.core.command_check import LastHopCheck, beyond_the_plant
from boiler_ctrl.core.gate import Mode, Readback
from boiler_ctrl.core.reasons import ReasonCode
from boiler_ctrl.core.setup import load_setup
from boiler_ctrl.twin.simulate import simulate_history

S = 1_000_000_000


@pytest.fixture(scope="module")
def setup(model_file):  # type: ignore[no-untyped-def]
    return load_setup(model_file)


@pytest.fixture(scope="module")
def frames(setup):  # type: ignore[no-untyped-def]
    history = simulate_history(setup.catalog, 1.0, seed=3)
    return history.stamps_ns, history.values


def _at_demand(setup, frame):  # type: ignore[no-untyped-def]
    """The frame's controllables with the feeders' sum brought to the master's demand (as the QP does)."""
    values = frame[setup.u_cols].copy()
    catalog = setup.catalog
    for s in setup.config.sums:
        if s.equals_signal:
            members = list(s.members)
            values[members] *= frame[catalog.index[s.equals_signal]] / values[members].sum()
    return values


def test_the_controller_s_own_command_passes_and_each_limit_is_held_again(setup, frames):
    stamps, values = frames
    check = LastHopCheck(setup, hold_ticks=2)
    names = setup.catalog.controllables
    frame = values[100]
    check.frame(int(stamps[100]), frame)
    good = _at_demand(setup, frame)
    assert check.check(names, good, int(stamps[100]), int(Mode.ON)).ok
    k = names.index("air_throttle_03_pct")
    jump = good.copy()
    jump[k] += 1.5 * setup.limits.max_move[k]
    refused = check.check(names, jump, int(stamps[100]), int(Mode.ON))
    assert refused.code is ReasonCode.BRIDGE_LIMITS and "air_throttle_03_pct" in refused.detail
    feeder = names.index("coal_feed_01_tph")
    off_sum = good.copy()
    off_sum[feeder] += 0.5 * setup.limits.max_move[feeder]  # within its move limit, but the sum is not the demand
    refused = check.check(names, off_sum, int(stamps[100]), int(Mode.ON))
    assert refused.code is ReasonCode.BRIDGE_LIMITS and "sum of coal_feeders" in refused.detail
    nan = good.copy()
    nan[0] = np.nan
    assert check.check(names, nan, int(stamps[100]), int(Mode.ON)).code is ReasonCode.BRIDGE_LIMITS


def test_the_freshest_read_back_and_the_last_command_forwarded_count(setup, frames):
    stamps, values = frames
    names = setup.catalog.controllables
    check = LastHopCheck(setup, hold_ticks=2)
    check.frame(int(stamps[100]), values[100])
    good = _at_demand(setup, values[100])
    k = names.index("air_throttle_05_pct")
    moved = values[100][setup.u_cols].copy()
    moved[k] += 0.8 * setup.limits.max_move[k]  # the plant went on within the scan (the read-back says so)
    check.read_back(Readback(int(stamps[100]), moved))
    further = good.copy()
    further[k] -= 0.8 * setup.limits.max_move[k]  # one limit from the frame, 1.6 from what the plant holds
    assert check.check(names, further, int(stamps[100]), int(Mode.ON)).code is ReasonCode.BRIDGE_LIMITS
    # the last command forwarded, while the plant has reported no scan since: the DCS may hold it
    check = LastHopCheck(setup, hold_ticks=2)
    check.frame(int(stamps[100]), values[100])
    down, up = good.copy(), good.copy()
    down[k] -= 0.6 * setup.limits.max_move[k]
    up[k] += 0.6 * setup.limits.max_move[k]
    assert check.check(names, down, int(stamps[100]), int(Mode.ON)).ok
    second = check.check(names, up, int(stamps[100]), int(Mode.ON))  # 0.6 from the frame, 1.2 from the last
    assert second.code is ReasonCode.BRIDGE_LIMITS and "from the last command sent" in second.detail


def test_late_unknown_malformed_and_non_commanding_commands_are_refused(setup, frames):
    stamps, values = frames
    names = setup.catalog.controllables
    check = LastHopCheck(setup, hold_ticks=2)
    check.frame(int(stamps[100]), values[100])
    check.frame(int(stamps[101]), values[101])
    good = _at_demand(setup, values[100])
    assert check.check(names, good, int(stamps[100]), int(Mode.ON)).code is ReasonCode.BRIDGE_LATE
    assert check.check(names, good, int(stamps[105]), int(Mode.ON)).code is ReasonCode.BRIDGE_NO_SCAN
    assert check.check(names[:-1], good[:-1], int(stamps[101]), int(Mode.ON)).code is ReasonCode.COMMAND_MALFORMED
    fresh = _at_demand(setup, values[101])
    assert check.check(names, fresh, int(stamps[101]), int(Mode.ADVISORY)).code is ReasonCode.NOT_COMMANDING
    check.read_back(Readback(int(stamps[101]) + 432 * S, values[101][setup.u_cols]))  # the plant moved on
    assert check.check(names, fresh, int(stamps[101]), int(Mode.ON)).code is ReasonCode.BRIDGE_LATE


def test_a_plant_takes_nothing_outside_bounds_or_beyond_a_move_limit_of_itself(catalog):
    u = (catalog.controllable_lower + catalog.controllable_upper) / 2
    limits = catalog.max_move_per_tick
    assert beyond_the_plant(catalog, u + 0.99 * limits, u) == ""
    assert "1.50 move limits" in beyond_the_plant(catalog, u + 1.5 * limits, u)
    assert "outside its bounds" in beyond_the_plant(catalog, catalog.controllable_upper + 1.0, None)
    assert beyond_the_plant(catalog, u + 5 * limits, None) == ""  # where the plant is not yet known: bounds only
