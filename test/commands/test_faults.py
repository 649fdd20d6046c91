"""A slice of the fault campaign: bad input, a solver failure and a SIGKILL, audited."""

from __future__ import annotations

import pytest

from boiler_ctrl.commands.faults import SCENARIOS, run_scenario

CHOSEN = (
    "NaN in a critical signal",
    "stamp going backwards",
    "solver failure",
    "SIGKILL predictor",
    "SIGKILL setpoint",
    "SIGKILL recorder",
)


@pytest.mark.parametrize("name", CHOSEN)
def test_fault_is_detected_survived_and_never_commands_outside_limits(name, model_file, tmp_path):
    scenario = next(s for s in SCENARIOS if s.name == name)
    result = run_scenario(scenario, model_file, tmp_path, seed=7)
    assert result["commands_outside_limits"] == 0, result
    assert result["detected"], result
    assert result["survived"], result
    assert result["ticks_lost_in_recording"] <= 1, result
    assert result["audit_verdict"] in ("VERIFIED", "VERIFIED_WITH_GAPS"), result
    if scenario.expect_shed:
        assert result["shed_after_ticks"] is not None and result["shed_after_ticks"] <= 3
