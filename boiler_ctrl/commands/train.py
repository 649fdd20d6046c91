"""``boiler-ctrl train``: learn the models from plant history and write the model file."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from boiler_ctrl.commands.common import add_history_source
from boiler_ctrl.commands.progress import progress_bar
from boiler_ctrl.core.catalog import Catalog, load_catalog
from boiler_ctrl.core.features import DataType
from boiler_ctrl.core.history import PlantHistory
from boiler_ctrl.core.model import LinearModelSet, save_model
from boiler_ctrl.core.training import DEFAULT_LAGS, fit_models, grid_search, search_steps, split_rows
from boiler_ctrl.io.source import load_history

VALIDATION_FRACTION = 0.15


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    train = sub.add_parser(
        "train",
        help="fit one linear epsilon-SVR per target from a bag or historian CSV; write MODEL.json",
        description="Chronological split (last 15% for validation), grid search over lags, C and epsilon, "
        "then a refit on all the history with the chosen hyperparameters. Prints per-target validation MSE/MAPE.",
    )
    add_history_source(train)
    train.add_argument("--catalog", help="catalog YAML (default: config/signals.yaml)")
    train.add_argument("--out", required=True, help="model file to write (JSON)")
    train.add_argument(
        "--data-type", choices=[d.value for d in DataType], default="C", help="paper's data type (default C)"
    )
    train.add_argument("--lags", type=int, nargs="+", default=list(DEFAULT_LAGS), help="lags to search (type C)")
    train.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    catalog = load_catalog(args.catalog)
    history = load_history(catalog, bag=args.bag, csv=args.csv)
    train_and_save(
        history, catalog, Path(args.out), DataType(args.data_type), args.lags, source=str(args.bag or args.csv)
    )
    return 0


def train_and_save(
    history: PlantHistory,
    catalog: Catalog,
    out: Path,
    data_type: DataType = DataType.C,
    lags: Sequence[int] = DEFAULT_LAGS,
    *,
    source: str,
) -> LinearModelSet:
    """Search on a chronological split, refit on all the history, write ``out``, print the fit table."""
    train_rows, val_rows = split_rows(history, [1.0 - VALIDATION_FRACTION, VALIDATION_FRACTION])
    with progress_bar(search_steps(data_type, catalog, lags), "grid search") as advance:
        search = grid_search(history, catalog, data_type, train_rows, val_rows, lags_grid=lags, progress=advance)
    all_rows = split_rows(history, [1.0])[0]
    model = fit_models(history, catalog, search, data_type, all_rows, source=source)
    sha = save_model(model, out)
    print(format_fit_table(model))
    print(f"{out}: data type {data_type.value}, lags {search.lags}, {model.training['rows']} rows, sha256 {sha}")
    return model


def format_fit_table(model: LinearModelSet) -> str:
    lines = ["| target | C | epsilon (std) | validation MSE | validation MAPE (%) |", "|---|---|---|---|---|"]
    for name, fit in zip(model.targets, model.fits, strict=True):
        lines.append(
            f"| {name} | {fit.c:g} | {fit.epsilon:g} | {fit.validation_mse:.4g} | {fit.validation_mape_pct:.3f} |"
        )
    return "\n".join(lines)
