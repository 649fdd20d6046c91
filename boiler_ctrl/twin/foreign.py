"""A second plant that is not the twin: other names, counts, groups, dynamics, and a DCS fuel master.

Five furnace zones of an opposed-wall unit, two O2 probes, five mills and six secondary-air
dampers, with a hidden gain structure drawn from a seed (each zone fed mostly by two mills,
dampers shifting heat between neighbours), first-order lags, a load cycle, operator biases that
unbalance the zones, process noise and analyser error. Flue O2 follows the excess air
nonlinearly (O2 = 20.9 (lambda - 1) / lambda), so a linear model learned near base control is
biased where the controller takes the air. Base control shares the fuel demand over the mills
with biases and a small excitation, and trims the dampers on mean O2. The DCS fuel master owns
the total: a supervisory mill command is rescaled to the master's demand when it is applied, as
real masters do. Nothing here is shared with ``boiler_ctrl.twin.plant``: the controller must
learn this plant from its historian alone.

Used by the tests (the DCS-side process ``test/nodes/dcs_plant.py``) and by ``bench control
--plant foreign``.
"""

from __future__ import annotations

import copy
import csv
from pathlib import Path
from typing import Any

import numpy as np

ZONES = [f"furnace_t_{i}" for i in range(1, 6)]
O2 = ["o2_probe_a_pct", "o2_probe_b_pct"]
MILLS = [f"mill_{i}_feed_tph" for i in range(1, 6)]
DAMPERS = [f"sa_damper_{i}_pct" for i in range(1, 7)]
MEASURED = ["unit_load_mw", "fuel_demand_tph", "furnace_draft_pa"]
TICK_S = 432
START_NS = 1_780_000_000 * 10**9
SETTLE_TICKS = 10  # ticks a controller needs to fill its lag window and make its first moves
UNIT = 3  # foreign-unit-2's hidden gains
NOMINAL_DAMPER_PCT = 55.0
NOMINAL_EXCESS_AIR = 1.2  # lambda at nominal dampers and fuel: 3.5 % O2
O2_ANALYSER_NOISE_PCT = 0.03
TRIM_LIMIT = 0.12  # of excess air: the air master's O2 trim range (about 1.7 % O2)


def catalog_document() -> dict[str, Any]:
    signals: list[dict[str, Any]] = [
        {"name": z, "unit": "degC", "role": "target", "valid": [600, 1700], "kind": "zone_temperature"} for z in ZONES
    ]
    signals += [{"name": o, "unit": "pct", "role": "target", "valid": [0, 21], "kind": "flue_o2"} for o in O2]
    signals += [
        {"name": "unit_load_mw", "unit": "MW", "role": "measured", "valid": [0, 400], "kind": "load"},
        {"name": "fuel_demand_tph", "unit": "t/h", "role": "measured", "valid": [0, 250], "kind": "coal_demand"},
        {"name": "furnace_draft_pa", "unit": "Pa", "role": "measured", "valid": [-500, 500]},
    ]
    signals += [
        {
            "name": m,
            "unit": "t/h",
            "role": "controllable",
            "valid": [0, 60],
            "bounds": [8, 45],
            "max_move_per_tick": 2.5,
        }
        for m in MILLS
    ]
    signals += [
        {
            "name": d,
            "unit": "pct",
            "role": "controllable",
            "valid": [0, 100],
            "bounds": [20, 90],
            "max_move_per_tick": 4.0,
        }
        for d in DAMPERS
    ]
    return {
        "schema": "boiler_ctrl.catalog/1",
        "plant": "foreign-unit-2",
        "tick_s": TICK_S,
        "signals": signals,
        "groups": {"furnace": ZONES, "o2_probes": O2, "mills": MILLS, "secondary_air": DAMPERS},
    }


def config_document() -> dict[str, Any]:
    return {
        "schema": "boiler_ctrl.controller/1",
        "compensation_window": 50,
        "objective": {
            "balance": [
                {"group": "furnace", "weight": 1.0, "scale_per_unit": 10.0},
                {"group": "o2_probes", "weight": 1.0, "scale_per_unit": 0.1},
            ],
            "level": [
                {"group": "furnace", "direction": "maximize", "weight": 0.2, "scale_per_unit": 10.0},
                {"group": "o2_probes", "direction": "minimize", "weight": 0.2, "scale_per_unit": 0.1},
            ],
            "move_suppression": 0.05,
        },
        "constraints": {
            "sums": [
                {"group": "mills", "equals_signal": "fuel_demand_tph"},
                {"group": "secondary_air", "band_fraction_of_current": 0.05},
            ],
            # the probes' own error (drift and noise, about 0.06 % O2) is not in the prediction errors
            "outputs": [
                {
                    "group": "o2_probes",
                    "min": 2.0,
                    "margin_sigma": 2.0,
                    "margin_quantile": 0.95,
                    "analyser_accuracy": 0.1,
                }
            ],
        },
    }


def tag_map_document() -> dict[str, Any]:
    names = ZONES + O2 + MEASURED + MILLS + DAMPERS
    return {
        "in": {n: f"/unit2/ai/{n}" for n in names},
        "out": {n: f"/unit2/ao/{n}" for n in MILLS + DAMPERS},
        "heartbeat": "/unit2/ao/supervisor_alive",
    }


def names() -> list[str]:
    """Catalog order (targets, measured, controllables, as in :func:`catalog_document`)."""
    return ZONES + O2 + MEASURED + MILLS + DAMPERS


def o2_of_excess_air(excess_air: np.ndarray | float) -> np.ndarray:
    """Dry flue O2 (%) at an excess-air ratio lambda (air over stoichiometric air)."""
    ratio = np.maximum(np.asarray(excess_air, dtype=float), 1.0)
    return np.asarray(20.9 * (ratio - 1.0) / ratio)


class ForeignPlant:
    """One tick per :meth:`step`; ``command`` (mills then dampers) replaces base control's values
    (the mills rescaled by the fuel master to its demand).

    Args:
        seed: the disturbances (load, noise, base control's excitation).
        n_ticks: how long it runs (``step`` past it raises IndexError, as the twin does).
        start_ns: plant time of tick 0.
        unit: the unit itself (its hidden gains, biases and offsets): the same unit under many
            disturbance seeds is one plant on many days.
    """

    def __init__(self, seed: int, n_ticks: int = 10**9, start_ns: int = START_NS, unit: int = UNIT) -> None:
        rng = np.random.default_rng(unit)
        self.n_ticks, self.start_ns = n_ticks, start_ns
        n_z, n_m, n_d = len(ZONES), len(MILLS), len(DAMPERS)
        # each zone is fed mostly by two neighbouring mills; dampers move heat to their zone and
        # away from the neighbours
        self.mill_gain = np.zeros((n_z, n_m))
        for z in range(n_z):
            self.mill_gain[z, z] = rng.uniform(5.0, 8.0)
            self.mill_gain[z, (z + 1) % n_m] = rng.uniform(2.0, 4.0)
        self.damper_gain = rng.normal(0.0, 0.4, (n_z, n_d))
        for d in range(n_d):
            z = d % n_z
            self.damper_gain[z, d] += rng.uniform(1.0, 2.0)
            self.damper_gain[(z + 2) % n_z, d] -= rng.uniform(0.5, 1.0)
        # each probe sees mostly the dampers on its side of the duct
        self.o2_side = rng.uniform(0.0, 0.03, (2, n_d))
        self.o2_side[0, : n_d // 2] += 0.02
        self.o2_side[1, n_d // 2 :] += 0.02
        self.mill_bias = rng.uniform(-0.18, 0.18, n_m)  # operators' uneven mill loading
        self.damper_bias = rng.uniform(-8.0, 8.0, n_d)
        self.zone_offset = rng.normal(0.0, 12.0, n_z)
        self.rng = np.random.default_rng([unit, seed])
        self.temps = np.full(n_z, 1250.0)
        self.o2 = np.full(2, 3.5)  # the process value; the analysers add their error
        self.analyser_drift = np.zeros(2)
        self.mills = np.full(n_m, 24.0)
        self.dampers = np.full(n_d, NOMINAL_DAMPER_PCT)
        self.trim = 0.0
        self.tick = 0
        self.process_values = np.zeros(len(names()))

    def copy(self) -> ForeignPlant:
        """An independent plant in the same state (its random stream too): the yardstick probes
        copies for the true local gains."""
        return copy.deepcopy(self)

    @property
    def true_o2_pct(self) -> np.ndarray:
        """Flue O2 per probe as the process has it (no analyser error)."""
        return self.o2.copy()

    def demand_tph(self, load: float) -> float:
        return float(np.clip(load * 0.52, 60, 200))

    def base_control(self, demand: float) -> tuple[np.ndarray, np.ndarray]:
        share = 1.0 + self.mill_bias + self.rng.normal(0, 0.04, self.mills.size)
        mills = np.clip(demand * share / share.sum(), 8, 45)
        dampers = np.clip(NOMINAL_DAMPER_PCT + self.damper_bias + self.rng.normal(0, 2.0, self.dampers.size), 20, 90)
        return mills, dampers

    def step(self, command: np.ndarray | None = None) -> tuple[int, np.ndarray]:
        """Advance one tick; returns (stamp in ns, frame in catalog order)."""
        if self.tick >= self.n_ticks:
            raise IndexError(f"the plant was made for {self.n_ticks} ticks")
        self.tick += 1
        hours = self.tick * TICK_S / 3600
        load = 230 + 60 * np.sin(2 * np.pi * hours / 24) + self.rng.normal(0, 3)
        demand = self.demand_tph(load)
        if command is None:
            mills, dampers = self.base_control(demand)
        else:
            # the fuel master keeps its total: the supervisory command sets the distribution
            commanded = np.asarray(command[: self.mills.size], dtype=float)
            mills = np.clip(commanded * demand / max(commanded.sum(), 1e-9), 8, 45)
            dampers = np.asarray(command[self.mills.size :], dtype=float)
        self.mills, self.dampers = mills, dampers
        mill_dev = mills - mills.mean()
        damper_dev = dampers - NOMINAL_DAMPER_PCT
        # the air master follows fuel at its excess-air setpoint (trimmed on O2); the secondary-air
        # dampers throttle the windbox, so their mean moves the total air too
        excess_air = (NOMINAL_EXCESS_AIR + self.trim) * (dampers.mean() / NOMINAL_DAMPER_PCT) ** 0.8
        target_t = (
            1180
            + 0.35 * (load - 230)
            + self.mill_gain @ mill_dev
            + self.damper_gain @ damper_dev
            + self.zone_offset
            + 250.0 * (NOMINAL_EXCESS_AIR - excess_air)  # less dilution, a hotter furnace
        )
        target_o2 = o2_of_excess_air(excess_air) + self.o2_side @ damper_dev
        self.temps = 0.5 * self.temps + 0.5 * target_t + self.rng.normal(0, 3.0, self.temps.size)
        self.o2 = np.maximum(0.4 * self.o2 + 0.6 * target_o2 + self.rng.normal(0, 0.02, 2), 0.0)
        self.analyser_drift = 0.98 * self.analyser_drift + self.rng.normal(0, 0.01, 2)
        o2_read = self.o2 + self.analyser_drift + self.rng.normal(0, O2_ANALYSER_NOISE_PCT, 2)
        # slow O2 trim of the air master, bounded (a supervisory controller may hold O2 lower)
        self.trim = float(np.clip(self.trim + 0.004 * (3.5 - o2_read.mean()), -TRIM_LIMIT, TRIM_LIMIT))
        draft = -80 + self.rng.normal(0, 10)
        self.process_values = np.concatenate([self.temps, self.o2, [load, demand, draft], mills, dampers])
        frame = np.concatenate([self.temps, o2_read, [load, demand, draft], mills, dampers])
        return self.start_ns + self.tick * TICK_S * 10**9, frame


def write_historian_csv(path: Path, ticks: int, seed: int) -> None:
    """Base-control history as a historian exports it: shuffled rows, an extra column."""
    from boiler_ctrl.core.history import iso_from_ns

    plant = ForeignPlant(seed)
    rows = []
    for _ in range(ticks):
        stamp, frame = plant.step()
        rows.append([iso_from_ns(stamp), *(f"{v:.6f}" for v in frame), "ok"])
    order = np.random.default_rng(seed + 1).permutation(len(rows))
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["timestamp", *names(), "historian_quality"])
        writer.writerows(rows[i] for i in order)
