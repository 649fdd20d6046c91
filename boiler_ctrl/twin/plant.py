"""A tangentially fired pulverised-coal boiler, simulated one tick at a time.

The twin is a fair opponent for a linear controller, not a mirror of it:

* spatial coupling: each zone sees the coal feeders and air throttles near it (Gaussian weights
  over corner angle and elevation), and unequal corner jets shift the fireball (flame centre);
* nonlinearity: zone temperature against local air/fuel ratio peaks near stoichiometric
  (``lambda* = 1.05``) and falls off on both sides; O2 is ``20.9 (lambda - 1) / lambda``, which
  rises with excess air and saturates;
* dynamics: each output passes through two first-order lags, so a step settles over 2-3 ticks;
* hidden factors: coal calorific value (drift and batch jumps), slagging (build-up, soot blowing),
  air in-leakage, coloured noise, restarts (outage gap, then a warm-up transient);
* base control: coordinated control sets total coal from load demand, air follows fuel with a slow
  O2 trim of limited authority, feeders and throttles are near uniform with operator biases that
  change now and then and a small excitation;
* supervisory input: commanded feed rates replace the base *distribution* (the master keeps the
  total), commanded throttle openings replace the base openings; both are clamped to actuator limits.

Plant structure (geometry, gains, asymmetries) comes from ``TwinParams.structure_seed``; the
disturbances from the run's seed, so the same seed replays the same weather for baseline and
controlled runs. Signals are produced by ``kind`` tags in the catalog, so any catalog works; a
kind the twin does not know gets a generic load-following measurement.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from boiler_ctrl.core.catalog import Catalog
from boiler_ctrl.core.errors import ConfigError
from boiler_ctrl.core.history import NS_PER_S

ZONE_KIND, O2_KIND, FEED_KIND, THROTTLE_KIND = "zone_temperature", "flue_o2", "coal_feed", "air_throttle"
AIR_PER_COAL_STOICH = 7.6  # t of air per t of coal at lambda = 1
O2_AIR_PCT = 20.9


@dataclass(frozen=True)
class TwinParams:
    """Physics and base-control constants of the twin (units in the names)."""

    rating_mw: float = 600.0
    coal_tph_per_mw: float = 0.42
    structure_seed: int = 20190101
    start_ns: int = 1_767_225_600 * NS_PER_S  # 2026-01-01T00:00:00Z
    # temperature physics
    temp_at_zero_load_degc: float = 1050.0
    temp_per_load_degc: float = 250.0  # at rated load
    heat_gain_degc: float = 380.0  # per unit of relative local heat release
    peak_gain_degc: float = 260.0
    peak_lambda: float = 1.05
    peak_width: float = 0.30
    flame_centre_gain_degc: float = 120.0
    zone_asymmetry_degc: float = 22.0
    slag_max_degc: float = 35.0
    # air side
    throttle_ref_pct: float = 60.0
    throttle_air_exponent: float = 0.35
    o2_trim_authority: float = 0.05
    o2_trim_gain: float = 0.003
    # dynamics: per-tick retention of the two lags (0 = instantaneous)
    temp_lags: tuple[float, float] = (0.40, 0.30)
    o2_lags: tuple[float, float] = (0.25, 0.20)
    # base control
    feeder_bias_frac: float = 0.05
    throttle_bias_pct: float = 6.0
    feeder_excitation_frac: float = 0.02
    throttle_excitation_pct: float = 2.5
    # 0 removes sensor noise, outliers and coloured errors (for tests of the physics)
    noise_scale: float = 1.0
    # restarts
    restarts_per_day: float = 3.0 / 65.0
    warmup_degc: float = 160.0
    warmup_ticks: float = 12.0


@dataclass(frozen=True)
class _Layout:
    """Which catalog columns the twin drives, and the plant's fixed spatial structure."""

    zones: np.ndarray
    o2: np.ndarray
    feeds: np.ndarray
    throttles: np.ndarray
    feed_weights: np.ndarray  # (zones, feeders), rows sum to 1
    throttle_weights: np.ndarray  # (zones, throttles), rows sum to 1
    side_weights: np.ndarray  # (o2 sides, zones), rows sum to 1
    zone_dirs: np.ndarray  # (zones, 2) unit vectors
    throttle_dirs: np.ndarray  # (throttles, 2)
    zone_offset_degc: np.ndarray
    zone_heat_gain: np.ndarray
    zone_slag_share: np.ndarray


def _corner_positions(count: int) -> tuple[np.ndarray, np.ndarray]:
    """Burner-like positions: 4 corners, elevations stacked; angle (rad) and elevation in [0, 1]."""
    index = np.arange(count)
    angle = math.pi / 4 + (index % 4) * math.pi / 2
    levels = max(1, math.ceil(count / 4))
    elevation = ((index // 4) + 0.5) / levels
    return angle, elevation


def _weights(angle_a: np.ndarray, elev_a: np.ndarray, angle_b: np.ndarray, elev_b: np.ndarray) -> np.ndarray:
    d_angle = np.angle(np.exp(1j * (angle_a[:, None] - angle_b[None, :])))
    d2 = (d_angle / 1.1) ** 2 + ((elev_a[:, None] - elev_b[None, :]) / 0.6) ** 2
    w = np.exp(-0.5 * d2) + 0.05
    return w / w.sum(axis=1, keepdims=True)  # type: ignore[no-any-return]


def _layout(catalog: Catalog, params: TwinParams) -> _Layout:
    zones, o2 = catalog.columns(catalog.of_kind(ZONE_KIND)), catalog.columns(catalog.of_kind(O2_KIND))
    feeds, throttles = catalog.columns(catalog.of_kind(FEED_KIND)), catalog.columns(catalog.of_kind(THROTTLE_KIND))
    for kind, cols in ((ZONE_KIND, zones), (O2_KIND, o2), (FEED_KIND, feeds), (THROTTLE_KIND, throttles)):
        if cols.size == 0:
            raise ConfigError(f"{catalog.source}: the twin needs at least one signal of kind {kind!r}")
    rng = np.random.default_rng(params.structure_seed)
    n_z = zones.size
    zone_angle = 2 * math.pi * (np.arange(n_z) + 0.5) / n_z
    zone_elev = np.where(np.arange(n_z) % 2 == 0, 0.35, 0.65) if n_z > 1 else np.array([0.5])
    f_angle, f_elev = _corner_positions(feeds.size)
    t_angle, t_elev = _corner_positions(throttles.size)
    side_angle = math.pi + 2 * math.pi * np.arange(o2.size) / o2.size  # left side first
    side_w = np.exp(2.0 * np.cos(side_angle[:, None] - zone_angle[None, :]))
    offsets = rng.normal(0.0, params.zone_asymmetry_degc, n_z)
    return _Layout(
        zones=zones,
        o2=o2,
        feeds=feeds,
        throttles=throttles,
        feed_weights=_weights(zone_angle, zone_elev, f_angle, f_elev),
        throttle_weights=_weights(zone_angle, zone_elev, t_angle, t_elev),
        side_weights=side_w / side_w.sum(axis=1, keepdims=True),
        zone_dirs=np.stack([np.cos(zone_angle), np.sin(zone_angle)], axis=1),
        throttle_dirs=np.stack([np.cos(t_angle), np.sin(t_angle)], axis=1),
        zone_offset_degc=offsets - offsets.mean(),
        zone_heat_gain=params.heat_gain_degc * rng.uniform(0.8, 1.2, n_z),
        zone_slag_share=rng.uniform(0.4, 1.0, n_z),
    )


@dataclass(frozen=True)
class Disturbances:
    """Everything exogenous, precomputed for the whole run (one row per tick)."""

    load_demand_mw: np.ndarray
    calorific: np.ndarray  # relative to design coal
    slag: np.ndarray  # 0..1
    leak_o2_pct: np.ndarray  # (n, sides)
    online: np.ndarray  # bool; False while tripped (hot standby, no coal)
    warmup: np.ndarray  # 1 right after a restart, decaying to 0
    feeder_bias: np.ndarray  # (n, feeders) relative
    throttle_bias_pct: np.ndarray  # (n, throttles)
    ambient_degc: np.ndarray
    noise: np.ndarray  # (n, signals) in each signal's unit, outliers included
    temp_colour_degc: np.ndarray  # (n, zones) slow coloured error
    o2_colour_pct: np.ndarray  # (n, sides)


def _ar1(rng: np.random.Generator, n: int, shape: tuple[int, ...], rho: float, sigma: float) -> np.ndarray:
    from scipy.signal import lfilter

    white = rng.normal(0.0, sigma * math.sqrt(1 - rho**2), (n, *shape))
    return lfilter([1.0], [1.0, -rho], white, axis=0)  # type: ignore[no-any-return]


def _piecewise(rng: np.random.Generator, n: int, mean_ticks: float, draw: Callable[[], float]) -> np.ndarray:
    """Hold a random value for exponentially distributed durations (operator biases, coal batches)."""
    out: list[float] = []
    while len(out) < n:
        length = max(1, int(rng.exponential(mean_ticks)))
        value = draw()
        out.extend([value] * length)
    return np.asarray(out[:n])


def make_disturbances(catalog: Catalog, params: TwinParams, n_ticks: int, seed: int) -> Disturbances:
    layout = _layout(catalog, params)
    rng = np.random.default_rng(seed)
    ticks_per_day = 86_400.0 / catalog.tick_s
    t_days = np.arange(n_ticks) / ticks_per_day
    hour = (t_days % 1.0) * 24
    # daily cycle: high from morning to late evening, low at night, 50..100 % of rating
    daily = 0.5 + 0.5 * np.clip(np.sin(np.pi * (hour - 5.0) / 17.0), 0.0, None) ** 0.6
    dispatch = _ar1(rng, n_ticks, (), 0.9, 0.05) + _piecewise(
        rng, n_ticks, ticks_per_day / 5, lambda: rng.normal(0, 0.05)
    )
    load = params.rating_mw * np.clip(daily + dispatch, 0.5, 1.0)

    batch = _piecewise(rng, n_ticks, 3.5 * ticks_per_day, lambda: rng.normal(1.0, 0.05))
    calorific = batch + _ar1(rng, n_ticks, (), 0.995, 0.02)

    slag = np.zeros(n_ticks)
    level, next_blow = 0.0, rng.uniform(0.5, 1.0) * ticks_per_day
    rate = 1.0 / (rng.uniform(0.7, 1.4) * ticks_per_day)
    for i in range(n_ticks):
        if i >= next_blow:
            level, next_blow = level * 0.15, i + rng.uniform(0.5, 1.2) * ticks_per_day
            rate = 1.0 / (rng.uniform(0.7, 1.4) * ticks_per_day)
        level = min(1.0, level + rate)
        slag[i] = level

    online = np.ones(n_ticks, dtype=bool)
    warmup = np.zeros(n_ticks)
    restarts = rng.poisson(params.restarts_per_day * n_ticks / ticks_per_day) if n_ticks > 4 * ticks_per_day else 0
    for _ in range(int(restarts)):
        trip = int(rng.uniform(2 * ticks_per_day, n_ticks - ticks_per_day))
        outage = int(rng.uniform(8, 30) * 3600 / catalog.tick_s)
        online[trip : trip + outage] = False
        back = np.arange(trip + outage, n_ticks)
        warmup[back] = np.maximum(warmup[back], np.exp(-(back - trip - outage) / params.warmup_ticks))

    n_f, n_t = layout.feeds.size, layout.throttles.size
    feeder_bias = np.stack(
        [
            _piecewise(rng, n_ticks, 2 * ticks_per_day, lambda: rng.normal(0, params.feeder_bias_frac))
            for _ in range(n_f)
        ],
        1,
    )
    throttle_bias = np.stack(
        [
            _piecewise(rng, n_ticks, 2 * ticks_per_day, lambda: rng.normal(0, params.throttle_bias_pct))
            for _ in range(n_t)
        ],
        1,
    )
    feeder_bias += rng.normal(0, params.feeder_excitation_frac, (n_ticks, n_f))
    throttle_bias += rng.normal(0, params.throttle_excitation_pct, (n_ticks, n_t))

    n_sig = len(catalog.signals)
    span = catalog.valid_max - catalog.valid_min
    noise = rng.normal(0.0, 1.0, (n_ticks, n_sig)) * (0.004 * span)
    noise[:, layout.zones] = rng.normal(0.0, 4.0, (n_ticks, layout.zones.size))
    noise[:, layout.o2] = rng.normal(0.0, 0.06, (n_ticks, layout.o2.size))
    noise[:, np.concatenate([layout.feeds, layout.throttles])] = 0.0  # actuator read-backs are clean
    # unstable air flow: spikes on temperatures and O2
    for cols, low, high in ((layout.zones, 60.0, 150.0), (layout.o2, 0.8, 2.5)):
        spikes = rng.random((n_ticks, cols.size)) < 0.004
        noise[:, cols] += spikes * rng.choice([-1.0, 1.0], spikes.shape) * rng.uniform(low, high, spikes.shape)

    return Disturbances(
        load_demand_mw=load,
        calorific=calorific,
        slag=slag,
        leak_o2_pct=_ar1(rng, n_ticks, (layout.o2.size,), 0.998, 0.25),
        online=online,
        warmup=warmup,
        feeder_bias=feeder_bias,
        throttle_bias_pct=throttle_bias,
        ambient_degc=12.0 + 8.0 * np.sin(2 * np.pi * (hour - 9.0) / 24.0) + _ar1(rng, n_ticks, (), 0.99, 2.0),
        noise=noise * params.noise_scale,
        temp_colour_degc=_ar1(rng, n_ticks, (layout.zones.size,), 0.85, 6.0) * params.noise_scale,
        o2_colour_pct=_ar1(rng, n_ticks, (layout.o2.size,), 0.8, 0.08) * params.noise_scale,
    )


class BoilerTwin:
    """The simulated unit. Call :meth:`step` once per tick; it returns the frame of that tick.

    Args:
        catalog: the signal catalog; the twin drives signals by their ``kind``.
        n_ticks: length of the run (disturbances are precomputed for it).
        seed: disturbance seed.
    Raises:
        ConfigError: the catalog lacks a kind the twin needs, or ``n_ticks`` is not positive.
    """

    def __init__(self, catalog: Catalog, n_ticks: int, seed: int, params: TwinParams | None = None) -> None:
        if n_ticks <= 0:
            raise ConfigError(f"the twin needs a positive number of ticks, got {n_ticks}")
        self.catalog = catalog
        self.params = params or TwinParams()
        self.layout = _layout(catalog, self.params)
        self.dist = make_disturbances(catalog, self.params, n_ticks, seed)
        self.n_ticks = n_ticks
        self.tick = 0
        self._tick_ns = round(catalog.tick_s * NS_PER_S)
        lay = self.layout
        self._ctrl_cols = catalog.columns(catalog.controllables)
        self._actuator_lo = catalog.valid_min[lay.feeds], catalog.valid_min[lay.throttles]
        self._actuator_hi = catalog.valid_max[lay.feeds], catalog.valid_max[lay.throttles]
        self._kind_cols = {s.kind: catalog.index[s.name] for s in catalog.signals}
        self._nox_cols = catalog.columns(catalog.of_kind("nox"))
        self._generic = [
            catalog.index[s.name]
            for s in catalog.signals
            if s.kind not in _MEASURED_KINDS and s.kind not in (ZONE_KIND, O2_KIND, FEED_KIND, THROTTLE_KIND, "nox")
        ]
        load0 = self.dist.load_demand_mw[0]
        self._calorific_est = 1.0
        self._trim = 0.0
        t0 = self._temp_level(load0)
        self._temp_state = [np.full(lay.zones.size, t0), np.full(lay.zones.size, t0)]
        o2_0 = self._o2_setpoint(load0)
        self._o2_state = [np.full(lay.o2.size, o2_0), np.full(lay.o2.size, o2_0)]
        self.last_applied = np.concatenate(self.base_distribution())
        # every signal at its process value: zones and O2 without the analysers' coloured and white error
        self.process_values = np.zeros(len(catalog.signals))
        self.process_values[lay.o2] = o2_0

    def copy(self) -> BoilerTwin:
        """An independent twin in the same state, sharing the (read-only) disturbances: stepping
        the copy leaves this one as it is. The yardstick probes copies for the true local gains."""
        twin = copy.copy(self)
        twin._temp_state = [s.copy() for s in self._temp_state]
        twin._o2_state = [s.copy() for s in self._o2_state]
        twin.last_applied = self.last_applied.copy()
        twin.process_values = self.process_values.copy()
        return twin

    # --- base control -------------------------------------------------------------------------
    def _temp_level(self, load_mw: float) -> float:
        p = self.params
        return p.temp_at_zero_load_degc + p.temp_per_load_degc * load_mw / p.rating_mw

    def _o2_setpoint(self, load_mw: float) -> float:
        return 3.2 + 2.6 * (1.0 - load_mw / self.params.rating_mw)

    def coal_demand_tph(self, tick: int | None = None) -> float:
        """What the coordinated (master) control demands in total for ``tick`` (default: next)."""
        i = min(self.tick if tick is None else tick, self.n_ticks - 1)
        return float(self.dist.load_demand_mw[i] * self.params.coal_tph_per_mw / self._calorific_est)

    def base_distribution(self) -> tuple[np.ndarray, np.ndarray]:
        """Feed rates (t/h) and throttle openings (%) the base control would apply next tick."""
        i = min(self.tick, self.n_ticks - 1)
        total = self.coal_demand_tph(i)
        share = np.maximum(1.0 + self.dist.feeder_bias[i], 0.2)
        feeds = total * share / share.sum()
        load_frac = self.dist.load_demand_mw[i] / self.params.rating_mw
        openings = 45.0 + 25.0 * load_frac + self.dist.throttle_bias_pct[i]
        return feeds, openings

    def base_controllables(self) -> np.ndarray:
        """The base control's next values for the catalog's controllables, in catalog order."""
        feeds, openings = self.base_distribution()
        return self._to_controllable_order(feeds, openings)

    def _to_controllable_order(self, feeds: np.ndarray, openings: np.ndarray) -> np.ndarray:
        frame = np.zeros(len(self.catalog.signals))
        frame[self.layout.feeds], frame[self.layout.throttles] = feeds, openings
        return np.asarray(frame[self._ctrl_cols])

    # --- one tick ------------------------------------------------------------------------------
    def step(self, commanded: np.ndarray | None = None) -> tuple[int, np.ndarray]:
        """Advance one tick; return ``(stamp_ns, frame)`` with the frame in catalog order.

        Args:
            commanded: controllable values in catalog controllable order (t/h, %), or ``None`` for
                base control. Feed rates set the distribution; the master keeps the total.
        """
        if self.tick >= self.n_ticks:
            raise ConfigError(f"the twin was built for {self.n_ticks} ticks and has run them all")
        i, p, lay, d = self.tick, self.params, self.layout, self.dist
        stamp_ns = p.start_ns + i * self._tick_ns
        feeds, openings = self.base_distribution()
        demand = feeds.sum()
        if commanded is not None:
            frame_cmd = np.zeros(len(self.catalog.signals))
            frame_cmd[self._ctrl_cols] = commanded
            share = np.clip(frame_cmd[lay.feeds], self._actuator_lo[0], self._actuator_hi[0])
            feeds = demand * share / max(share.sum(), 1e-9)
            openings = frame_cmd[lay.throttles]
        feeds = np.clip(feeds, self._actuator_lo[0], self._actuator_hi[0])
        openings = np.clip(openings, self._actuator_lo[1], self._actuator_hi[1])
        self.tick += 1
        if not d.online[i]:
            return stamp_ns, self._offline_frame(i)
        self.last_applied = np.concatenate([feeds, openings])
        return stamp_ns, self._respond(i, feeds, openings)

    def _offline_frame(self, i: int) -> np.ndarray:
        """A tripped unit on hot standby: no coal, dampers at purge, furnace cooling towards 450 degC.

        The historian keeps logging, so these rows exist; they lie outside the controllables'
        operating bounds, which is how training and the controller recognise them.
        """
        lay, d = self.layout, self.dist
        standby = 450.0
        self._temp_state = [standby + 0.85 * (s - standby) for s in self._temp_state]
        self._o2_state = [np.full_like(s, 19.5) for s in self._o2_state]
        self._trim = 0.0
        self._calorific_est = 1.0
        values = self.catalog.valid_min + 0.02 * (self.catalog.valid_max - self.catalog.valid_min)
        values = values + np.abs(d.noise[i]) * 0.1
        values[lay.zones] = self._temp_state[1] + np.abs(d.noise[i, lay.zones])
        values[lay.o2] = self._o2_state[1]
        values[lay.feeds] = 0.0
        values[lay.throttles] = 30.0
        self.last_applied = np.concatenate([values[lay.feeds], values[lay.throttles]])
        for kind, value in (("ambient_temperature", d.ambient_degc[i]), ("load", 0.0), ("coal_demand", 0.0)):
            col = self._kind_cols.get(kind)
            if col is not None:
                values[col] = value
        values = np.clip(values, self.catalog.valid_min, self.catalog.valid_max)
        self.process_values = values.copy()
        self.process_values[lay.o2] = self._o2_state[1]
        return np.asarray(values)

    def _respond(self, i: int, feeds: np.ndarray, openings: np.ndarray) -> np.ndarray:
        p, lay, d = self.params, self.layout, self.dist
        load_dem = d.load_demand_mw[i]
        coal_total = feeds.sum()
        # air: fans follow fuel with the O2 trim; the mean damper opening throttles what gets through
        o2_sp = self._o2_setpoint(load_dem)
        lambda_sched = O2_AIR_PCT / (O2_AIR_PCT - o2_sp)
        air_demand = coal_total * AIR_PER_COAL_STOICH * lambda_sched * (1.0 + self._trim)
        air_total = air_demand * (openings.mean() / p.throttle_ref_pct) ** p.throttle_air_exponent
        air_j = air_total * openings / openings.sum()
        fuel_z = lay.feed_weights @ feeds * feeds.size
        air_z = lay.throttle_weights @ air_j * openings.size
        lambda_z = air_z / (np.maximum(fuel_z, 1e-6) * AIR_PER_COAL_STOICH)
        heat_ref = load_dem * p.coal_tph_per_mw
        heat_rel = d.calorific[i] * fuel_z / max(heat_ref, 1e-6) - 1.0
        # stronger corner jets push the fireball away from their corner
        jet = air_j / air_j.mean() - 1.0
        centre = -(jet @ lay.throttle_dirs) / openings.size * 4.0
        peak = np.exp(-(((lambda_z - p.peak_lambda) / p.peak_width) ** 2))
        peak_ref = math.exp(-(((1.2 - p.peak_lambda) / p.peak_width) ** 2))
        temp_ss = (
            self._temp_level(load_dem)
            + lay.zone_heat_gain * heat_rel
            + p.peak_gain_degc * (peak - peak_ref)
            + p.flame_centre_gain_degc * (lay.zone_dirs @ centre)
            + lay.zone_offset_degc
            + p.slag_max_degc * d.slag[i] * lay.zone_slag_share
            - p.warmup_degc * d.warmup[i]
        )
        temp = self._lag(self._temp_state, temp_ss, p.temp_lags)
        # flue O2 per side: gas from the zones on that side, partly mixed with the whole furnace
        lambda_global = air_total / (coal_total * AIR_PER_COAL_STOICH)
        lambda_side = 0.6 * lambda_global + 0.4 * (lay.side_weights @ lambda_z)
        o2_ss = O2_AIR_PCT * np.maximum(lambda_side - 1.0, 0.005) / lambda_side + d.leak_o2_pct[i] + 2.0 * d.warmup[i]
        o2 = self._lag(self._o2_state, o2_ss, p.o2_lags)
        o2_true = o2 + d.o2_colour_pct[i]
        self._trim = float(
            np.clip(self._trim + p.o2_trim_gain * (o2_sp - o2_true.mean()), -p.o2_trim_authority, p.o2_trim_authority)
        )
        # coordinated control learns the coal quality from the MW error
        self._calorific_est += 0.15 * (d.calorific[i] - self._calorific_est)
        load_mw = load_dem * (coal_total / max(self.coal_demand_tph(i), 1e-6)) ** 0.2 * (1 - 0.3 * d.warmup[i])

        values = np.zeros(len(self.catalog.signals))
        values[lay.zones] = temp + d.temp_colour_degc[i]
        values[lay.o2] = o2_true
        values[lay.feeds], values[lay.throttles] = feeds, openings
        temp_mean = float(values[lay.zones].mean())
        ctx = _Context(
            load_mw=load_mw,
            rating_mw=p.rating_mw,
            temp_mean_degc=temp_mean,
            temp_side_degc=lay.side_weights @ values[lay.zones],
            o2_pct=values[lay.o2],
            air_total_tph=air_total,
            coal_demand_tph=self.coal_demand_tph(min(i + 1, self.n_ticks - 1)),
            slag=float(d.slag[i]),
            ambient_degc=float(d.ambient_degc[i]),
        )
        for kind, fill in _MEASURED_KINDS.items():
            col = self._kind_cols.get(kind)
            if col is not None:
                values[col] = fill(ctx)
        # NOx analysers go to flue sides in catalog order (first NOx on the first O2 side, ...)
        for j, k in enumerate(self._nox_cols):
            side = j % lay.o2.size
            values[k] = (
                320.0
                * (load_mw / p.rating_mw) ** 0.3
                * math.exp((ctx.temp_side_degc[side] - 1250.0) / 150.0)
                * (max(ctx.o2_pct[side], 0.1) / 3.5) ** 0.6
            )
        lo, hi = self.catalog.valid_min, self.catalog.valid_max
        for k in self._generic:
            values[k] = lo[k] + (hi[k] - lo[k]) * (0.35 + 0.3 * load_mw / p.rating_mw)
        self.process_values = values.copy()
        self.process_values[lay.zones], self.process_values[lay.o2] = temp, o2
        values += d.noise[i]
        values[lay.feeds], values[lay.throttles] = feeds, openings
        return values

    @property
    def true_o2_pct(self) -> np.ndarray:
        """The flue O2 per side as the process has it (the analysers add coloured and white error)."""
        return np.asarray(self.process_values[self.layout.o2])

    @staticmethod
    def _lag(state: list[np.ndarray], target: np.ndarray, retention: tuple[float, float]) -> np.ndarray:
        state[0] = retention[0] * state[0] + (1 - retention[0]) * target
        state[1] = retention[1] * state[1] + (1 - retention[1]) * state[0]
        return state[1]


@dataclass(frozen=True)
class _Context:
    load_mw: float
    rating_mw: float
    temp_mean_degc: float
    temp_side_degc: np.ndarray
    o2_pct: np.ndarray
    air_total_tph: float
    coal_demand_tph: float
    slag: float
    ambient_degc: float


_MEASURED_KINDS: dict[str, Callable[[_Context], float]] = {
    "load": lambda c: c.load_mw,
    "coal_demand": lambda c: c.coal_demand_tph,
    "total_air_flow": lambda c: c.air_total_tph,
    "main_steam_pressure": lambda c: 10.0 + 14.0 * c.load_mw / c.rating_mw,
    "main_steam_temperature": lambda c: 538.0 + 0.05 * (c.temp_mean_degc - 1250.0),
    "reheat_temperature": lambda c: 536.0 + 0.08 * (c.temp_mean_degc - 1250.0),
    "feedwater_flow": lambda c: 3.0 * c.load_mw,
    "furnace_pressure": lambda c: -100.0,
    "exit_gas_temperature": lambda c: 118.0 + 0.02 * c.load_mw + 15.0 * c.slag,
    "ambient_temperature": lambda c: c.ambient_degc,
    "primary_air_pressure": lambda c: 7.5 + 2.0 * c.load_mw / c.rating_mw,
}
