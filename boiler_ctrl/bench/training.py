"""``boiler-ctrl bench training``: training the default models (type C, search included) on the
history, with each target's fit against persistence and ridge on the same validation rows and the
certified duality gap it reached, and one run-time prediction with its affine form plus the
compensator update. Targets: training under 60 s on 2 cores; one prediction under 1 ms."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from boiler_ctrl.bench import machine_info, percentiles_s, write_results
from boiler_ctrl.core.catalog import Catalog
from boiler_ctrl.core.features import DataType
from boiler_ctrl.core.history import PlantHistory
from boiler_ctrl.core.predictor import OnlinePredictor
from boiler_ctrl.core.training import fit_models, grid_search, split_rows

TRAIN_TARGET_S, PREDICT_TARGET_S = 60.0, 1e-3


def run(history: PlantHistory, catalog: Catalog, out: Path) -> dict[str, Any]:
    start = time.perf_counter()
    train, val = split_rows(history, [0.85, 0.15])
    search = grid_search(history, catalog, DataType.C, train, val)
    model = fit_models(history, catalog, search, DataType.C, split_rows(history, [1.0])[0], source="bench")
    train_s = time.perf_counter() - start
    predictor = OnlinePredictor(model, catalog)
    timings = []
    for row in range(len(history)):
        t0 = time.perf_counter()
        predictor.observe(int(history.stamps_ns[row]), history.values[row])
        timings.append(time.perf_counter() - t0)
    predict = percentiles_s(np.array(timings[model.layout.window :]))
    results = {
        "rows": len(history),
        "train_s": train_s,
        "lags_chosen": search.lags,
        "fits": {
            name: {
                "validation_mse": fit.validation_mse,
                "persistence_mse": fit.persistence_mse,
                "ridge_mse": fit.ridge_mse,
                "beats_persistence": fit.beats_persistence,
                "duality_gap": fit.duality_gap,
            }
            for name, fit in zip(model.targets, model.fits, strict=True)
        },
        "rows_accounting": model.training["rows"],
        "predict": predict,
        "targets": {
            "train_under_60s": train_s < TRAIN_TARGET_S,
            "predict_p99_under_1ms": predict["p99_s"] < PREDICT_TARGET_S,
        },
        "machine": machine_info(),
    }
    markdown = (
        f"# Training and prediction benchmark\n\n{len(history)} rows, type C, lags searched, chosen {search.lags}\n\n"
        "| measure | value | target |\n|---|---|---|\n"
        f"| training, search included | {train_s:.1f} s | < 60 s |\n"
        f"| one prediction + compensator update, median / p99 | {predict['median_s'] * 1e6:.0f} / {predict['p99_s'] * 1e6:.0f} us | < 1 ms |\n"
        "\n| target | validation MSE | persistence MSE | ridge MSE | certified duality gap |\n|---|---|---|---|---|\n"
        + "".join(
            f"| {name} | {f['validation_mse']:.4g} | {f['persistence_mse']:.4g} | {f['ridge_mse']:.4g} | "
            f"{f['duality_gap']:.1e} |\n"
            for name, f in results["fits"].items()
        )
    )
    write_results(out, results, markdown)
    return results
