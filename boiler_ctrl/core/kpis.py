"""Key performance indicators of a run, derived from what the configuration asks of the plant.

Each objective term of the configuration gives its KPIs, whatever its group is called: a balance
term the spread of its group (the difference of a pair, the standard deviation of more), a level
term the group's mean and its tail towards its limit (the 1st percentile of a group with a
floor: O2 pushed down meets CO risk there; the 95th of one with a ceiling, a permit's NOx).
NOx (catalog kind ``nox``) is reported where the catalog has it and no term covers it. A plant with other group names,
counts or terms gets its own KPIs, never none.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from boiler_ctrl.core.catalog import Catalog
from boiler_ctrl.core.config import ControllerConfig, Direction

# a level of these is compared in the unit (a percentage of a Celsius temperature means nothing)
ABSOLUTE_UNITS = frozenset({"degC", "K", "degF"})
SPREADS = frozenset({"difference", "std"})


@dataclass(frozen=True)
class Kpi:
    """One indicator: ``key`` (stable, for files), ``label`` (for people), the unit of its value,
    the catalog columns it reads and how (``measure``)."""

    key: str
    label: str
    unit: str
    columns: tuple[int, ...]
    measure: str  # difference, std, mean, p1 or p95
    group: str
    kind: str  # the catalog kind shared by the group's signals ('' when mixed)
    objective: bool  # what an objective term asks for (a spread, a level), not an indicator beside them

    @property
    def relative(self) -> bool:
        """Whether its change is reported in % of the baseline (else in its unit): a spread always
        is; a level or percentile of a temperature is not (a % of a Celsius value means nothing)."""
        return self.measure in SPREADS or self.unit not in ABSOLUTE_UNITS

    def value(self, frames: np.ndarray) -> float:
        data = frames[:, list(self.columns)]
        if self.measure == "difference":
            return float((data.max(axis=1) - data.min(axis=1)).mean())
        if self.measure == "std":
            return float(data.std(axis=1).mean())
        if self.measure == "mean":
            return float(data.mean())
        return float(np.percentile(data, 1 if self.measure == "p1" else 95))


def kpi_definitions(catalog: Catalog, config: ControllerConfig) -> tuple[Kpi, ...]:
    """The KPIs the configuration's objective terms ask for, in term order, then NOx."""
    kpis: list[Kpi] = []

    def add(group: str, targets: Sequence[int], measure: str, what: str, objective: bool) -> None:
        names = [catalog.targets[t] for t in targets]
        signals = [catalog.signal(n) for n in names]
        unit = signals[0].unit if len({s.unit for s in signals}) == 1 else ""
        kinds = {s.kind for s in signals}
        kind = kinds.pop() if len(kinds) == 1 else ""
        key = f"{group}_{measure}"
        if any(k.key == key for k in kpis):
            return
        label = f"{group} {what}" + (f" ({unit})" if unit else "")
        kpis.append(Kpi(key, label, unit, tuple(catalog.columns(names).tolist()), measure, group, kind, objective))

    for b in config.balance:
        measure = "difference" if len(b.targets) == 2 else "std"
        add(b.group, b.targets, measure, measure, True)
    for lv in config.level:
        add(lv.group, lv.targets, "mean", "mean", True)
    for lv in config.level:
        # the tail towards the group's limit: how low a floored group went, how high a capped one
        members = set(lv.targets)
        floored = any(o.target in members and np.isfinite(o.lower) for o in config.outputs)
        capped = any(o.target in members and np.isfinite(o.upper) for o in config.outputs)
        if floored or (not capped and lv.direction is Direction.MINIMIZE):
            add(lv.group, lv.targets, "p1", "1st percentile", False)
        if capped or (not floored and lv.direction is Direction.MAXIMIZE):
            add(lv.group, lv.targets, "p95", "95th percentile", False)
    nox = [n for n in catalog.of_kind("nox") if not any(k.kind == "nox" for k in kpis)]
    if nox:
        units = {catalog.signal(n).unit for n in nox}
        unit = units.pop() if len(units) == 1 else ""
        columns = tuple(catalog.columns(nox).tolist())
        kpis.append(Kpi("nox_mean", f"NOx mean ({unit})", unit, columns, "mean", "", "nox", False))
    return tuple(kpis)


def plant_kpis(kpis: Sequence[Kpi], frames: np.ndarray) -> dict[str, float]:
    """Each KPI over ``frames`` (n, signals); empty for no frames."""
    frames = np.asarray(frames, dtype=float)
    if frames.size == 0:
        return {}
    return {k.key: k.value(frames) for k in kpis}


def compare(kpis: Sequence[Kpi], baseline: dict[str, float], controlled: dict[str, float]) -> dict[str, Any]:
    """Changes from ``baseline`` to ``controlled`` (negative is a reduction), in % where the KPI
    is relative, with each KPI's label and unit."""
    change: dict[str, Any] = {}
    for k in kpis:
        if k.key in baseline and k.key in controlled:
            b, c = baseline[k.key], controlled[k.key]
            change[k.key] = {
                "label": k.label,
                "unit": k.unit,
                "baseline": b,
                "controlled": c,
                "change": c - b,
                "change_pct": 100.0 * (c - b) / b if b else float("nan"),
                "relative": k.relative,
            }
    return change


LIMIT_RESOLUTION = 1e-3  # "beyond a limit" means by more than this (a yardstick sits on it)


def limit_shares(catalog: Catalog, config: ControllerConfig, targets: np.ndarray) -> dict[str, float]:
    """Per output limit (its targets, side, value and rolling mean), the share of ``targets``
    rows (n, targets; measured or true values of consecutive running ticks) on which any of its
    targets was beyond it; a rolling-mean ceiling is judged on the rolling mean."""
    specs: dict[tuple[str, float, int], list[int]] = {}
    for o in config.outputs:
        if np.isfinite(o.lower):
            specs.setdefault(("min", o.lower, 1), []).append(o.target)
        if np.isfinite(o.upper):
            specs.setdefault(("max", o.upper, o.mean_over_ticks), []).append(o.target)
    shares = {}
    for (side, limit, ticks), members in specs.items():
        data = np.asarray(targets, dtype=float)[:, members]
        if ticks > 1 and len(data) >= ticks:
            kernel = np.ones(ticks) / ticks
            data = np.column_stack([np.convolve(data[:, j], kernel, mode="valid") for j in range(data.shape[1])])
        beyond = data < limit - LIMIT_RESOLUTION if side == "min" else data > limit + LIMIT_RESOLUTION
        names = ", ".join(catalog.targets[t] for t in members)
        what = f"{side} {limit:g}" + (f" over {ticks} ticks" if ticks > 1 else "")
        shares[f"{names}: {what}"] = float(beyond.any(axis=1).mean()) if len(data) else float("nan")
    return shares
