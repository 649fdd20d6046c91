"""Step 7, report: the audit as an HTML page with pictures (predicted against actual per target,
commanded setpoints with their bounds, the objective per tick)."""

from __future__ import annotations

import base64
import html
import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from boiler_ctrl.audit.report import AuditReport
from boiler_ctrl.core.catalog import Catalog


def _png(fig: Any) -> str:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=90)
    return base64.b64encode(buffer.getvalue()).decode()


def figures(report: AuditReport) -> dict[str, str]:
    """Base64 PNGs: predicted against actual per zone, setpoints with bounds, objective per tick."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = report.series
    if not s or not s.get("stamps"):
        return {}
    catalog: Catalog = s["catalog"]
    out: dict[str, str] = {}
    t0 = s["stamps"][0]
    days = (np.array(s["stamps"]) - t0) / 86_400e9
    predicted, actual = np.array(s["predicted"]), np.array(s["actual"])
    n = len(catalog.targets)
    fig, axes = plt.subplots((n + 1) // 2, 2, figsize=(13, 2.2 * ((n + 1) // 2)), squeeze=False)
    for k, name in enumerate(catalog.targets):
        ax = axes[k // 2, k % 2]
        ax.plot(days, actual[:, k], lw=0.6, label="actual")
        ax.plot(days, predicted[:, k], lw=0.6, label="predicted (at applied controllables)")
        ax.set_title(name, fontsize=9)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    out["predicted_vs_actual"] = _png(fig)
    plt.close(fig)
    if s["commands"]:
        commands = np.array(s["commands"])
        cdays = (np.array(s["command_stamps"]) - t0) / 86_400e9
        groups = [g for g in catalog.groups.values() if g.role.value == "controllable"] or []
        fig, axes = plt.subplots(max(len(groups), 1), 1, figsize=(13, 3 * max(len(groups), 1)), squeeze=False)
        for r, group in enumerate(groups):
            ax = axes[r, 0]
            for name in group.members:
                k = catalog.controllables.index(name)
                ax.plot(cdays, commands[:, k], lw=0.6)
            first = catalog.signal(group.members[0])
            ax.axhline(first.lower, color="k", ls="--", lw=0.8)
            ax.axhline(first.upper, color="k", ls="--", lw=0.8)
            ax.set_title(f"{group.name}: commanded setpoints and bounds", fontsize=9)
            ax.set_ylabel(first.unit)
            ax.grid(alpha=0.3)
        fig.tight_layout()
        out["setpoints"] = _png(fig)
        plt.close(fig)
    if s["objective"]:
        obj = np.array(s["objective"])
        fig, ax = plt.subplots(figsize=(13, 3))
        ax.plot((obj[:, 0] - t0) / 86_400e9, obj[:, 1], lw=0.6)
        ax.set_title("objective per tick", fontsize=9)
        ax.set_xlabel("plant days")
        ax.grid(alpha=0.3)
        fig.tight_layout()
        out["objective"] = _png(fig)
        plt.close(fig)
    return out


def write_html(report: AuditReport, path: Path) -> None:
    doc = report.document()
    rows = "".join(
        f"<tr><th>{html.escape(k)}</th><td>{html.escape(json.dumps(v) if not isinstance(v, str) else v)}</td></tr>"
        for k, v in doc.items()
        if k not in ("failures", "gaps")
    )
    lists = "".join(
        f"<h2>{title} ({len(items)})</h2><ul>{''.join(f'<li>{html.escape(i)}</li>' for i in items[:200])}</ul>"
        for title, items in (
            ("Failures", report.failures),
            ("Gaps", report.gaps),
            ("Mode changes", report.mode_changes),
            ("Restarts", report.restarts),
            ("Forgeries refused", report.forgeries),
        )
    )
    images = "".join(
        f'<h2>{html.escape(name)}</h2><img src="data:image/png;base64,{data}" style="max-width:100%">'
        for name, data in figures(report).items()
    )
    color = {"VERIFIED": "#2a7", "VERIFIED_WITH_GAPS": "#c80", "FAILED": "#c22"}[report.verdict]
    path.write_text(
        f"<!doctype html><html><head><meta charset='utf-8'><title>boiler_ctrl audit</title>"
        f"<style>body{{font-family:sans-serif;margin:2em}} th{{text-align:left;padding-right:1em}}</style></head><body>"
        f"<h1>Audit of {html.escape(report.run_dir)}: <span style='color:{color}'>{report.verdict}</span></h1>"
        f"<table>{rows}</table>{lists}{images}</body></html>",
        encoding="utf-8",
    )
