"""The twin's physics, each property checked on the model itself."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from boiler_ctrl.core.catalog import catalog_from_document
from boiler_ctrl.core.errors import ConfigError
from boiler_ctrl.twin.plant import BoilerTwin, TwinParams
from boiler_ctrl.twin.simulate import simulate_history
from test.conftest import small_catalog_document

QUIET = TwinParams(noise_scale=0.0, restarts_per_day=0.0)


def _hold(twin: BoilerTwin, u: np.ndarray, ticks: int) -> np.ndarray:
    return np.array([twin.step(u)[1] for _ in range(ticks)])


def _steady_twin(catalog, ticks=200, seed=3, params=QUIET):  # type: ignore[no-untyped-def]
    twin = BoilerTwin(catalog, ticks, seed, params)
    # hold load and biases constant so only our input moves
    twin.dist.load_demand_mw[:] = 480.0
    twin.dist.feeder_bias[:] = 0.0
    twin.dist.throttle_bias_pct[:] = 0.0
    twin.dist.calorific[:] = 1.0
    twin.dist.slag[:] = 0.3
    twin.dist.leak_o2_pct[:] = 0.0
    return twin


def test_a_feeder_step_raises_near_zones_more_than_far_ones(catalog):
    twin = _steady_twin(catalog)
    zones = catalog.columns(catalog.group("zone_temperatures").members)
    u = twin.base_controllables()
    before = _hold(twin, u, 30)[-1, zones]
    stepped = u.copy()
    stepped[0] *= 1.6  # coal feeder 1
    after = _hold(twin, stepped, 30)[-1, zones]
    change = after - before
    weights = twin.layout.feed_weights[:, 0]
    near, far = np.argmax(weights), np.argmin(weights)
    assert change[near] > change[far] + 2.0


def test_a_step_takes_more_than_one_tick_to_settle(catalog):
    twin = _steady_twin(catalog)
    zone = catalog.index[catalog.group("zone_temperatures").members[0]]
    u = twin.base_controllables()
    base = _hold(twin, u, 40)[-1, zone]
    stepped = u.copy()
    stepped[: len(catalog.group("coal_feeders").members) // 2] *= 1.3
    response = _hold(twin, stepped, 40)[:, zone] - base
    final = response[-1]
    assert abs(final) > 3.0
    assert abs(response[0]) < 0.7 * abs(final)  # first tick: well short of the final change
    assert abs(response[2] - final) < abs(response[0] - final)  # still approaching after 3 ticks


def test_coal_quality_shifts_temperatures_at_fixed_inputs(catalog):
    zones = catalog.columns(catalog.group("zone_temperatures").members)
    runs = []
    for jump in (1.0, 1.1):
        twin = _steady_twin(catalog)
        twin.dist.calorific[60:] = jump
        u = twin.base_controllables()
        runs.append(_hold(twin, u, 63)[-1, zones].mean())
    assert runs[1] - runs[0] > 10.0


def test_temperature_peaks_at_an_interior_air_fuel_ratio(catalog):
    zones = catalog.columns(catalog.group("zone_temperatures").members)
    throttles = [catalog.controllables.index(n) for n in catalog.group("air_throttles").members]
    openings = np.linspace(20.0, 95.0, 16)
    temps = []
    for opening in openings:
        twin = _steady_twin(catalog, params=dataclasses.replace(QUIET, o2_trim_gain=0.0))
        u = twin.base_controllables()
        u[throttles] = opening
        temps.append(_hold(twin, u, 25)[-1, zones].mean())
    best = int(np.argmax(temps))
    assert 0 < best < len(openings) - 1
    assert temps[best] - temps[0] > 20.0 and temps[best] - temps[-1] > 5.0


def test_supervisory_feeds_keep_the_masters_total(catalog):
    twin = _steady_twin(catalog)
    u = twin.base_controllables()
    demand = twin.coal_demand_tph()
    feeds = [catalog.controllables.index(n) for n in catalog.group("coal_feeders").members]
    skewed = u.copy()
    skewed[feeds[0]] += 5.0
    twin.step(skewed)
    assert twin.last_applied[: len(feeds)].sum() == pytest.approx(demand)


def test_same_seed_same_history_other_seed_other_history(catalog):
    a, b = simulate_history(catalog, 1, seed=5), simulate_history(catalog, 1, seed=5)
    c = simulate_history(catalog, 1, seed=6)
    np.testing.assert_array_equal(a.values, b.values)
    assert not np.allclose(a.values, c.values)


def test_sixty_five_days_have_the_papers_shape(catalog):
    history = simulate_history(catalog, 65, seed=1)
    assert len(history) >= 13_000
    assert np.all(np.diff(history.stamps_ns) == 432 * 10**9)
    assert np.isfinite(history.values).all()
    outside = (history.values < catalog.valid_min) | (history.values > catalog.valid_max)
    assert outside.mean() < 0.001  # only injected outliers may leave the valid range
    load = history.column("load_mw")
    online = load > 100
    assert (~online).sum() > 0  # restarts happened (the unit tripped and was on standby)
    assert np.percentile(load[online], 2) < 0.55 * 600 and np.percentile(load[online], 98) > 0.95 * 600
    zones = history.values[online][:, catalog.columns(catalog.group("zone_temperatures").members)]
    assert zones.std(axis=1).mean() > 10.0  # base control leaves the zones unbalanced


def test_a_catalog_of_other_counts_runs_the_twin():
    catalog = catalog_from_document(small_catalog_document(zones=4, feeders=8, throttles=6))
    history = simulate_history(catalog, 2, seed=2)
    assert history.values.shape == (400, len(catalog.signals))
    assert np.isfinite(history.values).all()


def test_bad_days_and_missing_kinds_are_refused(catalog):
    with pytest.raises(ConfigError, match="--days must be positive"):
        simulate_history(catalog, 0, seed=1)
    with pytest.raises(ConfigError, match="--days must be positive"):
        simulate_history(catalog, -3, seed=1)
    document = small_catalog_document()
    for signal in document["signals"]:
        if signal["kind"] == "flue_o2":
            signal["kind"] = "something_else"
    document["groups"].pop("flue_o2")
    with pytest.raises(ConfigError, match="kind 'flue_o2'"):
        BoilerTwin(catalog_from_document(document), 10, seed=1)
