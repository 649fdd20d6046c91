"""The dry flue gas loss estimate: its form, its size for a coal boiler, and the change it gives."""

from __future__ import annotations

import numpy as np
import pytest

from boiler_ctrl.core.efficiency import FuelAssumption, dry_flue_gas_loss_pct, efficiency_change


def test_the_loss_is_siegerts_form_with_the_stated_coal():
    fuel = FuelAssumption()
    a = 100 * fuel.cp_gas_kj_per_kg_k * fuel.stoich_air_kg_per_kg * 20.95 / fuel.hhv_kj_per_kg
    b = 100 * fuel.cp_gas_kj_per_kg_k * fuel.fuel_dry_gas_kg_per_kg / fuel.hhv_kj_per_kg
    o2, exit_gas, air = np.array([2.0, 3.5, 6.0]), np.array([120.0, 130.0, 150.0]), np.array([10.0, 15.0, 20.0])
    np.testing.assert_allclose(dry_flue_gas_loss_pct(o2, exit_gas, air), (exit_gas - air) * (a / (20.95 - o2) + b))
    # a coal unit at 3.5 % O2 and 120 K over the air loses about 5-6 % in dry flue gas
    assert 4.5 < float(dry_flue_gas_loss_pct(3.5, 135.0, 15.0)) < 6.5


def test_less_excess_air_is_less_loss_and_the_change_is_reported_with_its_assumption(catalog):
    o2 = [catalog.index[n] for n in catalog.of_kind("flue_o2")]
    frames = np.tile((catalog.valid_min + catalog.valid_max) / 2, (10, 1))
    frames[:, catalog.index["exit_gas_temp_degc"]] = 130.0
    frames[:, catalog.index["ambient_temp_degc"]] = 12.0
    baseline, controlled = frames.copy(), frames.copy()
    baseline[:, o2], controlled[:, o2] = 3.84, 2.4
    change = efficiency_change(catalog, baseline, controlled)
    assert change["efficiency_change_points"] == pytest.approx(0.40, abs=0.05)
    assert change["assumption"]["name"].startswith("bituminous")


def test_no_figure_without_an_exit_gas_temperature(small_catalog):
    frames = np.zeros((3, len(small_catalog.signals)))
    assert efficiency_change(small_catalog, frames, frames) == {}
