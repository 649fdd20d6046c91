"""The boiler efficiency the controller buys: the dry flue gas loss, estimated from what a catalog has.

Of a coal boiler's losses (ASME PTC 4, EN 12952-15), the one a combustion optimizer moves is the
dry flue gas loss: the sensible heat the dry flue gas carries out of the air heater. Per kg of
fuel the dry gas is the combustion air (``stoich_air_kg_per_kg`` x the excess-air ratio lambda)
plus the fuel's own dry gas-forming mass; lambda is read from the flue O2 (dry, by volume) as
``21 / (21 - O2)``. So

    L_dfg [% of HHV] = 100 * m_dry_gas * cp_gas * (T_exit - T_air) / HHV

which is the form of Siegert's formula, ``(T_exit - T_air) * (A / (21 - O2) + B)`` with
``A = 100 cp a_st 21 / HHV`` and ``B = 100 cp m_fuel_gas / HHV``. An efficiency change is minus
the change of this loss.

Left out (they are a fixed share at a given load and fuel, or need what a catalog rarely has):
the moisture losses (fuel moisture and hydrogen burnt to water, together 4-6 % of HHV: they do
not depend on the excess air), the moisture in the combustion air, unburnt carbon in the ash and
CO in the gas (both rise as O2 falls too far: an O2 floor is what keeps them away, but they are
not estimated here), radiation and convection, and the sensible heat of the ash. The change of
the exit gas temperature with the gas flow is taken as measured, not modelled. The fuel's
properties are assumptions (a typical bituminous coal), stated in every report beside the figure.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from boiler_ctrl.core.catalog import Catalog, Role

O2_AIR_PCT = 20.95  # dry air, by volume


@dataclass(frozen=True)
class FuelAssumption:
    """A typical bituminous coal (as fired)."""

    name: str = "bituminous coal (typical, as fired)"
    hhv_kj_per_kg: float = 27_000.0
    stoich_air_kg_per_kg: float = 9.5  # dry air for complete combustion per kg of fuel
    fuel_dry_gas_kg_per_kg: float = 0.75  # dry gas from the fuel itself (C, S, N to CO2, SO2, N2), per kg
    cp_gas_kj_per_kg_k: float = 1.03  # dry flue gas, 20-150 degC


def dry_flue_gas_loss_pct(
    o2_pct: np.ndarray, exit_gas_degc: np.ndarray, air_degc: np.ndarray, fuel: FuelAssumption = FuelAssumption()
) -> np.ndarray:
    """The dry flue gas loss in % of the fuel's HHV, per sample (arrays broadcast)."""
    o2 = np.clip(np.asarray(o2_pct, dtype=float), 0.0, O2_AIR_PCT - 0.5)
    excess_air = O2_AIR_PCT / (O2_AIR_PCT - o2)
    dry_gas = fuel.stoich_air_kg_per_kg * excess_air + fuel.fuel_dry_gas_kg_per_kg
    rise = np.asarray(exit_gas_degc, dtype=float) - np.asarray(air_degc, dtype=float)
    return np.asarray(100.0 * dry_gas * fuel.cp_gas_kj_per_kg_k * rise / fuel.hhv_kj_per_kg)


@dataclass(frozen=True)
class EfficiencyColumns:
    """Where a catalog keeps what the estimate needs: the flue O2 analysers (kind ``flue_o2``),
    the air heater exit gas temperature and the air (ambient) temperature."""

    o2: tuple[int, ...]
    exit_gas: int
    air: int

    @classmethod
    def of(cls, catalog: Catalog) -> EfficiencyColumns | None:
        """None when the catalog lacks one of them (the figure is then not given)."""
        o2 = [catalog.index[n] for n in catalog.of_kind("flue_o2")]
        exit_gas, air = catalog.of_kind("exit_gas_temperature"), catalog.of_kind("ambient_temperature")
        if not o2 or not exit_gas or not air or catalog.signal(exit_gas[0]).role is Role.CONTROLLABLE:
            return None
        return cls(tuple(o2), catalog.index[exit_gas[0]], catalog.index[air[0]])


def efficiency_change(
    catalog: Catalog, baseline: np.ndarray, controlled: np.ndarray, fuel: FuelAssumption = FuelAssumption()
) -> dict[str, Any]:
    """Mean dry flue gas loss of two runs of frames (n, signals) and the efficiency change in
    percentage points (+: the controlled run loses less), with the assumption stated; an empty
    dict when the catalog lacks what the estimate needs."""
    columns = EfficiencyColumns.of(catalog)
    if columns is None or not len(baseline) or not len(controlled):
        return {}

    def loss(frames: np.ndarray) -> float:
        o2 = frames[:, list(columns.o2)].mean(axis=1)
        return float(dry_flue_gas_loss_pct(o2, frames[:, columns.exit_gas], frames[:, columns.air]).mean())

    before, after = loss(np.asarray(baseline)), loss(np.asarray(controlled))
    return {
        "dry_flue_gas_loss_baseline_pct": before,
        "dry_flue_gas_loss_controlled_pct": after,
        "efficiency_change_points": before - after,
        "assumption": asdict(fuel),
        "method": "dry flue gas loss (ASME PTC 4 / EN 12952-15, simplified); moisture, unburnt, CO, radiation left out",
    }
