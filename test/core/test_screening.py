"""Training and the run time agree on what valid data is (issue #21.4): rows the run time's input
check refuses are not learned from, counted by reason, and a long dead stretch is named."""

from __future__ import annotations

import numpy as np

from boiler_ctrl.core.config import CONFIG_SCHEMA, config_from_document
from boiler_ctrl.core.features import DataType
from boiler_ctrl.core.history import NS_PER_S, PlantHistory
from boiler_ctrl.core.reasons import ReasonCode
from boiler_ctrl.core.screening import LONG_STRETCH_TICKS, refused_text, screen
from boiler_ctrl.core.tick import InputCheck, ReceivedFrame
from boiler_ctrl.core.training import train_models
from boiler_ctrl.core.validation import InputState


def _history(catalog, n=1500, seed=4):  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(seed)
    middle = (catalog.valid_min + catalog.valid_max) / 2
    values = middle + rng.normal(0, 1e-3, (n, len(catalog.names))) * (catalog.valid_max - catalog.valid_min)
    u = catalog.columns(catalog.controllables)
    values[:, u] = rng.uniform(catalog.controllable_lower, catalog.controllable_upper, (n, u.size))
    stamps = np.arange(n, dtype=np.int64) * int(catalog.tick_s * NS_PER_S)
    return PlantHistory(catalog.names, stamps, values)


def test_a_dead_analyser_is_refused_in_training_as_at_run_time(small_catalog):
    policy = config_from_document({"schema": CONFIG_SCHEMA}, small_catalog).inputs
    history = _history(small_catalog)
    o2 = small_catalog.index["o2_a"]
    values = history.values.copy()
    values[300:800, o2] = 0.0  # the analyser died: 0 % while the unit fires, 500 ticks
    dead = PlantHistory(history.names, history.stamps_ns, values)
    screened = screen(dead, small_catalog, policy)
    # the run time's own check, frame by frame: the rows it would not use are the rows removed
    check = InputCheck(small_catalog, policy)
    refused = [
        check.check(ReceivedFrame(int(dead.stamps_ns[i]), dead.names, dead.values[i])).input_state
        is not InputState.GOOD
        for i in range(len(dead))
    ]
    kept = set(screened.history.stamps_ns.tolist())
    assert kept == {int(s) for s, r in zip(dead.stamps_ns, refused, strict=True) if not r}
    assert sum(refused) >= 480  # stuck from the 20th equal frame on, and the recovery after
    assert refused_text(ReasonCode.INPUT_SHED) in screened.dropped
    assert sum(screened.dropped.values()) == sum(refused)
    (stretch,) = screened.long_stretches
    assert stretch.signal == "o2_a" and stretch.ticks >= LONG_STRETCH_TICKS
    # and training on it learns from none of those rows, and says why it left them out
    model, _ = train_models(dead, small_catalog, DataType.C, source="dead", lags_grid=(0,), input_policy=policy)
    dropped = model.training["rows"]["dropped"]
    assert dropped[refused_text(ReasonCode.INPUT_SHED)] == screened.dropped[refused_text(ReasonCode.INPUT_SHED)]
    assert model.training["screening"]["long_bad_stretches"][0]["signal"] == "o2_a"


def test_a_clean_history_loses_no_row_to_the_screen(small_catalog):
    policy = config_from_document({"schema": CONFIG_SCHEMA}, small_catalog).inputs
    history = _history(small_catalog)
    screened = screen(history, small_catalog, policy)
    assert len(screened.history) == len(history) and not screened.dropped and not screened.long_stretches
