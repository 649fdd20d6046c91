"""A history longer than train's default window is cut to its latest rows, with the rest
counted as dropped and a warning (issue #24: a 2 GB export must not exhaust memory in the fit)."""

from __future__ import annotations

import numpy as np

from boiler_ctrl.commands.train import latest_rows
from boiler_ctrl.core.history import NS_PER_S, PlantHistory, Provenance
from boiler_ctrl.io.historian_csv import BEYOND_MAX_ROWS


def test_the_latest_rows_are_kept_and_the_rest_counted(small_catalog):
    n = 1000
    stamps = np.arange(n, dtype=np.int64) * int(small_catalog.tick_s * NS_PER_S)
    values = np.zeros((n, len(small_catalog.names)))
    values[:, 0] = np.arange(n)
    history = PlantHistory(small_catalog.names, stamps, values, Provenance("export.csv", 1010, {"bad time": 10}))
    kept = latest_rows(history, 300, small_catalog)
    assert len(kept) == 300 and kept.values[0, 0] == 700 and kept.stamps_ns[-1] == stamps[-1]
    assert not np.shares_memory(kept.values, history.values)  # the rest can be freed
    assert kept.provenance is not None and kept.provenance.read == 1010
    assert kept.provenance.dropped["bad time"] == 10
    assert kept.provenance.dropped[BEYOND_MAX_ROWS] == 700
    assert sum(kept.provenance.dropped.values()) == 1010 - 300
