from __future__ import annotations

import numpy as np
import pytest

from boiler_ctrl.core.compensator import (
    ErrorCompensator,
    check_restore_time,
    check_state,
    load_state,
    restored_compensator,
    save_state,
    unit_of,
)
from boiler_ctrl.core.errors import ModelError

UNIT = unit_of("twin", "/unit2")


def test_mean_of_the_last_s_errors():
    comp = ErrorCompensator(2, window=3)
    np.testing.assert_array_equal(comp.compensation(), [0.0, 0.0])
    for e in ([1, 10], [2, 20], [3, 30], [4, 40]):
        comp.update(np.array(e, dtype=float))
    np.testing.assert_allclose(comp.compensation(), [3.0, 30.0])  # mean of the last three
    comp.update(np.array([np.nan, 1.0]))  # a non-finite error is ignored
    np.testing.assert_allclose(comp.compensation(), [3.0, 30.0])


def test_state_round_trips_naming_its_model_unit_run_and_end(tmp_path):
    comp = ErrorCompensator(3, window=4)
    rng = np.random.default_rng(0)
    for _ in range(6):
        comp.update(rng.normal(size=3))
    path = tmp_path / "run" / "state.json"  # the recording's folder may not exist yet
    save_state(comp.state("abc", 123, UNIT, "run 1"), path)
    restore = check_state(load_state(path), model_sha256="abc", unit=UNIT, n_targets=3, source=str(path))
    assert (restore.last_stamp_ns, restore.run) == (123, "run 1")
    back = restore.compensator
    np.testing.assert_allclose(back.compensation(), comp.compensation())
    comp.update(np.ones(3))
    back.update(np.ones(3))
    np.testing.assert_allclose(back.compensation(), comp.compensation())
    check_restore_time(restore, 124, "s.json")  # it ends before the first frame: restored


def test_state_of_another_model_unit_or_later_time_or_altered_is_refused():
    comp = ErrorCompensator(2, window=2)
    comp.update(np.ones(2))
    state = comp.state("model-a", 1_000, UNIT, "run 1")
    with pytest.raises(ModelError, match="belongs to model model-a"):
        check_state(state, model_sha256="model-b", unit=UNIT, n_targets=2, source="s.json")
    with pytest.raises(ModelError, match="of unit"):
        check_state(state, model_sha256="model-a", unit=unit_of("twin", ""), n_targets=2, source="s.json")
    restore = check_state(state, model_sha256="model-a", unit=UNIT, n_targets=2, source="s.json")
    with pytest.raises(ModelError, match="not before the first frame"):
        check_restore_time(restore, 1_000, "s.json")  # another run's, later than this one's clock
    state["errors"][0][0] = 5.0
    with pytest.raises(ModelError, match="hash mismatch"):
        restored_compensator(state, "model-a", 2, "s.json")


def test_a_state_of_the_first_format_is_refused():
    state = {"schema": "boiler_ctrl.compensator/1", "model_sha256": "a", "window": 2, "errors": []}
    with pytest.raises(ModelError, match="not a compensator state"):
        restored_compensator(state, "a", 2)


def test_each_target_s_spread_is_what_its_own_window_leaves():
    """Per target S: the spread is the RMS of the errors each target's own S leaves, the raw RMS
    where compensation is off (its bias stays in), as the reviewer's case (S = 1 beside S = 50)."""
    rng = np.random.default_rng(8)
    errors = np.cumsum(rng.normal(0, 1, (60, 3)), axis=0) + 5.0
    comp = ErrorCompensator(3, 60, [1, 0, 50])
    for row in errors:
        comp.update(row)
    spread = comp.spread(10)
    assert spread is not None
    steps = np.diff(errors[:, 0])  # S = 1 leaves e_t - e_(t-1)
    assert spread[0] == pytest.approx(np.sqrt(np.mean(steps**2)))
    assert spread[1] == pytest.approx(np.sqrt(np.mean(errors[:, 1] ** 2)))
    left = errors[50:, 2] - np.array([errors[t - 50 : t, 2].mean() for t in range(50, 60)])
    assert spread[2] == pytest.approx(np.sqrt(np.mean(left**2)))
