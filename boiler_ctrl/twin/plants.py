"""The simulated plants a closed loop can run on, by name: the twin, and a second plant of another
structure (``twin.foreign``), each with its own catalog, controller configuration and base-control
history. ``bench control --plant NAME`` measures every goal on either.

A plant steps one tick at a time (:class:`Plant`); its true process values (without analyser
error) and copies (for the yardstick's probes) are what only a simulation has.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from boiler_ctrl.core.catalog import Catalog, catalog_from_document, load_catalog
from boiler_ctrl.core.config import ControllerConfig, config_from_document, load_config
from boiler_ctrl.core.history import PlantHistory
from boiler_ctrl.twin import foreign
from boiler_ctrl.twin.plant import BoilerTwin, TwinParams
from boiler_ctrl.twin.simulate import ticks_for_days


class Plant(Protocol):
    """One simulated unit: :meth:`step` with a command (or None: base control) gives the tick's
    stamp and frame (catalog order)."""

    tick: int
    n_ticks: int

    def step(self, command: np.ndarray | None = None) -> tuple[int, np.ndarray]: ...

    @property
    def true_o2_pct(self) -> np.ndarray: ...

    @property
    def process_values(self) -> np.ndarray: ...

    def copy(self) -> Plant: ...


@dataclass(frozen=True)
class PlantSpec:
    """How to make one kind of plant: its catalog and configuration, and a plant of ``n_ticks``
    from a seed, its clock starting at ``start_ns`` (None: the plant's own start)."""

    name: str
    description: str
    catalog: Callable[[], Catalog]
    config: Callable[[Catalog], ControllerConfig]
    make: Callable[[Catalog, int, int, int | None], Plant]
    start_ns: int

    def plant(self, catalog: Catalog, days: float, seed: int, start_ns: int | None = None) -> Plant:
        return self.make(catalog, ticks_for_days(catalog, days), seed, start_ns)

    def history(self, catalog: Catalog, days: float, seed: int) -> PlantHistory:
        """``days`` of base-control operation: what the controller is trained on."""
        plant = self.plant(catalog, days, seed)
        stamps = np.empty(plant.n_ticks, dtype=np.int64)
        values = np.empty((plant.n_ticks, len(catalog.signals)))
        for i in range(plant.n_ticks):
            stamps[i], values[i] = plant.step()
        return PlantHistory(catalog.names, stamps, values)


def _twin(catalog: Catalog, n_ticks: int, seed: int, start_ns: int | None) -> Plant:
    params = TwinParams() if start_ns is None else TwinParams(start_ns=start_ns)
    return BoilerTwin(catalog, n_ticks, seed, params)


def _foreign(catalog: Catalog, n_ticks: int, seed: int, start_ns: int | None) -> Plant:
    # the plant's hidden gains come from its own seed: one unit, many days of disturbances
    return foreign.ForeignPlant(seed, n_ticks, foreign.START_NS if start_ns is None else start_ns)


PLANTS = {
    "twin": PlantSpec(
        "twin",
        "the digital twin: a tangentially fired 600 MW unit, the paper's 49 signals",
        load_catalog,
        load_config,
        _twin,
        TwinParams().start_ns,
    ),
    "foreign": PlantSpec(
        "foreign",
        "a second plant of another structure: opposed-wall, 5 zones, 5 mills under a DCS fuel master, 6 dampers",
        lambda: catalog_from_document(foreign.catalog_document(), source="foreign plant catalog"),
        lambda catalog: config_from_document(foreign.config_document(), catalog, source="foreign plant configuration"),
        _foreign,
        foreign.START_NS,
    ),
}
