"""A recording read back as evidence for re-identification: each valid prediction with the
usable frame one tick after it, and nothing across a gap or a trip."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from boiler_ctrl.core.history import NS_PER_S
from boiler_ctrl.io.run_reader import RunRecord, prediction_pairs


def test_prediction_pairs_skip_gaps_trips_and_invalid_predictions(catalog):
    tick_ns = int(catalog.tick_s * NS_PER_S)
    u_cols = catalog.columns(catalog.controllables)
    middle = (catalog.valid_min + catalog.valid_max) / 2
    middle[u_cols] = (catalog.controllable_lower + catalog.controllable_upper) / 2
    record = RunRecord()
    for k in (0, 1, 2, 3, 5):  # tick 4 missing: a gap
        record.frames[k * tick_ns] = middle + k
    record.frames[3 * tick_ns][u_cols[0]] = 0.0  # tick 3: a feeder tripped to zero
    n_y, n_u = len(catalog.targets), len(catalog.controllables)
    for k in range(5):
        record.predictions[k * tick_ns] = SimpleNamespace(
            valid=k != 1, target_names=catalog.targets, gain=np.full(n_y * n_u, k), offset=np.full(n_y, k)
        )
    gain, offset, u_next, y_next = prediction_pairs(record, catalog)
    # 0 -> 1 kept; 1 not valid; 2 -> 3 into a trip; 3 -> 4 a gap; 4 -> 5 kept
    assert offset[:, 0].tolist() == [0.0, 4.0]
    assert gain.shape == (2, n_y, n_u) and u_next.shape == (2, n_u) and y_next.shape == (2, n_y)
    np.testing.assert_allclose(u_next[0], middle[u_cols] + 1)
