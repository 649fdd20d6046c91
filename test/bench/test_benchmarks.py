"""The benchmarks run end to end on a small history and write what they measured."""

from __future__ import annotations

import json

import numpy as np

from boiler_ctrl.bench import optimizer, prediction
from boiler_ctrl.core.config import load_config
from boiler_ctrl.core.features import DataType
from boiler_ctrl.core.training import fit_models, grid_search, split_rows
from boiler_ctrl.twin.simulate import simulate_history


def test_prediction_benchmark_writes_the_table_and_pictures(catalog, tmp_path):
    history = simulate_history(catalog, 6, seed=5)
    results = prediction.run(history, catalog, tmp_path)
    models = [row["model"] for row in results["table"]]
    for family in ("SVR (linear)", "SVR (RBF)", "NN"):
        for data_type in "ABC":
            assert f"{family} {data_type}" in models
    assert "persistence" in models and "ridge C" in models
    measured = [row for row in results["table"] if "zone_temperatures_mse" in row]
    assert len(measured) == len(models) - sum("note" in row for row in results["table"])
    assert all(np.isfinite(row["zone_temperatures_mse"]) and row["zone_temperatures_mse"] > 0 for row in measured)
    assert all(np.isfinite(row["flue_o2_mse"]) for row in measured)
    # the paper predicts zones and O2; NOx, a target of this catalog, has no figure of the paper's
    assert results["paper_kinds"] == {"zone_temperatures": "zone_temperature", "flue_o2": "flue_o2", "flue_nox": ""}
    assert len(results["compensation"]["mse_reduction_pct"]["50"]) == len(catalog.targets)
    for name in ("results.json", "results.md", "window_study.png", "zone1_predicted_vs_actual.png"):
        assert (tmp_path / name).stat().st_size > 0


def test_prediction_benchmark_scores_every_group_of_another_plant(tmp_path):
    """A plant with other groups, names and kinds: every group scored, its source in the title,
    no paper figures beside quantities that are not the paper's."""
    from boiler_ctrl.core.catalog import catalog_from_document
    from boiler_ctrl.io.historian_csv import read_history_csv
    from boiler_ctrl.twin.foreign import catalog_document, write_historian_csv

    catalog = catalog_from_document(catalog_document(), source="foreign")
    write_historian_csv(tmp_path / "h.csv", 900, seed=3)
    history = read_history_csv(tmp_path / "h.csv", catalog)
    results = prediction.run(history, catalog, tmp_path / "out", source="h.csv")
    target_groups = [g for g, group in catalog.groups.items() if group.role.value == "target"]
    for row in results["table"]:
        if "note" not in row:
            assert all(np.isfinite(row[f"{g}_mse"]) for g in target_groups), row
    markdown = (tmp_path / "out" / "results.md").read_text()
    assert "on h.csv" in markdown and "twin" not in markdown
    paper_groups = [g for g, kind in results["paper_kinds"].items() if kind == "zone_temperature"]
    assert ("paper" in markdown.split("\n")[2]) == bool(paper_groups)


def test_optimizer_benchmark_compares_solvers_on_the_same_ticks(catalog, tmp_path):
    history = simulate_history(catalog, 6, seed=5)
    train, val = split_rows(history, [0.7, 0.3])
    search = grid_search(history, catalog, DataType.C, train, val, lags_grid=(1,))
    model = fit_models(history, catalog, search, DataType.C, train, source="test")
    config = load_config(catalog)
    results = optimizer.run(
        history, catalog, config, model, tmp_path, slsqp_every=40, heuristic_ticks=1, heuristic_budget_s=0.5
    )
    assert set(results["solvers"]) == {"osqp", "ipc_clarabel", "slsqp", "de", "pso", "ga"}
    assert results["solvers"]["osqp"]["n"] == results["solvers"]["ipc_clarabel"]["n"] == results["ticks"]
    assert results["osqp_max_relative_gap_to_ipc"] < 1e-3
    assert 0.5 <= results["osqp_certified_fraction"] <= 1.0
    assert results["osqp_iterations_median"] <= results["osqp_iterations_p99"]
    saved = json.loads((tmp_path / "results.json").read_text())
    for key in (
        "median_s",
        "p99_s",
        "objective_mean",
        "objective_min",
        "objective_max",
        "objective_std",
        "converged_fraction",
    ):
        assert key in saved["solvers"]["osqp"]
    assert (tmp_path / "objective_per_tick.png").stat().st_size > 0


def test_big_csv_bench_reads_the_export_it_writes_as_train_and_run_do(catalog, tmp_path):
    """A small export (2 MB) through the same code as the 2 GB one: each read path in its own child
    process, with the window it is given, and the export deleted after."""
    from boiler_ctrl.bench import training
    from boiler_ctrl.io.historian_csv import CsvFormat, read_history_csv

    export = tmp_path / "export.csv"
    rows = training.write_big_csv(export, catalog, 2 * 10**6)
    history = read_history_csv(export, catalog)
    assert len(history) == rows and export.stat().st_size >= 2 * 10**6
    assert np.all(np.diff(history.stamps_ns) == round(catalog.tick_s * 1e9))
    assert len(np.unique(history.values[:, 0])) > len(history) // 2  # repeats of the twin's days differ

    results = training.run_big_csv(catalog, None, tmp_path / "out", 0.002, CsvFormat(max_rows=500))
    big = results["big_csv"]
    assert big["rows_kept"] == 500 and big["rows_written"] > 500
    for route in ("train", "run_source_csv"):
        read = big["reads"][route]
        assert read["rows"] == 500 and read["peak_rss_bytes"] >= read["baseline_rss_bytes"] > 0
        assert read["read_s"] > 0
    assert not (tmp_path / "out" / training.BIG_CSV_NAME).exists()
    assert "run source csv" in (tmp_path / "out" / "results.md").read_text()
