"""Closed loop on the twin (no ROS): commands every tick, never outside limits, better than base."""

from __future__ import annotations

import numpy as np
import pytest

from boiler_ctrl.core.config import load_config
from boiler_ctrl.core.features import DataType
from boiler_ctrl.core.training import fit_models, grid_search, split_rows
from boiler_ctrl.twin.closed_loop import run_loop, summary
from boiler_ctrl.twin.simulate import simulate_history


@pytest.fixture(scope="module")
def trained(catalog):  # type: ignore[no-untyped-def]
    history = simulate_history(catalog, 12, seed=21)
    train, val = split_rows(history, [0.8, 0.2])
    search = grid_search(history, catalog, DataType.C, train, val, lags_grid=(2,))
    return fit_models(history, catalog, search, DataType.C, split_rows(history, [1.0])[0], source="twin")


def test_closed_loop_commands_inside_limits_and_balances_zones(catalog, trained):
    config = load_config(catalog)
    base = run_loop(catalog, config, None, 3, seed=77)
    controlled = run_loop(catalog, config, trained, 3, seed=77)
    online = base.online & controlled.online
    before, after = summary(catalog, config, base, online), summary(catalog, config, controlled, online)
    assert after["commands"] >= 0.9 * online.sum()
    assert after["commands_outside_limits"] == 0
    # independent re-check of every command against bounds and the plant value it moved from
    for _, command, u_now in controlled.commands:
        assert np.all(command >= catalog.controllable_lower - 1e-9) and np.all(
            command <= catalog.controllable_upper + 1e-9
        )
        assert np.all(np.abs(command - u_now) <= config.max_move_per_tick + 1e-9)
    assert after["zone_temperature_std_degc"] < 0.8 * before["zone_temperature_std_degc"]
