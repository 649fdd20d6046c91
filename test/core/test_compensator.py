from __future__ import annotations

import numpy as np
import pytest

from boiler_ctrl.core.compensator import ErrorCompensator, load_state, save_state
from boiler_ctrl.core.errors import ModelError


def test_mean_of_the_last_s_errors():
    comp = ErrorCompensator(2, window=3)
    np.testing.assert_array_equal(comp.compensation(), [0.0, 0.0])
    for e in ([1, 10], [2, 20], [3, 30], [4, 40]):
        comp.update(np.array(e, dtype=float))
    np.testing.assert_allclose(comp.compensation(), [3.0, 30.0])  # mean of the last three
    comp.update(np.array([np.nan, 1.0]))  # a non-finite error is ignored
    np.testing.assert_allclose(comp.compensation(), [3.0, 30.0])


def test_state_round_trips(tmp_path):
    comp = ErrorCompensator(3, window=4)
    rng = np.random.default_rng(0)
    for _ in range(6):
        comp.update(rng.normal(size=3))
    path = tmp_path / "state.json"
    save_state(comp.state("abc", 123), path)
    back, stamp = ErrorCompensator.from_state(load_state(path), "abc", 3, str(path))
    assert stamp == 123
    np.testing.assert_allclose(back.compensation(), comp.compensation())
    comp.update(np.ones(3))
    back.update(np.ones(3))
    np.testing.assert_allclose(back.compensation(), comp.compensation())


def test_state_of_another_model_or_altered_is_refused(tmp_path):
    comp = ErrorCompensator(2, window=2)
    comp.update(np.ones(2))
    state = comp.state("model-a", 1)
    with pytest.raises(ModelError, match="belongs to model model-a"):
        ErrorCompensator.from_state(state, "model-b", 2, "s.json")
    state["errors"][0][0] = 5.0
    with pytest.raises(ModelError, match="hash mismatch"):
        ErrorCompensator.from_state(state, "model-a", 2, "s.json")
