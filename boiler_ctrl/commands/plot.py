"""``boiler-ctrl plot``: pictures of plant history (matplotlib, Agg backend: no screen needed)."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from boiler_ctrl.audit.identity import load_identity
from boiler_ctrl.audit.report import AuditReport
from boiler_ctrl.commands.common import add_csv_format, history_of
from boiler_ctrl.core.catalog import Catalog, Role, load_catalog
from boiler_ctrl.core.errors import DataError, RecordingError
from boiler_ctrl.core.history import NS_PER_S, PlantHistory
from boiler_ctrl.core.names import name_list
from boiler_ctrl.io.mcap_scan import scan_mcap
from boiler_ctrl.io.recording import recording_files


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    plot = sub.add_parser("plot", help="draw signals of a bag, a recording or a CSV over time as a PNG")
    plot.add_argument("bag", nargs="?", help="bag directory, or a recording (RUN_DIR: plotted with its own catalog)")
    plot.add_argument("--csv", help="historian CSV instead of a bag")
    add_csv_format(plot)
    plot.add_argument("--out", required=True, help="PNG file to write")
    plot.add_argument(
        "--signals",
        action="append",
        help="comma-separated signals for one panel (repeatable); default: zone temperatures, O2, load",
    )
    plot.add_argument("--catalog", help="catalog YAML (default: a recording's own, else config/signals.yaml)")
    plot.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    recorded = recording_catalog(Path(args.bag)) if args.bag and not args.catalog else None
    catalog = recorded or load_catalog(args.catalog)
    history = history_of(args, catalog)
    panels = [tuple(p.split(",")) for p in args.signals] if args.signals else default_plot_groups(catalog)
    print(plot_history(history, catalog, args.out, panels))
    return 0


def recording_catalog(run_dir: Path) -> Catalog | None:
    """The catalog a controller recording carries (its attachments, as the audit reads them);
    None for a bag that is not a recording (plant history from ``simulate`` or another tool).
    Raises RecordingError when the attachments are there but do not hold."""
    files = recording_files(run_dir)
    attachments = scan_mcap(files[0]).attachments if files else {}
    if not attachments:
        return None
    report = AuditReport(run_dir=str(run_dir))
    setup = load_identity(report, attachments)
    if setup is None:
        raise RecordingError(f"{run_dir}: {'; '.join(report.failures)} (give --catalog to plot it anyway)")
    return setup.catalog


def default_plot_groups(catalog: Catalog) -> list[tuple[str, ...]]:
    """Each group of targets (zone temperatures, O2 sides, whatever the plant calls them), and
    load when the catalog has it."""
    groups = [g.members for g in catalog.groups.values() if g.role is Role.TARGET]
    load = catalog.of_kind("load")
    if load:
        groups.append(load)
    return groups or [catalog.targets]


def plot_history(history: PlantHistory, catalog: Catalog, out: Path, panels: Sequence[Sequence[str]]) -> Path:
    """One panel per group of signals, against plant time in days. Raises DataError on unknown names."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    unknown = [n for panel in panels for n in panel if n not in catalog.index]
    if unknown:
        raise DataError(f"unknown signals {name_list(unknown)} (catalog {catalog.source})")
    days = (history.stamps_ns - history.stamps_ns[0]) / (86_400 * NS_PER_S)
    segments = history.segment_ids(catalog.tick_s)
    fig, axes = plt.subplots(len(panels), 1, figsize=(12, 2.6 * len(panels)), sharex=True, squeeze=False)
    for ax, panel in zip(axes[:, 0], panels, strict=True):
        for name in panel:
            # a gap (outage, missing rows) is drawn as a break, not a straight line across it
            y = history.column(name).astype(float).copy()
            y[np.concatenate([np.diff(segments) > 0, [False]])] = np.nan
            ax.plot(days, y, lw=0.7, label=name)
        ax.set_ylabel(catalog.signal(panel[0]).unit)
        ax.legend(loc="upper right", fontsize=7, ncol=min(len(panel), 6))
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("plant time (days)")
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
