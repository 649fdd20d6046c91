from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np
import pytest

from boiler_ctrl.bench.optimizer import _clarabel, penalised_objective
from boiler_ctrl.core.catalog import catalog_from_document
from boiler_ctrl.core.config import config_from_document
from boiler_ctrl.core.errors import ConfigError
from boiler_ctrl.core.margins import LimitContext
from boiler_ctrl.core.model import ValidityRegion
from boiler_ctrl.core.qp import OsqpController, QPBuilder, SolveStatus, TickProblem, objective_value
from boiler_ctrl.core.reasons import ReasonCode
from boiler_ctrl.core.setup import LIMIT_TOL
from test.conftest import small_catalog_document

BASE_CONFIG: dict[str, Any] = {
    "schema": "boiler_ctrl.controller/1",
    "compensation_window": 10,
    "objective": {
        "balance": [
            {"group": "zone_temperatures", "weight": 1.0, "scale_per_unit": 10.0},
            {"group": "flue_o2", "weight": 1.0, "scale_per_unit": 0.1},
        ],
        "level": [
            {"group": "zone_temperatures", "direction": "maximize", "weight": 1.0, "scale_per_unit": 10.0},
            {"group": "flue_o2", "direction": "minimize", "weight": 1.0, "scale_per_unit": 0.1},
        ],
        "move_suppression": 0.05,
    },
    "constraints": {
        "sums": [
            {"group": "coal_feeders", "equals_signal": "coal_dem"},
            {"group": "air_throttles", "band_fraction_of_current": 0.05},
        ],
        "outputs": [{"group": "flue_o2", "min": 2.0}],
    },
    "solver": {"eps_abs": 1e-4, "eps_rel": 1e-4},
}


@pytest.fixture
def plant():  # type: ignore[no-untyped-def]
    catalog = catalog_from_document(small_catalog_document())
    return catalog, config_from_document(copy.deepcopy(BASE_CONFIG), catalog)


def _random_problem(catalog, rng, gain_scale=1.0):  # type: ignore[no-untyped-def]
    n_y, n_u = len(catalog.targets), len(catalog.controllables)
    gain = rng.normal(0, gain_scale, (n_y, n_u))
    gain[4:] *= 0.01  # O2 rows: small gains, as O2 is in percent
    u_now = rng.uniform(catalog.controllable_lower + 2, catalog.controllable_upper - 2)
    frame = (catalog.valid_min + catalog.valid_max) / 2
    feeders = [catalog.controllables.index(m) for m in catalog.groups["coal_feeders"].members]
    frame[catalog.index["coal_dem"]] = u_now[feeders].sum() + rng.uniform(-5, 5)
    predicted_now = np.concatenate([rng.normal(1200, 20, 4), rng.normal(3.5, 0.3, 2)])
    offset = predicted_now - gain @ u_now
    return gain, TickProblem(offset, u_now, frame)


def _interior_point_objective(b, problem):  # type: ignore[no-untyped-def]
    """Clarabel's optimum of the same tick, as the objective every solver is judged by, and its status."""
    u_ipc, _, status = _clarabel(b, problem, b.bounds(problem))
    return penalised_objective(b, u_ipc, problem), status


def test_small_qp_with_a_known_solution(plant):
    catalog, _ = plant
    document = copy.deepcopy(BASE_CONFIG)
    document["objective"] = {
        "level": [{"group": "flue_o2", "direction": "minimize", "weight": 1.0, "scale_per_unit": 1.0}],
        "move_suppression": 2.0,
    }
    document["constraints"] = {"sums": [], "outputs": []}
    document["solver"] = {"eps_abs": 1e-10, "eps_rel": 1e-10}  # interior optimum: no active set to polish
    config = config_from_document(document, catalog)
    gain = np.zeros((len(catalog.targets), len(catalog.controllables)))
    damper = catalog.controllables.index("damper_0")
    gain[4:, damper] = 0.5  # both O2 sides rise 0.5 % per % of damper 0
    u_now = (catalog.controllable_lower + catalog.controllable_upper) / 2
    problem = TickProblem(np.full(len(catalog.targets), 3.0), u_now, (catalog.valid_min + catalog.valid_max) / 2)
    solution = OsqpController(catalog, config, gain).solve(problem)
    # minimise 2 (du / 4)^2 + 0.5 du  ->  du* = -0.5 * 16 / 4 = -2 (inside the move limit of 4)
    expected = u_now.copy()
    expected[damper] -= 2.0
    assert solution.accepted, solution.reason
    np.testing.assert_allclose(solution.values, expected, atol=1e-7)


def test_random_instances_respect_every_limit_and_agree_with_the_interior_point_solver(plant):
    catalog, config = plant
    rng = np.random.default_rng(7)
    solved = 0
    for _ in range(60):
        gain, problem = _random_problem(catalog, rng)
        controller = OsqpController(catalog, config, gain)
        solution = controller.solve(problem)
        u = solution.values
        b = controller.builder
        limits = b.bounds(problem)
        assert np.all(u >= catalog.controllable_lower - LIMIT_TOL) and np.all(
            u <= catalog.controllable_upper + LIMIT_TOL
        )
        assert np.all(np.abs(u - problem.u_now) <= config.move_limits + LIMIT_TOL)
        for row, low, high in zip(b.sum_matrix, limits.sum_lo, limits.sum_hi, strict=True):
            assert low - LIMIT_TOL * max(1, abs(low)) <= row @ u <= high + LIMIT_TOL * max(1, abs(high))
        if not solution.accepted:
            np.testing.assert_array_equal(u, problem.u_now)
            continue
        solved += 1
        j_ipc, status = _interior_point_objective(b, problem)
        assert status == "Solved"
        j_osqp = penalised_objective(b, u, problem)
        assert abs(j_osqp - j_ipc) <= 1e-4 * max(1.0, abs(j_ipc))
    assert solved >= 55


def test_infeasible_configurations_are_refused_in_words(plant):
    catalog, _ = plant
    frozen = copy.deepcopy(BASE_CONFIG)
    frozen["constraints"]["move_limits"] = {f"feeder_{i}": 0 for i in range(8)}
    with pytest.raises(ConfigError, match="every member of group 'coal_feeders' has a move limit of 0"):
        config_from_document(frozen, catalog)
    document = small_catalog_document()
    for s in document["signals"]:
        if s["name"] == "coal_dem":
            s["valid"] = [0, 20]  # eight feeders of at least 4 t/h can never sum below 32
    tight = catalog_from_document(document)
    with pytest.raises(ConfigError, match=r"never meets what the bounds allow \[32, 320\]"):
        config_from_document(copy.deepcopy(BASE_CONFIG), tight)
    unknown = copy.deepcopy(BASE_CONFIG)
    unknown["constraints"]["sums"][0]["group"] = "mills"
    with pytest.raises(ConfigError, match="unknown group 'mills'"):
        config_from_document(unknown, catalog)


def test_forced_solver_failures_fall_back_to_holding(plant):
    catalog, config = plant
    rng = np.random.default_rng(3)
    gain, problem = _random_problem(catalog, rng)
    controller = OsqpController(catalog, config, gain)
    controller.update_settings(max_iter=1, polishing=False)
    solution = controller.solve(problem)
    assert not solution.accepted and solution.status is SolveStatus.MAX_ITER
    assert solution.code is ReasonCode.MAX_ITER
    np.testing.assert_array_equal(solution.values, problem.u_now)

    broken = TickProblem(
        np.where(np.arange(len(problem.offset)) == 0, np.nan, problem.offset), problem.u_now, problem.frame
    )
    solution = OsqpController(catalog, config, gain).solve(broken)
    assert not solution.accepted and solution.status is SolveStatus.INVALID_INPUT
    assert solution.code is ReasonCode.INVALID_INPUT


def test_current_values_outside_bounds_beyond_one_move_hold(plant):
    catalog, config = plant
    gain, problem = _random_problem(catalog, np.random.default_rng(4))
    u_now = problem.u_now.copy()
    u_now[0] = catalog.controllable_lower[0] - 3 * config.move_limits[0]
    solution = OsqpController(catalog, config, gain).solve(TickProblem(problem.offset, u_now, problem.frame))
    assert not solution.accepted and solution.status is SolveStatus.INFEASIBLE
    assert solution.code is ReasonCode.NO_ROOM and "feeder_0" in solution.reason


def test_a_tick_is_solved_alike_whatever_was_solved_before(plant):
    """An audit must re-derive any tick from the recording alone, also when a recorder restart lost
    the ticks before it: so a decision may not depend on OSQP's warm start or adapted rho."""
    catalog, config = plant
    rng = np.random.default_rng(11)
    gain, problem = _random_problem(catalog, rng)
    ticks = []
    offset = problem.offset.copy()
    for _ in range(30):
        offset = offset + rng.normal(0, 0.5, offset.shape)
        ticks.append(TickProblem(offset.copy(), problem.u_now, problem.frame))
    running = OsqpController(catalog, config, gain)
    for k, tick in enumerate(ticks):
        after_history = running.solve(tick)
        alone = OsqpController(catalog, config, gain).solve(tick)
        assert after_history.accepted == alone.accepted, k
        assert np.array_equal(after_history.values, alone.values), k
        assert after_history.iterations == alone.iterations, k


def test_a_certified_gap_bounds_the_distance_to_the_interior_point_optimum(plant):
    catalog, config = plant
    rng = np.random.default_rng(21)
    certified = 0
    for _ in range(30):
        gain, problem = _random_problem(catalog, rng)
        controller = OsqpController(catalog, config, gain)
        solution = controller.solve(problem)
        assert solution.accepted, solution.reason
        if solution.optimality_gap == math.inf:
            continue
        certified += 1
        assert 0 <= solution.optimality_gap <= config.solver.optimality_tol
        b = controller.builder
        j_ipc, status = _interior_point_objective(b, problem)
        assert status == "Solved"
        j_osqp = penalised_objective(b, solution.values, problem)
        # Clarabel itself is accurate to about 1e-8; the gap covers the rest
        assert j_osqp - j_ipc <= solution.optimality_gap + 1e-7 * max(1.0, abs(j_ipc))
    assert certified >= 20


def test_an_uncertified_first_pass_is_refined_and_still_agrees_with_the_interior_point_solver(plant):
    catalog, config = plant
    rng = np.random.default_rng(5)
    for _ in range(10):
        gain, problem = _random_problem(catalog, rng)
        # without polishing an ADMM point is never stationary to 1e-7, so it cannot be certified
        first_pass = OsqpController(catalog, config, gain)
        first_pass.update_settings(polishing=False)
        b = first_pass.builder
        q, lo, hi = b.vectors(problem, b.bounds(problem))
        first_pass._solver.update(q=q, l=lo, u=hi)
        first_iterations = first_pass._solver.solve(raise_error=False).info.iter
        controller = OsqpController(catalog, config, gain)
        controller.update_settings(polishing=False)
        refined = controller.solve(problem)
        assert refined.accepted, refined.reason
        assert refined.optimality_gap == math.inf
        assert refined.iterations > first_iterations  # the second pass ran
        j_ipc, _ = _interior_point_objective(b, problem)
        assert abs(penalised_objective(b, refined.values, problem) - j_ipc) <= 1e-4 * max(1.0, abs(j_ipc))


def test_one_sum_row_per_group_and_no_side_the_box_already_enforces(plant):
    catalog, config = plant
    rng = np.random.default_rng(9)
    gain, problem = _random_problem(catalog, rng)
    n_u = len(catalog.controllables)
    dampers = [catalog.controllables.index(m) for m in catalog.groups["air_throttles"].members]
    validity = ValidityRegion(
        catalog.controllable_lower.copy(),
        catalog.controllable_upper.copy(),
        {"air_throttles": (0.0, float(problem.u_now[dampers].sum()) * 1.02)},
    )
    b = QPBuilder(catalog, config, gain, validity)
    assert [r.group for r in b.sum_rows] == ["coal_feeders", "air_throttles"]
    limits = b.bounds(problem)
    current = problem.u_now[dampers].sum()
    # band of 5 % from the configuration, upper end cut to 2 % by the validity range
    assert limits.sum_lo[1] == pytest.approx(max(current * 0.95, b.sum_matrix[1] @ limits.box_lo))
    assert limits.sum_hi[1] == pytest.approx(min(current * 1.02, b.sum_matrix[1] @ limits.box_hi))
    _, lo, hi = b.vectors(problem, limits)
    row = n_u + b.n_s + 1
    reach_lo = b.sum_matrix[1] @ limits.box_lo
    assert (lo[row] == -math.inf) == (limits.sum_lo[1] <= reach_lo + 1e-9)
    assert hi[row] == pytest.approx(limits.sum_hi[1] - current)
    # only finite output limits have rows: the O2 minimum gives one row per O2 side
    assert b.A.shape[0] == n_u + b.n_s + len(b.sum_rows) + 2


def test_the_matrix_form_of_the_objective_equals_the_configured_terms(plant):
    catalog, config = plant
    rng = np.random.default_rng(13)
    gain, problem = _random_problem(catalog, rng)
    b = QPBuilder(catalog, config, gain)
    for _ in range(20):
        u = problem.u_now + rng.uniform(-1, 1, b.n_u) * b.moves
        predicted = gain @ u + problem.offset
        assert b.objective(predicted, u, problem.u_now) == pytest.approx(
            objective_value(config, b.limits, predicted, u, problem.u_now), rel=1e-12, abs=1e-12
        )


def test_unknown_or_mistyped_solver_settings_are_refused(plant):
    catalog, _ = plant
    document = copy.deepcopy(BASE_CONFIG)
    document["solver"]["polish"] = True
    with pytest.raises(ConfigError, match=r"solver: unknown keys \['polish'\]"):
        config_from_document(document, catalog)
    document = copy.deepcopy(BASE_CONFIG)
    document["solver"]["check_dualgap"] = "yes"
    with pytest.raises(ConfigError, match=r"solver\.check_dualgap must be true or false"):
        config_from_document(document, catalog)


def test_a_group_with_two_sum_constraints_is_refused(plant):
    catalog, _ = plant
    document = copy.deepcopy(BASE_CONFIG)
    document["constraints"]["sums"].append({"group": "air_throttles", "band_fraction_of_current": 0.2})
    with pytest.raises(ConfigError, match="group 'air_throttles' already has a sum constraint"):
        config_from_document(document, catalog)


@pytest.mark.parametrize(
    "constraints",
    [
        {"sums": [], "outputs": []},
        {"sums": [], "outputs": [{"group": "zone_temperatures", "min": 1100.0, "max": 1300.0}]},
        {
            "sums": [{"group": "air_throttles", "band_fraction_of_current": 0.05}],
            "outputs": [{"signal": "o2_a", "min": 2.0}],
        },
    ],
    ids=["nothing", "two-sided outputs only", "one band, one output"],
)
def test_other_constraint_sets_solve_inside_every_limit(plant, constraints):
    catalog, _ = plant
    document = copy.deepcopy(BASE_CONFIG)
    document["constraints"] = constraints
    config = config_from_document(document, catalog)
    rng = np.random.default_rng(17)
    for _ in range(10):
        gain, problem = _random_problem(catalog, rng)
        controller = OsqpController(catalog, config, gain)
        solution = controller.solve(problem)
        assert solution.accepted, solution.reason
        b = controller.builder
        assert b.verify(solution.values, problem, b.bounds(problem)) == ""
        j_ipc, _ = _interior_point_objective(b, problem)
        assert abs(penalised_objective(b, solution.values, problem) - j_ipc) <= 1e-4 * max(1.0, abs(j_ipc))


def test_an_output_floor_is_held_with_its_margin_of_error_spreads(plant):
    """O2 is pushed down to its floor; with margin_sigma k and a spread s the predicted O2 stops at
    floor + k s, so the true O2 (prediction plus an error of spread s) keeps to the floor."""
    catalog, _ = plant
    document = copy.deepcopy(BASE_CONFIG)
    document["objective"] = {
        "level": [{"group": "flue_o2", "direction": "minimize", "weight": 1.0, "scale_per_unit": 0.1}],
        "move_suppression": 0.01,
    }
    document["constraints"] = {"sums": [], "outputs": [{"group": "flue_o2", "min": 2.0, "margin_sigma": 2.0}]}
    config = config_from_document(document, catalog)
    gain = np.zeros((len(catalog.targets), len(catalog.controllables)))
    gain[4:, catalog.controllables.index("damper_0")] = 0.5
    u_now = (catalog.controllable_lower + catalog.controllable_upper) / 2
    frame = (catalog.valid_min + catalog.valid_max) / 2
    offset = np.full(len(catalog.targets), 2.5) - gain @ u_now  # O2 at 2.5 % now
    spread = np.zeros(len(catalog.targets))
    spread[4:] = 0.1
    for limits, floor in ((None, 2.0), (LimitContext.from_spread(config, spread), 2.2)):
        solution = OsqpController(catalog, config, gain).solve(TickProblem(offset, u_now, frame, limits))
        assert solution.accepted, solution.reason
        predicted = gain @ solution.values + offset
        np.testing.assert_allclose(predicted[4:], floor, atol=1e-3)


def test_a_value_outside_the_validity_region_is_steered_back_by_up_to_a_move(plant):
    """The outside report: under a DCS master that rescales the feeders, "outside the region: hold
    or move back" let them ratchet out of the trained range and stay there. Now the box itself
    moves such a value back: a full move limit per tick, or onto the edge when that is nearer."""
    catalog, config = plant
    rng = np.random.default_rng(6)
    gain, problem = _random_problem(catalog, rng)
    u_now = problem.u_now.copy()
    far, near = catalog.controllables.index("damper_0"), catalog.controllables.index("damper_1")
    lower, upper = catalog.controllable_lower.copy(), catalog.controllable_upper.copy()
    lower[[far, near]], upper[[far, near]] = 35.0, 75.0  # dampers: bounds 15-95, trained 35-75
    move = config.move_limits
    u_now[far] = upper[far] + 3 * move[far]  # three moves above the region
    u_now[near] = lower[near] - 0.25 * move[near]  # a quarter move below it
    validity = ValidityRegion(lower, upper, {})
    solution = OsqpController(catalog, config, gain, validity).solve(TickProblem(problem.offset, u_now, problem.frame))
    assert solution.accepted, solution.reason
    assert solution.values[far] <= u_now[far] - move[far] + 1e-9  # a full move back
    assert solution.values[near] >= lower[near] - 1e-9  # back onto the region


def test_a_tick_the_first_passes_cannot_finish_gets_a_pass_scaled_for_its_own_cost(plant):
    """OSQP scales the cost at setup; set up once with q = 0, a tick with an active soft output
    limit once needed 48,395 iterations (4,950 with its own scale) and ended as a max_iter hold."""
    catalog, _ = plant
    document = copy.deepcopy(BASE_CONFIG)
    document["solver"] = {"eps_abs": 1e-5, "eps_rel": 1e-5, "max_iter": 40}
    config = config_from_document(document, catalog)
    rng = np.random.default_rng(3)
    solved_late = 0
    for _ in range(20):
        gain, problem = _random_problem(catalog, rng)
        solution = OsqpController(catalog, config, gain).solve(problem)
        if solution.iterations > 2 * 40:  # both ordinary passes ran out
            assert solution.accepted, solution.reason
            solved_late += 1
    assert solved_late > 0


def test_the_solver_time_limit_is_a_share_of_the_tick_not_of_a_busy_machine(catalog):
    """A 0.05 s wall-clock limit made 1-2 holds in every few hundred ticks on a loaded machine
    (load 10 on 2 cores): a tick is 432 s, so the limit is a share of it."""
    from boiler_ctrl.core.config import SOLVER_PASSES, load_config

    config = load_config(catalog)
    gain = np.zeros((len(catalog.targets), len(catalog.controllables)))
    controller = OsqpController(catalog, config, gain)
    per_pass = controller._settings["time_limit"]
    assert per_pass == pytest.approx(config.solver.time_limit_fraction_of_tick * catalog.tick_s / SOLVER_PASSES)
    assert per_pass >= 1.0  # seconds: far beyond what a loaded machine adds to a millisecond solve


def test_a_configuration_recorded_with_the_old_time_limit_still_loads(catalog):
    import yaml

    from boiler_ctrl.core.config import DEFAULT_CONFIG_PATH, SOLVER_PASSES, config_from_document

    document = yaml.safe_load(DEFAULT_CONFIG_PATH.read_text())
    del document["solver"]["time_limit_fraction_of_tick"]
    document["solver"]["time_limit_s"] = 0.05
    config = config_from_document(document, catalog)
    assert config.solver.time_limit_s(catalog.tick_s) == pytest.approx(0.05)
    assert SOLVER_PASSES * 0.05 / catalog.tick_s == pytest.approx(config.solver.time_limit_fraction_of_tick)


def _validity_of(catalog, lower, upper, sums):  # type: ignore[no-untyped-def]
    return ValidityRegion(np.array(lower, dtype=float), np.array(upper, dtype=float), sums)


def test_a_group_sum_outside_its_trained_range_is_steered_back_like_a_value(plant):
    """After a restart the dampers' sum sat below its trained range for 2.3 days, the middle
    dampers on their own validity bounds: the sum is now made to move back, as far as the box goes."""
    catalog, config = plant
    n_u = len(catalog.controllables)
    dampers = [catalog.controllables.index(m) for m in catalog.groups["air_throttles"].members]
    u_now = (catalog.controllable_lower + catalog.controllable_upper) / 2
    u_now[dampers] = 40.0  # each inside its own range [35, 80], the sum (240) below the trained 300
    validity = _validity_of(catalog, np.full(n_u, 5.0), np.full(n_u, 80.0), {"air_throttles": (300.0, 400.0)})
    for d in dampers:
        validity.lower[d] = 35.0
    document = copy.deepcopy(BASE_CONFIG)
    document["constraints"]["sums"][1]["band_fraction_of_current"] = 0.5  # the band leaves room
    config = config_from_document(document, catalog)
    gain = np.zeros((len(catalog.targets), n_u))
    frame = (catalog.valid_min + catalog.valid_max) / 2
    frame[catalog.index["coal_dem"]] = u_now[
        [catalog.controllables.index(m) for m in catalog.groups["coal_feeders"].members]
    ].sum()
    problem = TickProblem(np.full(len(catalog.targets), 1000.0), u_now, frame)
    solution = OsqpController(catalog, config, gain, validity).solve(problem)
    assert solution.accepted, solution.reason
    moved = solution.values[dampers].sum() - u_now[dampers].sum()
    assert moved == pytest.approx(config.move_limits[dampers].sum(), rel=1e-6)  # a full move limit each


def test_a_total_the_dcs_holds_is_never_moved_by_the_steer_back(plant):
    """One total-coal controllable whose group's band is 0 (a DCS without a master demand tag):
    below its trained range, the advice used to move it by up to 0.75 of a move limit."""
    document = small_catalog_document(feeders=1)
    document["groups"]["coal_feeders"] = ["feeder_0"]
    catalog = catalog_from_document(document)
    config_document = copy.deepcopy(BASE_CONFIG)
    config_document["constraints"]["sums"][0] = {"group": "coal_feeders", "band_fraction_of_current": 0.0}
    config = config_from_document(config_document, catalog)
    n_u = len(catalog.controllables)
    u_now = (catalog.controllable_lower + catalog.controllable_upper) / 2
    feeder = catalog.controllables.index("feeder_0")
    u_now[feeder] = 10.0
    validity = _validity_of(catalog, np.full(n_u, 5.0), np.full(n_u, 90.0), {})
    validity.lower[feeder] = 20.0  # the total coal below where the model was trained
    gain = np.zeros((len(catalog.targets), n_u))
    gain[:, feeder] = 5.0  # the objective would like more coal
    frame = (catalog.valid_min + catalog.valid_max) / 2
    solution = OsqpController(catalog, config, gain, validity).solve(
        TickProblem(np.full(len(catalog.targets), 1000.0), u_now, frame)
    )
    assert solution.accepted, solution.reason
    assert solution.values[feeder] == pytest.approx(u_now[feeder], abs=1e-9)


def test_the_masters_demand_wins_over_the_feeders_steer_back(plant):
    """A feeder below its trained range is steered back within the demand the master sets: the
    other feeders give way, the total stays the demand."""
    catalog, config = plant
    n_u = len(catalog.controllables)
    feeders = [catalog.controllables.index(m) for m in catalog.groups["coal_feeders"].members]
    u_now = (catalog.controllable_lower + catalog.controllable_upper) / 2
    u_now[feeders] = 20.0
    u_now[feeders[0]] = 6.0
    validity = _validity_of(catalog, np.full(n_u, 5.0), np.full(n_u, 90.0), {})
    validity.lower[feeders] = 10.0
    frame = (catalog.valid_min + catalog.valid_max) / 2
    frame[catalog.index["coal_dem"]] = u_now[feeders].sum()
    gain = np.zeros((len(catalog.targets), n_u))
    solution = OsqpController(catalog, config, gain, validity).solve(
        TickProblem(np.full(len(catalog.targets), 1000.0), u_now, frame)
    )
    assert solution.accepted, solution.reason
    assert solution.values[feeders].sum() == pytest.approx(u_now[feeders].sum(), abs=1e-6)
    assert solution.values[feeders[0]] == pytest.approx(u_now[feeders[0]] + config.move_limits[feeders[0]])
