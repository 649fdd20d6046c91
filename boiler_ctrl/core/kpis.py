"""Key performance indicators of a run: balance, levels, NOx, limit violations, latency."""

from __future__ import annotations

from typing import Any

import numpy as np

from boiler_ctrl.core.catalog import Catalog


def plant_kpis(catalog: Catalog, frames: np.ndarray) -> dict[str, float]:
    """Means over ``frames`` (n, signals) of the zone temperature spread, O2 side difference,
    mean temperature, mean O2 and mean NOx (groups/kinds missing from the catalog are skipped)."""
    out: dict[str, float] = {}
    if frames.size == 0:
        return out
    if "zone_temperatures" in catalog.groups:
        zones = frames[:, catalog.columns(catalog.groups["zone_temperatures"].members)]
        out["zone_temperature_std_degc"] = float(zones.std(axis=1).mean())
        out["mean_temperature_degc"] = float(zones.mean())
    if "flue_o2" in catalog.groups:
        o2 = frames[:, catalog.columns(catalog.groups["flue_o2"].members)]
        out["o2_side_difference_pct"] = float((o2.max(axis=1) - o2.min(axis=1)).mean())
        out["mean_o2_pct"] = float(o2.mean())
        out["o2_p1_pct"] = float(np.percentile(o2, 1))  # how low O2 went (CO risk), not a mean
    nox = catalog.of_kind("nox")
    if nox:
        out["mean_nox_mgnm3"] = float(frames[:, catalog.columns(nox)].mean())
    return out


def limit_violations(
    catalog: Catalog, max_move: np.ndarray, commands: np.ndarray, previous: np.ndarray, tol: float = 1e-9
) -> int:
    """Commands (n, controllables) outside bounds, or moving more than ``max_move`` from ``previous``."""
    if commands.size == 0:
        return 0
    outside = (commands < catalog.controllable_lower - tol) | (commands > catalog.controllable_upper + tol)
    moved = np.abs(commands - previous) > max_move + tol
    return int(np.any(outside | moved, axis=1).sum())


def compare(baseline: dict[str, float], controlled: dict[str, float]) -> dict[str, Any]:
    """Relative changes in the paper's terms (negative is a reduction)."""
    change: dict[str, Any] = {}
    for key, b in baseline.items():
        if key in controlled:
            c = controlled[key]
            change[key] = {
                "baseline": b,
                "controlled": c,
                "change": c - b,
                "change_pct": 100.0 * (c - b) / b if b else float("nan"),
            }
    return change
