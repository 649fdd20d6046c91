"""Every kind of bad input is detected, named, counted, and sheds or holds as configured."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import yaml

from boiler_ctrl.core.config import DEFAULT_CONFIG_PATH, config_from_document
from boiler_ctrl.core.validation import FrameValidator, InputState

TICK_NS = 432 * 10**9


@pytest.fixture
def setup(catalog):  # type: ignore[no-untyped-def]
    config = config_from_document(yaml.safe_load(DEFAULT_CONFIG_PATH.read_text()), catalog)
    rng = np.random.default_rng(0)
    base = (catalog.valid_min + catalog.valid_max) / 2
    u = catalog.columns(catalog.controllables)
    base[u] = (catalog.controllable_lower + catalog.controllable_upper) / 2

    def frame() -> np.ndarray:
        return base + rng.normal(0, 0.01, base.size)

    return FrameValidator(catalog, config.inputs), frame, config


def _feed(validator, catalog, values, stamp, names=None, quality=None, now=None, age_s=None):  # type: ignore[no-untyped-def]
    return validator.check(tuple(names or catalog.names), values, quality, stamp, now, age_s)


def _warm(validator, catalog, frame, n=3):  # type: ignore[no-untyped-def]
    for i in range(n):
        assert _feed(validator, catalog, frame(), i * TICK_NS).state is InputState.GOOD
    return n * TICK_NS


@pytest.mark.parametrize(
    ("corrupt", "expected"),
    [
        (lambda v: v.__setitem__(0, np.nan), "zone1_temp_degc bad (not a finite number)"),
        (lambda v: v.__setitem__(0, np.inf), "zone1_temp_degc bad (not a finite number)"),
        (lambda v: v.__setitem__(6, 35.0), "o2_left_pct bad (35 outside the valid range [0, 21])"),
        (lambda v: v.__setitem__(11, -1.0), "coal_feed_01_tph bad (-1 outside the valid range"),
    ],
)
def test_bad_values_of_a_critical_signal_drop_the_tick_then_shed(setup, catalog, corrupt, expected):
    validator, frame, config = setup
    t = _warm(validator, catalog, frame)
    results = []
    for i in range(config.inputs.max_bad_reads + 1):
        values = frame()
        corrupt(values)
        results.append(_feed(validator, catalog, values, t + i * TICK_NS))
    assert [r.state for r in results[:-1]] == [InputState.DEGRADED] * config.inputs.max_bad_reads
    assert expected in results[0].reason
    assert results[-1].state is InputState.SHED and "bad for 3 reads" in results[-1].reason


def test_shed_resumes_only_after_a_run_of_good_frames(setup, catalog):
    validator, frame, config = setup
    t = _warm(validator, catalog, frame)
    for _ in range(3):
        bad = frame()
        bad[6] = np.nan
        t += TICK_NS
        last = _feed(validator, catalog, bad, t)
    assert last.state is InputState.SHED
    states = []
    for _ in range(config.inputs.resume_after_good_ticks):
        t += TICK_NS
        states.append(_feed(validator, catalog, frame(), t))
    assert [s.state for s in states[:-1]] == [InputState.SHED] * (config.inputs.resume_after_good_ticks - 1)
    assert "recovering" in states[0].reason
    assert states[-1].state is InputState.GOOD


def test_missing_extra_and_duplicate_names(setup, catalog):
    validator, frame, _ = setup
    t = _warm(validator, catalog, frame)
    names = list(catalog.names)
    values = frame()
    result = _feed(validator, catalog, values[1:], t + TICK_NS, names=names[1:])
    assert result.state is InputState.DEGRADED and "zone1_temp_degc bad (missing from the frame)" in result.reason
    extra = _feed(validator, catalog, np.append(frame(), 7.0), t + 2 * TICK_NS, names=[*names, "mystery_tag"])
    assert extra.state is InputState.GOOD  # an unknown extra tag is ignored
    dup = _feed(validator, catalog, frame(), t + 3 * TICK_NS, names=[names[1], *names[1:]])
    assert dup.state is InputState.DEGRADED and "appears twice" in dup.reason


def test_mismatched_lengths_and_bad_stamps_refuse_the_frame(setup, catalog):
    validator, frame, _ = setup
    t = _warm(validator, catalog, frame)
    short = _feed(validator, catalog, frame()[:-3], t + TICK_NS)
    assert "mismatched lengths: 49 names, 46 values" in short.reason
    assert "stamp repeated" in _feed(validator, catalog, frame(), t - TICK_NS).reason
    assert "stamp went backwards" in _feed(validator, catalog, frame(), t - 5 * TICK_NS).reason
    old = _feed(validator, catalog, frame(), t + 2 * TICK_NS, now=t + 10 * TICK_NS)
    assert "s old (limit 1296 s)" in old.reason


def test_a_frame_stamped_far_ahead_is_refused_and_the_plant_goes_on(setup, catalog):
    """A forger's stamp years ahead, taken, would make every genuine frame after it go backwards."""
    validator, frame, _ = setup
    t = _warm(validator, catalog, frame)
    ahead = _feed(validator, catalog, frame(), t + 10**6 * TICK_NS, now=t)
    assert "ahead of this node's clock (limit 1296 s)" in ahead.reason
    after = [_feed(validator, catalog, frame(), t + k * TICK_NS, now=t + k * TICK_NS) for k in range(1, 6)]
    assert not any("stamp" in a.reason for a in after) and after[-1].state is InputState.GOOD
    assert _feed(validator, catalog, frame(), t + 6 * TICK_NS, now=0).state is InputState.GOOD  # no clock yet


def test_a_frame_taken_under_a_forged_clock_does_not_hold_the_plant_behind_it_for_good(setup, catalog):
    """A frame ten days ahead taken while the node's clock was forged there too (a reviewer's
    attack: a second /clock writer and a frame near it): once the clock is back, the genuine
    frames behind it are taken again, not refused as going backwards for the next ten days."""
    validator, frame, _ = setup
    t = _warm(validator, catalog, frame)
    forged = t + 2000 * TICK_NS
    assert _feed(validator, catalog, frame(), forged, now=forged).state is InputState.GOOD
    assert "went backwards" in _feed(validator, catalog, frame(), t + TICK_NS, now=forged).reason
    back = _feed(validator, catalog, frame(), t + 2 * TICK_NS, now=t + 2 * TICK_NS)
    assert "stamp" not in back.reason


def test_stuck_values_are_bad_but_constant_setpoints_are_not(setup, catalog):
    validator, frame, config = setup
    t = 0
    stuck = frame()
    result = None
    for _ in range(config.inputs.stuck_ticks + 2):
        values = frame()
        values[0] = stuck[0]  # zone 1 thermocouple frozen
        values[catalog.index["coal_feed_01_tph"]] = 20.0  # a feeder held at one setpoint: fine
        t += TICK_NS
        result = _feed(validator, catalog, values, t)
    assert result is not None and "zone1_temp_degc bad (stuck at" in result.reason
    assert "coal_feed_01_tph" not in result.bad


def test_source_quality_flags_count_as_bad(setup, catalog):
    validator, frame, _ = setup
    t = _warm(validator, catalog, frame)
    quality = np.zeros(len(catalog.names), dtype=np.uint8)
    age = np.zeros(len(catalog.names))
    quality[1], age[1] = 1, 864.0  # stale from the DCS bridge: not received in its scan for two scans
    result = _feed(validator, catalog, frame(), t + TICK_NS, quality=quality, age_s=age)
    assert "zone2_temp_degc bad (stale: not received in its scan (864 s old))" in result.reason
    quality[1] = 3  # never received
    result = _feed(validator, catalog, frame(), t + 2 * TICK_NS, quality=quality)
    assert "zone2_temp_degc bad (never received from the source)" in result.reason
    quality[1] = 2  # the source's own bad flag
    result = _feed(validator, catalog, frame(), t + 3 * TICK_NS, quality=quality)
    assert "zone2_temp_degc bad for 3 reads (flagged by the source (quality 2))" in result.reason  # now shed


def test_non_critical_signals_are_held_or_drop_the_tick(setup, catalog):
    validator, frame, config = setup
    t = _warm(validator, catalog, frame)
    draft = catalog.index["furnace_pressure_pa"]  # measured, not a target and followed by no sum
    good = frame()
    _feed(validator, catalog, good, t)
    bad = frame()
    bad[draft] = np.nan
    held = _feed(validator, catalog, bad, t + TICK_NS)
    assert held.state is InputState.GOOD and held.values[draft] == pytest.approx(good[draft])
    document = copy.deepcopy(config.document)
    document["inputs"]["noncritical_bad"] = "drop"
    dropping = FrameValidator(catalog, config_from_document(document, catalog).inputs)
    _feed(dropping, catalog, good, 0)
    result = _feed(dropping, catalog, bad, TICK_NS)
    assert (
        result.state is InputState.DEGRADED
        and "furnace_pressure_pa bad (not a finite number); tick dropped" in result.reason
    )
