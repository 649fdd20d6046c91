"""``boiler-ctrl train``: learn the models from plant history and write the model file."""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from boiler_ctrl.commands.common import add_history_source, history_of
from boiler_ctrl.commands.progress import progress_bar
from boiler_ctrl.core.catalog import Catalog, load_catalog
from boiler_ctrl.core.config import CONFIG_SCHEMA, InputPolicy, config_from_document, load_config
from boiler_ctrl.core.errors import ConfigError, DataError
from boiler_ctrl.core.features import DataType
from boiler_ctrl.core.history import PlantHistory, Provenance, iso_from_ns
from boiler_ctrl.core.model import LinearModelSet, ValidityRegion, load_model, save_model
from boiler_ctrl.core.reidentification import DATA_RULE, GrowthPolicy, region_decision
from boiler_ctrl.core.training import DEFAULT_LAGS, SPLIT, check_interval, resample, search_steps, train_models
from boiler_ctrl.io.historian_csv import BEYOND_MAX_ROWS
from boiler_ctrl.io.recording import file_hashes
from boiler_ctrl.io.run_reader import RunRecord, merged_history, read_run, recordings_evidence
from boiler_ctrl.io.staging import complete_or_nothing

COVERAGE_WARNING = 0.5  # rows x interval below this share of the span: mostly gaps


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    train = sub.add_parser(
        "train",
        help="fit one linear epsilon-SVR per target from a bag or historian CSV; write MODEL.json",
        description="Each source cut in time into training, validation and test blocks (70/15/15): fits on the "
        "first, lags, C, epsilon (the grid grows where the best sits on its edge) and the compensation window S "
        "per target chosen on the second, the verdict on the third (rows neither touched) beside persistence and "
        "ridge on the same rows; then a refit on all the history. Prints every dropped row by reason.",
    )
    add_history_source(
        train,
        max_rows_help=f"keep only the latest N rows (stamps) of the window (default and 0: the latest "
        f"{MAX_TRAINING_ROWS}, also within --since/--until; train has no 'all')",
    )
    train.add_argument("--catalog", help="catalog YAML (default: config/signals.yaml)")
    train.add_argument("--out", required=True, help="model file to write (JSON)")
    train.add_argument(
        "--data-type", choices=[d.value for d in DataType], default="C", help="paper's data type (default C)"
    )
    train.add_argument("--lags", type=int, nargs="+", default=list(DEFAULT_LAGS), help="lags to search (type C)")
    train.add_argument(
        "--config",
        help="controller YAML whose input rules screen the history as the run time would (default: "
        "config/controller.yaml when it fits the catalog, else the default rules for the catalog)",
    )
    train.add_argument("--report", help="write the training report (baselines, row accounting) to this JSON file")
    train.add_argument(
        "--require-beat-persistence",
        action="store_true",
        help="fail (exit 2, no model written) when a target's model does not beat persistence on the test block",
    )
    retrain = train.add_argument_group(
        "re-identification",
        "learn from the controller's own recordings too; with --previous, the validity region may grow beyond the "
        "previous model's only by a bounded step per side, and only where the recorded compensated prediction errors "
        "beyond it stayed small",
    )
    retrain.add_argument(
        "--recording",
        action="append",
        default=[],
        help="a controller recording (run directory); repeat the option for more",
    )
    retrain.add_argument("--previous", help="the model in force: its region is the start for the bounded growth")
    retrain.add_argument(
        "--max-region-step",
        type=float,
        default=GrowthPolicy.max_step_fraction,
        help="of the previous span, per side (default %(default)s)",
    )
    retrain.add_argument(
        "--max-error-ratio",
        type=float,
        default=GrowthPolicy.max_error_ratio,
        help="compensated error RMS beyond a side / inside the previous region, at most (default %(default)s)",
    )
    retrain.add_argument(
        "--min-evidence-ticks",
        type=int,
        default=GrowthPolicy.min_ticks,
        help="recorded ticks beyond a side needed (default %(default)s)",
    )
    train.add_argument(
        "--resample",
        action="store_true",
        help="resample the data to the catalog's tick when its interval differs (default: refuse)",
    )
    train.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    catalog = load_catalog(args.catalog)
    policy = screening_policy(catalog, args.config)
    default_window = not args.max_rows
    if default_window and args.csv:  # the reader keeps only the latest rows: the rest is never held
        args.max_rows = MAX_TRAINING_ROWS
    history = history_of(args, catalog)
    if default_window and len(history) > MAX_TRAINING_ROWS:  # a bag is read whole
        history = latest_rows(history, MAX_TRAINING_ROWS, catalog)
    provenance = history.provenance
    if default_window and provenance is not None and provenance.dropped.get(BEYOND_MAX_ROWS):
        _warn_window(len(history) + provenance.dropped[BEYOND_MAX_ROWS], MAX_TRAINING_ROWS, catalog)
    update = None
    if args.previous or args.recording:
        update = RegionUpdate(
            recordings=tuple(Path(r) for r in args.recording),
            previous=load_model(args.previous, catalog) if args.previous else None,
            policy=GrowthPolicy(args.max_region_step, args.max_error_ratio, args.min_evidence_ticks),
        )
    train_and_save(
        history,
        catalog,
        Path(args.out),
        DataType(args.data_type),
        args.lags,
        source=str(args.bag or args.csv),
        report=Path(args.report) if args.report else None,
        require_beat_persistence=args.require_beat_persistence,
        allow_resample=args.resample,
        update=update,
        history_files=file_hashes(Path(args.bag or args.csv)),
        input_policy=policy,
        latest=MAX_TRAINING_ROWS if default_window else (args.max_rows or None),
    )
    return 0


MAX_TRAINING_ROWS = 50_000  # about 250 days at 432 s (150,000 rows had not finished its search after 22 min)


def _warn_window(total: int, rows: int, catalog: Catalog) -> None:
    print(
        f"WARNING: the history holds {total} rows; training on the latest {rows} (about "
        f"{rows * catalog.tick_s / 86_400:.0f} days at the catalog's tick), as --max-rows {rows} would. A linear model "
        "of the unit as it is now learns little from years back, and a search on every row needs memory in "
        "proportion. Choose which rows with --since/--until (the latest of that window are kept) or --max-rows N "
        "(N rows; train has no 'all').",
        file=sys.stderr,
    )


def latest_rows(history: PlantHistory, rows: int, catalog: Catalog) -> PlantHistory:
    """The latest ``rows`` of a long history (a copy: the rest is freed), the others counted as
    dropped (``BEYOND_MAX_ROWS``, as the CSV reader counts them)."""
    keep = np.arange(len(history) - rows, len(history))
    provenance = history.provenance
    dropped = dict(provenance.dropped) if provenance is not None else {}
    dropped[BEYOND_MAX_ROWS] = dropped.get(BEYOND_MAX_ROWS, 0) + len(history) - rows
    read = provenance.read if provenance is not None else len(history)
    source = provenance.source if provenance is not None else ""
    return PlantHistory(history.names, history.stamps_ns[keep], history.values[keep], Provenance(source, read, dropped))


def screening_policy(catalog: Catalog, config_path: str | None) -> InputPolicy:
    """The input rules the history is screened with: those of ``config_path``, else of the
    default configuration when it fits the catalog, else the default rules for the catalog.
    Raises ConfigError for a ``config_path`` that does not load."""
    if config_path:
        return load_config(catalog, config_path).inputs
    try:
        return load_config(catalog).inputs
    except ConfigError:  # the default configuration is the twin's: another plant's catalog gets the default rules
        return config_from_document({"schema": CONFIG_SCHEMA}, catalog, "the default input rules").inputs


@dataclass(frozen=True)
class RegionUpdate:
    """Re-identification: the controller's recordings to learn from too and, with ``previous``,
    the model whose region grows by the policy."""

    recordings: tuple[Path, ...]
    previous: LinearModelSet | None
    policy: GrowthPolicy

    def __post_init__(self) -> None:
        if self.previous is not None and not self.recordings:
            raise ConfigError("--previous needs --recording: the region grows only on recorded evidence")

    def merged(self, history: PlantHistory, catalog: Catalog) -> tuple[PlantHistory, list[RunRecord], list[Any]]:
        """The history with every recording's frames (a stamp in both: the history's row), the
        records, and what each recording was (files and their SHA-256, frames)."""
        records = [read_run(run, catalog) for run in self.recordings]
        described = [
            {
                "run": str(run),
                "frames": len(record.frames),
                "starts_ns": record.starts_ns(),
                "files": file_hashes(run),
                "models_in_force": sorted({info.model_sha256 for info in record.run_info}),
            }
            for run, record in zip(self.recordings, records, strict=True)
        ]
        return merged_history(history, records, catalog), records, described

    def region(
        self, model: LinearModelSet, records: list[RunRecord], catalog: Catalog
    ) -> tuple[ValidityRegion, dict[str, Any]]:
        """The region the retrained model may use, and the decisions for its provenance (what an
        audit of the lineage decides again)."""
        if self.previous is None:
            return model.validity, {"rule": DATA_RULE}
        evidence = recordings_evidence(self.previous, records, catalog)
        return region_decision(self.previous, model.validity, evidence, catalog, self.policy)


def train_and_save(
    history: PlantHistory,
    catalog: Catalog,
    out: Path,
    data_type: DataType = DataType.C,
    lags: Sequence[int] = DEFAULT_LAGS,
    *,
    source: str,
    report: Path | None = None,
    require_beat_persistence: bool = False,
    allow_resample: bool = False,
    update: RegionUpdate | None = None,
    history_files: dict[str, str] | None = None,
    input_policy: InputPolicy | None = None,
    latest: int | None = None,
) -> LinearModelSet:
    """Check the data's interval against the tick (or resample), search on a chronological split,
    refit on all the history, print the fit table and the row accounting, write ``report`` and
    ``out``. Raises DataError (after writing the report) when ``require_beat_persistence`` and a
    target does not beat persistence; nothing is written to ``out`` then. ``history_files``: the
    SHA-256 of each file the history was read from, named in the model (``training.history``) so
    an audit given that history can re-derive the model's region."""
    started = time.perf_counter()
    resampled_from: dict[str, Any] | None = None
    if allow_resample and abs(history.interval_s() - catalog.tick_s) > 0.1 * catalog.tick_s:
        provenance = history.provenance
        resampled_from = {
            "read": provenance.read if provenance is not None else len(history),
            "dropped_while_reading": dict(provenance.dropped) if provenance is not None else {},
            "data_interval_s": history.interval_s(),
        }
        history = resample(history, catalog.tick_s)
        history = PlantHistory(
            history.names, history.stamps_ns, history.values, Provenance(f"{source} resampled", len(history), {})
        )
    records: list[RunRecord] = []
    recordings: list[Any] = []
    if update is not None:
        own_stamps = history.stamps_ns
        history, records, recordings = update.merged(history, catalog)
        for described, record in zip(recordings, records, strict=True):
            repeated = int(np.isin(record.frame_stamps(), own_stamps).sum())
            if repeated:
                print(
                    f"WARNING: recording {described['run']}: {repeated} of its {len(record.frames)} frames have stamps "
                    "the history has too, and the history's rows are kept: it overlaps the history in time (record "
                    "after it: run --start-day, or the plant's own clock)",
                    file=sys.stderr,
                )
    check_interval(history, catalog)
    span_s = (int(history.stamps_ns[-1]) - int(history.stamps_ns[0])) / 1e9
    print(
        f"data: {len(history)} rows from {iso_from_ns(int(history.stamps_ns[0]))} to "
        f"{iso_from_ns(int(history.stamps_ns[-1]))}, every {history.interval_s():g} s"
    )
    covered = len(history) * history.interval_s() / max(span_s, 1e-9)
    if covered < COVERAGE_WARNING:
        print(
            f"WARNING: the rows cover {100 * covered:.0f} % of the time they span: most of it is gaps. "
            "A day and month read the wrong way round (--time-format) looks like this.",
            file=sys.stderr,
        )
    starts = [int(r["starts_ns"]) for r in recordings]  # each source split on its own
    with progress_bar(search_steps(data_type, catalog, lags), "grid search") as advance:
        model, search = train_models(
            history,
            catalog,
            data_type,
            source=source,
            lags_grid=lags,
            source_starts_ns=starts,
            progress=advance,
            resampled_from=resampled_from,
            input_policy=input_policy,
        )
    for stretch in model.training["screening"]["long_bad_stretches"]:
        print(
            f"WARNING: {stretch['signal']} was bad (as the run time judges it: stuck, missing, out of range) on "
            f"{stretch['ticks']} ticks in a row, {stretch['from']} to {stretch['to']}: those rows are not learned from; "
            "a dead analyser or a tag mapped to the wrong column looks like this.",
            file=sys.stderr,
        )
    if history_files is not None:
        # ``latest_rows``: the history's latest rows train read (its window), so an audit cuts it the same way
        window = {"latest_rows": latest} if latest else {}
        model = replace(
            model, training={**model.training, "history": {"source": source, "files": history_files, **window}}
        )
    if update is not None:
        region, decided = update.region(model, records, catalog)
        model = replace(
            model, validity=region, training={**model.training, "recordings": recordings, "region": decided}
        )
        print(format_region(decided))
    elapsed_s = time.perf_counter() - started
    print(format_fit_table(model))
    print(format_rows(model.training["rows"], resampled_from))
    losers = model.no_better_than_persistence
    if losers:
        print(
            f"WARNING: not better than persistence (next value = current value) on the test rows: "
            f"{', '.join(losers)} ({len(losers)} of {len(model.targets)} targets). Their predictions are worse than no model; "
            "check the data's interval, the lags and the signals before controlling on them.",
            file=sys.stderr,
        )
    if report is not None:
        write_report(report, model, search.lags, elapsed_s, resampled_from)
        print(f"{report}: training report")
    if losers and require_beat_persistence:
        raise DataError(
            f"--require-beat-persistence: not better than persistence: {', '.join(losers)}; no model written to {out}"
        )
    sha = save_model(model, out)
    print(
        f"{out}: data type {data_type.value}, lags {search.lags}, {model.training['rows']['used']} rows used, "
        f"trained in {elapsed_s:.1f} s, sha256 {sha}"
    )
    return model


def report_document(
    model: LinearModelSet, lags: int, elapsed_s: float, resampled_from: dict[str, Any] | None = None
) -> dict[str, Any]:
    """The training report: per target the model against its baselines on the same validation rows,
    the row accounting, the data's interval and the tick."""
    training = model.training
    document: dict[str, Any] = {
        "targets": {
            name: {
                "C": fit.c,
                "epsilon": fit.epsilon,
                "C_searched": list(fit.c_searched),
                "epsilon_searched": list(fit.epsilon_searched),
                "interior": fit.interior,
                "compensation_window": fit.compensation_window,
                "validation_mse": fit.validation_mse,
                "validation_mape_pct": fit.validation_mape_pct,
                "test_mse": fit.verdict_mse,
                "test_uncompensated_mse": fit.verdict_uncompensated_mse,
                "persistence_mse": fit.persistence_mse,
                "ridge_mse": fit.ridge_mse,
                "beats_persistence": fit.beats_persistence,
                "duality_gap": fit.duality_gap,
            }
            for name, fit in zip(model.targets, model.fits, strict=True)
        },
        "verdict": training["verdict"],
        "split": {"training": SPLIT[0], "validation": SPLIT[1], "test": SPLIT[2], "per": "source"},
        "rows": training["rows"],
        "data_interval_s": training["data_interval_s"],
        "tick_s": training["tick_s"],
        "lags": lags,
        "validation_rows": training["validation_rows"],
        "training_time_s": round(elapsed_s, 3),
        "solver": training["solver"],
        "source": training["source"],
    }
    if resampled_from is not None:
        document["resampled_from"] = resampled_from
    return document


def write_report(
    path: Path, model: LinearModelSet, lags: int, elapsed_s: float, resampled_from: dict[str, Any] | None
) -> None:
    path.unlink(missing_ok=True)
    with complete_or_nothing(path) as scratch:
        scratch.write_text(json.dumps(report_document(model, lags, elapsed_s, resampled_from), indent=2) + "\n")


def format_fit_table(model: LinearModelSet) -> str:
    verdict = model.training.get("verdict", {})
    lines = [
        f"verdict on {verdict.get('rows', '?')} rows: {verdict.get('what', 'unknown')}; persistence and ridge on the same rows",
        "| target | C | epsilon (std) | grid | S | validation MSE | test MSE (as run) | uncompensated | "
        "persistence MSE | ridge MSE | beats persistence |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, fit in zip(model.targets, model.fits, strict=True):
        window = (
            "?"
            if fit.compensation_window is None
            else ("off" if fit.compensation_window == 0 else fit.compensation_window)
        )
        lines.append(
            f"| {name} | {fit.c:g} | {fit.epsilon:g} | {'interior' if fit.interior else 'EDGE'} | {window} | "
            f"{fit.validation_mse:.4g} | {fit.verdict_mse:.4g} | {fit.verdict_uncompensated_mse:.4g} | "
            f"{fit.persistence_mse:.4g} | {fit.ridge_mse:.4g} | {'yes' if fit.beats_persistence else 'NO'} |"
        )
    return "\n".join(lines)


def format_region(decided: dict[str, Any]) -> str:
    lines = [f"validity region: {decided['rule']}"]
    for side in decided.get("sides", []):
        lines.append(
            f"  {side['name']} {side['side']}: {side['verdict']} {side['previous']:.4g} -> {side['granted']:.4g} "
            f"(data {side['proposed']:.4g}): {side['reason']}"
        )
    return "\n".join(lines)


def format_rows(rows: dict[str, Any], resampled_from: dict[str, Any] | None = None) -> str:
    lines = []
    if resampled_from is not None:
        lines.append(
            f"resampled: {resampled_from['read']} rows every {resampled_from['data_interval_s']:g} s "
            f"-> {rows['read']} rows on the tick"
        )
    lines.append(f"rows: {rows['read']} read, {rows['used']} used, {rows['read'] - rows['used']} dropped")
    lines += [f"  {count:>7} dropped: {reason}" for reason, count in rows["dropped"].items()]
    for kind, signals in rows.get("bad_cells_by_signal", {}).items():
        if signals:
            listed = ", ".join(f"{name} ({n})" for name, n in sorted(signals.items(), key=lambda item: -item[1]))
            lines.append(f"  cells {kind.replace('_', ' ')}: {listed}")
    return "\n".join(lines)
