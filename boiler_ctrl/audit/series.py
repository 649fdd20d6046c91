"""What the audit keeps for its pictures and KPIs, bounded whatever the recording's length."""

from __future__ import annotations

from array import array
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from boiler_ctrl.core.kpis import Kpi, plant_kpis

SERIES_POINTS = 4_000  # a picture shows no more points than this per series


class Decimated(list[Any]):
    """A series that keeps every ``stride``-th point appended, the stride doubling (and every
    other point kept dropped) each time :data:`SERIES_POINTS` are held. Series appended together
    stay in step."""

    def __init__(self, limit: int = SERIES_POINTS) -> None:
        super().__init__()
        self.limit, self.stride, self.seen = limit, 1, 0

    def append(self, item: Any) -> None:
        if self.seen % self.stride == 0:
            super().append(item)
            if len(self) >= self.limit:
                del self[1::2]
                self.stride *= 2
        self.seen += 1


class KpiFrames:
    """The columns the KPIs read, of every frame they are computed over: the only thing the
    audit keeps per tick (8 bytes per KPI column, about 70 bytes a tick on the twin)."""

    def __init__(self, kpis: Sequence[Kpi]) -> None:
        self.columns = sorted({c for k in kpis for c in k.columns})
        index = {c: i for i, c in enumerate(self.columns)}
        self.kpis = tuple(replace(k, columns=tuple(index[c] for c in k.columns)) for k in kpis)
        self.data = array("d")
        self.rows = 0

    def add(self, values: np.ndarray) -> None:
        self.data.extend(np.asarray(values, dtype=float)[self.columns].tolist())
        self.rows += 1

    def values(self) -> dict[str, float]:
        if not self.rows:
            return {}
        frames = np.frombuffer(self.data, dtype=np.float64).reshape(self.rows, len(self.columns))
        return plant_kpis(self.kpis, frames)
