"""Run the twin under its base control: the plant history the controller learns from."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from boiler_ctrl.core.catalog import Catalog
from boiler_ctrl.core.errors import ConfigError
from boiler_ctrl.core.history import PlantHistory
from boiler_ctrl.twin.plant import BoilerTwin, TwinParams


def ticks_for_days(catalog: Catalog, days: float) -> int:
    if not days > 0:
        raise ConfigError(f"--days must be positive, got {days}")
    return max(1, round(days * 86_400.0 / catalog.tick_s))


def simulate_history(
    catalog: Catalog,
    days: float,
    seed: int,
    params: TwinParams | None = None,
    progress: Callable[[int], None] | None = None,
) -> PlantHistory:
    """``days`` of base-control operation, one row per tick (trips included, as a historian logs them)."""
    n_ticks = ticks_for_days(catalog, days)
    twin = BoilerTwin(catalog, n_ticks, seed, params)
    stamps = np.empty(n_ticks, dtype=np.int64)
    values = np.empty((n_ticks, len(catalog.signals)))
    for i in range(n_ticks):
        stamps[i], values[i] = twin.step()
        if progress is not None:
            progress(1)
    return PlantHistory(catalog.names, stamps, values)
