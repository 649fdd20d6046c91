"""``boiler-ctrl bench training``: training the default models (type C, search included) on the
history, with each target's fit against persistence and ridge on the same validation rows and the
certified duality gap it reached, and one run-time prediction with its affine form plus the
compensator update. Targets: training under 60 s on 2 cores; one prediction under 1 ms.

``--big-csv GB`` instead: a historian export of that size, generated in the out folder as it is
written, read the way ``train --csv`` and ``run --source csv`` read it, each in a child process of
its own so that its peak RSS is that path's alone. Target: a peak below 3x the numbers read plus
300 MB (issue #24)."""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from boiler_ctrl.bench import machine_info, percentiles_s, write_results
from boiler_ctrl.core.catalog import Catalog, load_catalog
from boiler_ctrl.core.errors import DataError
from boiler_ctrl.core.features import DataType
from boiler_ctrl.core.history import NS_PER_S, PlantHistory, iso_from_ns
from boiler_ctrl.core.predictor import OnlinePredictor
from boiler_ctrl.core.tagmap import load_historian_columns
from boiler_ctrl.core.training import train_models
from boiler_ctrl.io.historian_csv import TIMESTAMP_COLUMN, CsvFormat
from boiler_ctrl.io.source import load_history

TRAIN_TARGET_S, PREDICT_TARGET_S = 30.0, 1e-3  # issue 21: under 30 s on 2 cores; one prediction < 1 ms
BIG_CSV_NAME = "big_export.csv"
READ_FACTOR, READ_OVERHEAD_BYTES = 3, 300 * 10**6  # the target: peak RSS < 3x the numbers + 300 MB
BIG_CSV_TWIN_DAYS = 7.0  # of the twin, repeated with the clock running on
READ_ROUTES = ("train", "run_source_csv")


def run(history: PlantHistory, catalog: Catalog, out: Path) -> dict[str, Any]:
    start = time.perf_counter()
    model, search = train_models(history, catalog, DataType.C, source="bench")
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
                "test_mse": fit.verdict_mse,
                "compensation_window": fit.compensation_window,
                "interior": fit.interior,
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
            "train_under_30s": train_s < TRAIN_TARGET_S,
            "predict_p99_under_1ms": predict["p99_s"] < PREDICT_TARGET_S,
        },
        "machine": machine_info(),
    }
    markdown = (
        f"# Training and prediction benchmark\n\n{len(history)} rows, type C, lags searched, chosen {search.lags}\n\n"
        "| measure | value | target |\n|---|---|---|\n"
        f"| training, search included | {train_s:.1f} s | < {TRAIN_TARGET_S:.0f} s: {_met(train_s < TRAIN_TARGET_S)} |\n"
        f"| one prediction + compensator update, median / p99 | {predict['median_s'] * 1e6:.0f} / "
        f"{predict['p99_s'] * 1e6:.0f} us | p99 < 1 ms: {_met(predict['p99_s'] < PREDICT_TARGET_S)} |\n"
        f"\nVerdict on {search.verdict_rows} test rows ({search.verdict_on}); persistence and ridge on the same rows.\n"
        "\n| target | S | validation MSE | test MSE (as run) | persistence MSE | ridge MSE | certified duality gap |\n"
        "|---|---|---|---|---|---|---|\n"
        + "".join(
            f"| {name} | {f['compensation_window']} | {f['validation_mse']:.4g} | {f['test_mse']:.4g} | "
            f"{f['persistence_mse']:.4g} | {f['ridge_mse']:.4g} | {f['duality_gap']:.1e} |\n"
            for name, f in results["fits"].items()
        )
    )
    write_results(out, results, markdown)
    return results


def run_big_csv(
    catalog: Catalog,
    catalog_path: str | None,
    out: Path,
    gigabytes: float,
    fmt: CsvFormat,
    progress: Callable[[int], None] | None = None,
) -> dict[str, Any]:
    """Write a historian export of ``gigabytes`` (10**9 bytes) to ``out``, then read it as
    ``train --csv`` and as ``run --source csv`` do, each in a child process (with ``fmt``'s window
    and line limit), and report their peak RSS and time against the target. The export is deleted
    after. Raises DataError when a child could not read it."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / BIG_CSV_NAME
    path.unlink(missing_ok=True)
    started = time.perf_counter()
    rows = write_big_csv(path, catalog, round(gigabytes * 10**9), progress=progress)
    write_s = time.perf_counter() - started
    size = path.stat().st_size
    # what a child reads with: the window and the line limit (the export's format is the default)
    reading = {"since_ns": fmt.since_ns, "until_ns": fmt.until_ns, "max_rows": fmt.max_rows}
    reading["max_line_chars"] = fmt.max_line_chars
    try:
        reads = {route: _read_in_child(route, path, catalog_path, reading) for route in READ_ROUTES}
    finally:
        path.unlink(missing_ok=True)
    kept = reads["train"]["rows"]
    numbers = kept * (len(catalog.names) + 1) * 8  # float64 values and the int64 stamp of each row kept
    target = READ_FACTOR * numbers + READ_OVERHEAD_BYTES
    results = {
        "big_csv": {
            "bytes": size,
            "rows_written": rows,
            "signals": len(catalog.names),
            "write_s": write_s,
            "reading": reading,
            "rows_kept": kept,
            "numbers_bytes": numbers,
            "target_peak_rss_bytes": target,
            "reads": reads,
        },
        "targets": {f"{route}_peak_rss_under_target": reads[route]["peak_rss_bytes"] < target for route in reads},
        "machine": machine_info(),
    }
    mb = 1e-6
    markdown = (
        f"# Reading a {size * 1e-9:.2f} GB historian export\n\n"
        f"{rows} rows of {len(catalog.names)} signals (the twin's {BIG_CSV_TWIN_DAYS:g} days repeated, the clock "
        f"running on), written in {write_s:.0f} s to {path} and deleted after; {kept} rows kept, "
        f"{numbers * mb:.0f} MB of numbers. Each path read in a child process of its own; peak RSS is the "
        "child's (its interpreter and imports included; the baseline is the child's RSS before reading).\n\n"
        "| path | time | baseline RSS | peak RSS | target (3x numbers + 300 MB) |\n|---|---|---|---|---|\n"
        + "".join(
            f"| {route.replace('_', ' ')} | {r['read_s']:.1f} s | {r['baseline_rss_bytes'] * mb:.0f} MB | "
            f"{r['peak_rss_bytes'] * mb:.0f} MB | {target * mb:.0f} MB: "
            f"{_met(r['peak_rss_bytes'] < target)} |\n"
            for route, r in reads.items()
        )
        + "\n`run --processes` reads the file once more, in the sensor-replay node's own process.\n"
    )
    write_results(out, results, markdown)
    return results


def write_big_csv(
    path: Path, catalog: Catalog, target_bytes: int, seed: int = 1, progress: Callable[[int], None] | None = None
) -> int:
    """A historian export of at least ``target_bytes`` at ``path``, written as it is made: the
    twin's days under base control repeated, one row per tick with the clock running on, each
    repeat's values scaled by its own factor near 1 so that every cell is new text to parse.
    Returns the rows written; ``progress`` is told the bytes written."""
    from boiler_ctrl.twin.simulate import simulate_history

    base = simulate_history(catalog, BIG_CSV_TWIN_DAYS, seed)
    tick_ns = round(catalog.tick_s * NS_PER_S)
    start_ns = int(base.stamps_ns[0])
    rows = written = 0
    with path.open("w", newline="", encoding="utf-8") as handle:
        written += handle.write(",".join([TIMESTAMP_COLUMN, *catalog.names]) + "\n")
        repeat = 0
        while written < target_bytes:
            values = base.values * (1.0 + 1e-9 * repeat)
            lines = [
                f"{iso_from_ns(start_ns + (rows + i) * tick_ns)},{','.join(map(repr, row))}\n"
                for i, row in enumerate(values.tolist())
            ]
            before = written
            for line in lines:
                written += handle.write(line)
                rows += 1
                if written >= target_bytes:
                    break
            if progress is not None:
                progress(written - before)
            repeat += 1
    return rows


def _read_in_child(route: str, path: Path, catalog_path: str | None, reading: dict[str, Any]) -> dict[str, Any]:
    command = [
        sys.executable,
        "-m",
        "boiler_ctrl.bench.training",
        route,
        str(path),
        catalog_path or "",
        json.dumps(reading),
    ]
    done = subprocess.run(command, check=False, capture_output=True, text=True)
    if done.returncode != 0:
        raise DataError(f"bench training --big-csv: reading as {route} failed: {done.stderr.strip()[-2000:]}")
    return dict(json.loads(done.stdout.strip().splitlines()[-1]))


def read_as(route: str, path: str, catalog_path: str, reading: dict[str, Any]) -> dict[str, Any]:
    """In the child: read ``path`` as ``route`` does, with ``reading`` (CsvFormat's window and
    line limit); its time, rows and RSS (bytes)."""
    catalog = load_catalog(catalog_path or None)
    fmt = CsvFormat(columns=load_historian_columns("", catalog.names), **reading)
    if route == "train":  # train --csv: history_of -> load_history
        load = partial(load_history, catalog, csv=path, csv_format=fmt)
    elif route == "run_source_csv":  # run --source csv: RunOptions.prepare reads it, the node replays that
        from boiler_ctrl.nodes.options import RunOptions, node_parameters
        from boiler_ctrl.nodes.parameters import csv_format_of

        options = RunOptions(source="csv", csv=Path(path), models=Path("model.json"), csv_format=fmt)
        # with --processes the node's own process reads the file again, as its parameters say: the same
        if csv_format_of(node_parameters(options)["sensor_replay"], fmt.columns) != fmt:
            raise DataError("the sensor_replay node's parameters do not give the format the run was given")
        load = partial(
            load_history, catalog, csv=options.csv, csv_format=replace(options.csv_format, columns=fmt.columns)
        )
    else:
        raise DataError(f"no read route {route!r} (one of {', '.join(READ_ROUTES)})")
    baseline = _peak_rss_bytes()
    started = time.perf_counter()
    rows = len(load())
    return {
        "rows": rows,
        "read_s": time.perf_counter() - started,
        "baseline_rss_bytes": baseline,
        "peak_rss_bytes": _peak_rss_bytes(),
    }


def _peak_rss_bytes() -> int:
    return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) * 1024  # KiB on Linux


if __name__ == "__main__":  # the child of run_big_csv: ROUTE CSV CATALOG READING_JSON
    print(json.dumps(read_as(sys.argv[1], sys.argv[2], sys.argv[3], json.loads(sys.argv[4]))))


def _met(ok: bool) -> str:
    """A target's word in the tables: a miss stands out (a benchmark reports, it does not fail)."""
    return "met" if ok else "**NOT met**"
