"""Re-identification: the validity region grows only by a bounded step, only where the
compensated errors stayed small, and says why for every side."""

from __future__ import annotations

import numpy as np
import pytest

from boiler_ctrl.core.catalog import Role
from boiler_ctrl.core.errors import DataError
from boiler_ctrl.core.model import ValidityRegion
from boiler_ctrl.core.reidentification import (
    Evidence,
    GrowthPolicy,
    Verdict,
    compensated_errors,
    grown_region,
)


def region(catalog, low: float, high: float) -> ValidityRegion:  # type: ignore[no-untyped-def]
    n = len(catalog.controllables)
    sums = {
        g.name: (low * len(g.members), high * len(g.members))
        for g in catalog.groups.values()
        if g.role is Role.CONTROLLABLE
    }
    return ValidityRegion(np.full(n, low), np.full(n, high), sums)


def evidence(catalog, rng, beyond_first: int, error_beyond: float) -> Evidence:  # type: ignore[no-untyped-def]
    """200 ticks inside [10, 20]; ``beyond_first`` more with the first controllable at 22..24."""
    n = len(catalog.controllables)
    inside = rng.uniform(10, 20, (200, n))
    outside = rng.uniform(10, 20, (beyond_first, n))
    outside[:, 0] = rng.uniform(22, 24, beyond_first)
    errors = np.concatenate([np.abs(rng.normal(1.0, 0.1, 200)), np.full(beyond_first, error_beyond)])
    return Evidence(np.vstack([inside, outside]), errors)


def decision(decisions, name, side):  # type: ignore[no-untyped-def]
    return next(d for d in decisions if d.name == name and d.side == side)


def test_a_side_grows_by_at_most_the_step_where_the_errors_stayed_small(small_catalog):
    rng = np.random.default_rng(1)
    previous, proposed = region(small_catalog, 10, 20), region(small_catalog, 10, 24)
    grown, decisions = grown_region(
        previous, proposed, evidence(small_catalog, rng, 40, 1.0), small_catalog, GrowthPolicy(max_step_fraction=0.1)
    )
    first = small_catalog.controllables[0]
    assert grown.upper[0] == pytest.approx(21.0)  # 10 % of the 10-wide span, not the data's 24
    assert decision(decisions, first, "high").verdict is Verdict.GREW
    assert "by the step" in decision(decisions, first, "high").reason
    # the others had no tick beyond: the data's wider proposal is not granted
    assert np.all(grown.upper[1:] == 20.0)
    assert decision(decisions, small_catalog.controllables[1], "high").verdict is Verdict.HELD


def test_a_side_is_held_where_the_errors_beyond_grew(small_catalog):
    rng = np.random.default_rng(2)
    previous, proposed = region(small_catalog, 10, 20), region(small_catalog, 10, 24)
    grown, decisions = grown_region(
        previous, proposed, evidence(small_catalog, rng, 40, 3.0), small_catalog, GrowthPolicy(max_error_ratio=1.5)
    )
    held = decision(decisions, small_catalog.controllables[0], "high")
    assert grown.upper[0] == 20.0 and held.verdict is Verdict.HELD
    assert held.error_ratio > 1.5 and "errors beyond" in held.reason


def test_too_few_ticks_beyond_are_no_evidence_and_a_shrinking_side_is_free(small_catalog):
    rng = np.random.default_rng(3)
    previous, proposed = region(small_catalog, 10, 20), region(small_catalog, 12, 24)
    grown, decisions = grown_region(
        previous, proposed, evidence(small_catalog, rng, 5, 1.0), small_catalog, GrowthPolicy(min_ticks=20)
    )
    assert (
        grown.upper[0] == 20.0
        and "5 ticks beyond" in decision(decisions, small_catalog.controllables[0], "high").reason
    )
    assert np.all(grown.lower == 12.0)  # more careful is always allowed
    assert decision(decisions, small_catalog.controllables[0], "low").verdict is Verdict.SHRANK


def test_without_ticks_inside_to_compare_with_nothing_grows_and_without_ticks_it_is_refused(small_catalog):
    n = len(small_catalog.controllables)
    far = Evidence(np.full((30, n), 50.0), np.ones(30))
    grown, decisions = grown_region(
        region(small_catalog, 10, 20), region(small_catalog, 10, 60), far, small_catalog, GrowthPolicy()
    )
    assert np.all(grown.upper == 20.0)
    assert all("no tick inside" in d.reason for d in decisions if d.side == "high")
    with pytest.raises(DataError, match="no valid prediction"):
        grown_region(
            region(small_catalog, 10, 20), region(small_catalog, 10, 60), Evidence(np.zeros((0, n)), np.zeros(0)),
            small_catalog, GrowthPolicy(),
        )  # fmt: skip


def test_compensated_errors_are_scaled_per_target():
    gain = np.zeros((2, 2, 3))
    gain[:, 0, 0] = 2.0
    offset = np.array([[1.0, 5.0], [1.0, 5.0]])
    u_next = np.array([[1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    y_next = np.array([[3.0, 7.0], [5.0, 5.0]])  # tick 0: target 1 off by 2; tick 1: exact
    errors = compensated_errors(gain, offset, u_next, y_next, scale=np.array([1.0, 2.0]))
    np.testing.assert_allclose(errors, [np.sqrt(0.5), 0.0])
