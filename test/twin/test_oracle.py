"""The yardstick's true local gains: what the twin really does for a small move."""

from __future__ import annotations

import numpy as np

from boiler_ctrl.bench import control
from boiler_ctrl.core.config import load_config
from boiler_ctrl.twin.oracle import true_gains
from boiler_ctrl.twin.plant import BoilerTwin


def test_probed_gains_predict_the_response_to_a_combined_move(catalog):
    config = load_config(catalog)
    twin = BoilerTwin(catalog, 200, seed=5)
    for _ in range(30):
        _, frame = twin.step(None)
    u_now = frame[catalog.columns(catalog.controllables)]
    before = twin.tick
    gain, held = true_gains(twin, catalog, u_now, 0.25 * config.move_limits)
    assert twin.tick == before  # probing copies leaves the twin where it was
    move = np.random.default_rng(1).uniform(-0.5, 0.5, u_now.size) * config.move_limits
    probe = twin.copy()
    probe.step(u_now + move)
    actual = probe.process_values[catalog.columns(catalog.targets)]
    linear = held + gain @ move
    # locally linear: the superposed one-at-a-time gains explain a combined move to a few percent
    assert np.abs(actual - linear).max() <= 0.1 * np.abs(actual - held).max() + 1e-6


def test_bench_control_reports_every_run_and_the_fraction_of_oracle(catalog, model_file, tmp_path):
    from boiler_ctrl.core.model import load_model

    config = load_config(catalog)
    results = control.run(catalog, config, [("model", load_model(model_file, catalog), None)], 0.5, [3], tmp_path)
    seed = results["per_seed"][0]
    assert set(seed["runs"]) == set(control.RUNS)
    for name in ("controller", "true_gain_qp"):
        assert seed["runs"][name]["commands"] > 0 and seed["runs"][name]["commands_outside_limits"] == 0
        assert 0.0 <= seed["runs"][name]["o2_below_min_fraction"] <= 1.0
    assert set(seed["fraction_of_oracle"]) == {k.key for k in control.objective_kpis(catalog, config)}
    # the yardstick balances the zones at least as well as the learned controller
    assert seed["change"]["true_gain_qp"]["zone_temperatures_std"] < 0
    assert (tmp_path / "seed_3.png").stat().st_size > 0 and (tmp_path / "results.md").exists()


def test_bench_control_re_identifies_with_a_bounded_step_and_splits_the_plant_moves(catalog, model_file, tmp_path):
    from boiler_ctrl.core.model import load_model
    from boiler_ctrl.twin.simulate import simulate_history

    config = load_config(catalog)
    history = simulate_history(catalog, 10, seed=31)  # what model_file was trained on
    model = load_model(model_file, catalog)
    results = control.run(
        catalog, config, [("model", model, history)], 0.3, [3], tmp_path, identify_days=0.5, reidentify_days=0.5
    )
    seed = results["per_seed"][0]
    assert control.REIDENTIFIED in seed["fraction_of_oracle_by_run"]
    identified = load_model(tmp_path / "identified_model.json", catalog).validity
    again = load_model(tmp_path / "reidentified_model.json", catalog).validity
    span = identified.upper - identified.lower
    assert np.all(again.upper <= identified.upper + 0.1 * span + 1e-9)
    assert np.all(again.lower >= identified.lower - 0.1 * span - 1e-9)
    for name, run in seed["runs"].items():
        for group, split in run["plant_move_split_by_group"].items():
            assert split["commanded"] <= 1.0 + 1e-9, (name, group, split)  # the controller's own moves
    assert "Re-identification:" in (tmp_path / "results.md").read_text()


def test_bench_control_runs_the_second_plant_from_its_own_histories_and_reports_the_worst(tmp_path):
    """``--plant foreign --history-seeds``: each history simulated and trained on by itself, every
    run on the plant with a fuel master, and the worst case over histories and seeds."""
    from boiler_ctrl.twin.plants import PLANTS

    spec = PLANTS["foreign"]
    catalog = spec.catalog()
    config = spec.config(catalog)
    trials = []
    for h in (5, 6):
        history = spec.history(catalog, 6, h)
        trials.append((str(h), control.train_model(catalog, history, f"foreign {h}"), history))
    results = control.run(catalog, config, trials, 0.5, [3], tmp_path, spec=spec)
    assert set(results["trials"]) == {"5", "6"}
    worst = results["worst"]["controller"]
    assert set(worst["fraction_of_oracle"]) == {k.key for k in control.objective_kpis(catalog, config)}
    for trial in results["trials"].values():
        for name in ("controller", "true_gain_qp"):
            run = trial["per_seed"][0]["runs"][name]
            assert run["commands"] > 0 and run["commands_outside_limits"] == 0
    assert worst["commands_outside_limits"] == 0
    assert (tmp_path / "results.md").read_text().startswith("# Control benchmark on the foreign plant")
