"""Closed loop on the twin (no ROS): commands every tick, never outside limits, better than base."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from boiler_ctrl.core.config import load_config
from boiler_ctrl.core.features import DataType
from boiler_ctrl.core.reasons import ReasonCode
from boiler_ctrl.core.setup import setup_of
from boiler_ctrl.core.tick import Observation, ReceivedFrame
from boiler_ctrl.core.training import fit_models, grid_search, split_rows
from boiler_ctrl.twin.closed_loop import ModelPolicy, run_loop, summary
from boiler_ctrl.twin.plants import PLANTS
from boiler_ctrl.twin.simulate import simulate_history


@pytest.fixture(scope="module")
def trained(catalog):  # type: ignore[no-untyped-def]
    history = simulate_history(catalog, 12, seed=21)
    train, val = split_rows(history, [0.8, 0.2])
    search = grid_search(history, catalog, DataType.C, train, val, lags_grid=(2,))
    return fit_models(history, catalog, search, DataType.C, split_rows(history, [1.0])[0], source="twin")


def test_closed_loop_commands_inside_limits_and_balances_zones(catalog, trained):
    config = load_config(catalog)
    twin = PLANTS["twin"]
    base = run_loop(catalog, config, twin.plant(catalog, 3, 77))
    controlled = run_loop(catalog, config, twin.plant(catalog, 3, 77), ModelPolicy(setup_of(catalog, config, trained)))
    online = base.online & controlled.online
    before, after = summary(catalog, config, base, online), summary(catalog, config, controlled, online)
    assert after["commands"] >= 0.9 * online.sum()
    assert after["commands_outside_limits"] == 0
    # independent re-check of every command against bounds and the plant value it moved from
    for _, command, u_now in controlled.commands:
        assert np.all(command >= catalog.controllable_lower - 1e-9) and np.all(
            command <= catalog.controllable_upper + 1e-9
        )
        assert np.all(np.abs(command - u_now) <= config.move_limits + 1e-9)
    assert after["zone_temperatures_std"] < 0.8 * before["zone_temperatures_std"]


class _BadAnalyser(ModelPolicy):
    """The controller, with one O2 analyser reading NaN for ticks 100 to 109."""

    def observe(self, frame: ReceivedFrame) -> Observation:
        self.tick = getattr(self, "tick", -1) + 1
        if 100 <= self.tick < 110:
            values = frame.values.copy()
            values[list(frame.names).index("o2_left_pct")] = np.nan
            frame = replace(frame, values=values)
        return super().observe(frame)


def test_the_twin_runs_the_graphs_validation_and_sheds_and_resumes(catalog, trained):
    """A critical analyser bad for longer than the policy allows holds the controller, as in the
    graph; good frames bring it back."""
    config = load_config(catalog)
    plant = PLANTS["twin"].plant(catalog, 1, 77)
    run = run_loop(catalog, config, plant, _BadAnalyser(setup_of(catalog, config, trained)))
    commanded = {i for i, _, _ in run.commands}
    policy = config.inputs
    assert run.reasons[ReasonCode.HOLD] >= 10 - policy.max_bad_reads
    assert not commanded & set(range(100, 110 + policy.resume_after_good_ticks - 1))
    assert commanded & set(range(110 + policy.resume_after_good_ticks, 130))
