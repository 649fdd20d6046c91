"""Test moves for identification: designed, bounded, and never a command outside the limits."""

from __future__ import annotations

import copy
from dataclasses import replace

import numpy as np
import pytest

from boiler_ctrl.core.catalog import catalog_from_document
from boiler_ctrl.core.config import StepTestDesign, config_from_document
from boiler_ctrl.core.identification import (
    DROPPED,
    GbnSequence,
    output_excess,
    superimpose,
    widened,
    with_headroom,
)
from boiler_ctrl.core.margins import LimitContext
from boiler_ctrl.core.model import ValidityRegion
from boiler_ctrl.core.qp import OsqpController
from test.conftest import small_catalog_document
from test.core.test_qp import BASE_CONFIG, _random_problem


@pytest.fixture
def plant():  # type: ignore[no-untyped-def]
    catalog = catalog_from_document(small_catalog_document())
    return catalog, config_from_document(dict(BASE_CONFIG), catalog)


def test_gbn_moves_are_bounded_keep_fixed_sums_and_switch_as_designed(plant):
    catalog, config = plant
    signal = StepTestDesign(amplitude_moves=0.5, switch_probability=0.1, seed=3)
    sequence = GbnSequence(catalog, signal, fixed_sum_groups={"coal_feeders"})
    moves = np.array([sequence.next_move(config.move_limits) for _ in range(2000)])
    feeders = [catalog.controllables.index(m) for m in catalog.groups["coal_feeders"].members]
    dampers = [catalog.controllables.index(m) for m in catalog.groups["air_throttles"].members]
    np.testing.assert_allclose(moves[:, feeders].sum(axis=1), 0.0, atol=1e-9)  # the master's total is kept
    largest = sequence.largest_moves(config.move_limits)  # what the audit holds a recorded move to
    assert np.all(np.abs(moves) <= largest + 1e-12)
    np.testing.assert_allclose(np.abs(moves[:, dampers]).max(axis=0), largest[dampers])  # reached, not loose
    assert np.all(largest <= signal.amplitude_moves * config.move_limits * 2)
    assert np.abs(moves[:, dampers].sum(axis=1)).max() > 0  # total air is tested too (common mode)
    flips = np.mean(np.sign(moves[1:, dampers[0]]) != np.sign(moves[:-1, dampers[0]]))
    assert 0.05 < flips < 0.35  # mean hold of a few ticks: a GBN, not white noise


def test_a_test_move_never_leaves_bounds_move_limits_or_sums(plant):
    catalog, config = plant
    rng = np.random.default_rng(2)
    sequence = GbnSequence(catalog, StepTestDesign(amplitude_moves=1.0, seed=4), {"coal_feeders"})
    kept = 0
    for _ in range(40):
        gain, problem = _random_problem(catalog, rng)
        controller = OsqpController(catalog, config, gain)
        solution = controller.solve(problem)
        assert solution.accepted, solution.reason
        values, why = superimpose(controller.builder, problem, solution.values, sequence.next_move(config.move_limits))
        limits = controller.builder.bounds(problem)
        assert controller.builder.verify(values, problem, limits) == ""
        assert why.startswith(DROPPED) or why == ""
        kept += why == ""
    assert kept > 20  # most ticks carry their test move


def test_the_qp_leaves_room_for_the_ticks_test_move_so_it_is_kept_as_drawn(plant):
    """Where the floor sits exactly on the solution, a test move that lowers O2 is dropped; solved
    with headroom for that move (``with_headroom``), the same move is kept as drawn (its sign never
    chosen by the plant's state) and the prediction still keeps to the floor. The 20 problems are
    random; on this seed 13 of them drop the move without headroom, 4 with it."""
    catalog, _ = plant
    rng = np.random.default_rng(5)
    o2 = catalog.targets.index("o2_a")
    dampers = [catalog.controllables.index(m) for m in catalog.groups["air_throttles"].members]
    no_limits = LimitContext(*(np.zeros(len(catalog.targets)) for _ in range(4)))
    dropped_plain = kept_with_room = 0
    for k in range(20):
        gain, problem = _random_problem(catalog, rng)
        problem = replace(problem, limits=no_limits)
        free = OsqpController(catalog, config_from_document(dict(BASE_CONFIG), catalog), gain).solve(problem)
        document = copy.deepcopy(BASE_CONFIG)
        floor = float((gain @ free.values + problem.offset)[o2])  # the floor exactly where the solution is
        document["constraints"]["outputs"] = [{"signal": "o2_a", "min": floor}]
        config = config_from_document(document, catalog)
        controller = OsqpController(catalog, config, gain)
        builder = controller.builder
        move = np.zeros(gain.shape[1])
        move[dampers] = 0.3 * config.move_limits[dampers] * rng.choice([-1.0, 1.0], len(dampers))
        move[dampers] -= move[dampers].mean()  # within the throttles' band on their sum
        move *= -np.sign(gain[o2] @ move)  # this move lowers O2
        plain = controller.solve(problem)
        assert plain.accepted, plain.reason
        _, why_plain = superimpose(builder, problem, plain.values, move)
        dropped_plain += why_plain.startswith(DROPPED)
        roomy = controller.solve(with_headroom(builder, problem, move))
        assert roomy.accepted, roomy.reason
        values, why = superimpose(builder, problem, roomy.values, move)
        assert builder.verify(values, problem, builder.bounds(problem)) == ""
        assert (output_excess(builder, problem, values) <= 1e-6).all(), f"problem {k}: {why}"
        kept_with_room += why == ""
    # a move the repair has to clip (a bound, a move limit) is not the move the room was made for
    # and may still be dropped; most are kept
    assert dropped_plain >= 10 and 20 - kept_with_room < dropped_plain / 2, (kept_with_room, dropped_plain)


def test_a_move_that_cannot_be_superimposed_makes_no_room_and_keeps_every_margin(plant):
    """A forged recording's NaN, infinite or wrong-length test move: the margins stay as they were
    (a NaN effect would make every margin NaN, which the QP reads as none)."""
    catalog, _ = plant
    gain, problem = _random_problem(catalog, np.random.default_rng(7))
    margins = np.full(len(catalog.targets), 0.3)
    problem = replace(problem, limits=LimitContext(margins, margins.copy(), margins * 0, margins * 0))
    document = copy.deepcopy(BASE_CONFIG)
    document["constraints"]["outputs"] = [{"group": "flue_o2", "min": 2.0}]
    builder = OsqpController(catalog, config_from_document(document, catalog), gain).builder
    n_u = len(catalog.controllables)
    for move in (np.full(n_u, np.nan), np.full(n_u, np.inf), np.zeros(n_u + 1)):
        roomy = with_headroom(builder, problem, move)
        assert roomy.limits is not None
        np.testing.assert_array_equal(roomy.limits.margin_low, margins)
        np.testing.assert_array_equal(roomy.limits.margin_high, margins)


def test_the_region_widens_by_the_reach_on_each_side_and_for_each_sum(plant):
    catalog, _ = plant
    n = len(catalog.controllables)
    region = ValidityRegion(np.full(n, 10.0), np.full(n, 20.0), {"air_throttles": (80.0, 100.0)})
    grown = widened(region, catalog, np.full(n, 1.0))
    assert np.all(grown.lower == 9.0) and np.all(grown.upper == 21.0)
    members = len(catalog.groups["air_throttles"].members)
    assert grown.group_sums["air_throttles"] == (80.0 - members, 100.0 + members)
