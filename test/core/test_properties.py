"""Property tests: whatever the frame, the model gains and the mode sequence, no published command
is outside bounds or move limits, and nothing is published when it should not be."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from boiler_ctrl.core.catalog import load_catalog
from boiler_ctrl.core.config import load_config
from boiler_ctrl.core.gate import GateInput, Mode, SetpointGate
from boiler_ctrl.core.qp import OsqpController, TickProblem
from boiler_ctrl.core.setup import limits_of
from boiler_ctrl.core.validation import FrameValidator, InputState

CATALOG = load_catalog()
CONFIG = load_config(CATALOG)
N_Y, N_U = len(CATALOG.targets), len(CATALOG.controllables)
U_COLS = CATALOG.columns(CATALOG.controllables)
TICK_NS = 432 * 10**9


@st.composite
def scenarios(draw):  # type: ignore[no-untyped-def]
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    gain = rng.normal(0, draw(st.sampled_from([0.01, 1.0, 50.0])), (N_Y, N_U))
    ticks = draw(st.integers(3, 8))
    modes = draw(st.lists(st.sampled_from([Mode.OFF, Mode.ADVISORY, Mode.ON]), min_size=ticks, max_size=ticks))
    corrupt = draw(
        st.lists(st.sampled_from(["none", "none", "nan", "range", "big_move"]), min_size=ticks, max_size=ticks)
    )
    return rng, gain, modes, corrupt


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenarios())
def test_no_command_outside_limits_and_none_when_not_allowed(case):  # type: ignore[no-untyped-def]
    rng, gain, modes, corrupt = case
    controller = OsqpController(CATALOG, CONFIG, gain)
    gate = SetpointGate(limits_of(CATALOG, CONFIG), CATALOG.tick_s, Mode.ON)
    validator = FrameValidator(CATALOG, CONFIG.inputs)
    frame = (CATALOG.valid_min + CATALOG.valid_max) / 2
    frame[U_COLS] = rng.uniform(CATALOG.controllable_lower, CATALOG.controllable_upper)
    for tick, (mode, fault) in enumerate(zip(modes, corrupt, strict=True)):
        frame = frame + rng.normal(0, 0.5, frame.size)
        frame[U_COLS] = np.clip(frame[U_COLS], CATALOG.controllable_lower, CATALOG.controllable_upper)
        sent = frame.copy()
        if fault == "nan":
            sent[rng.integers(frame.size)] = np.nan
        elif fault == "range":
            sent[rng.integers(frame.size)] = 1e9
        checked = validator.check(CATALOG.names, sent, None, tick * TICK_NS)
        offset = rng.normal(0, 100, N_Y)
        u_now = checked.values[U_COLS]
        solution = controller.solve(TickProblem(offset, u_now, checked.values))
        values = solution.values.copy()
        if fault == "big_move":  # a solver bug: the gate must still refuse it
            values[rng.integers(N_U)] += 10 * CONFIG.move_limits.max()
        gate.request_mode(mode) if gate.mode is not Mode.HOLD else None
        accepted = solution.accepted and checked.state is InputState.GOOD
        decision = gate.decide(
            GateInput(tick, values, accepted, solution.code, solution.reason, tick, u_now, input_state=checked.state)
        )
        if decision.publish:
            assert decision.values is not None
            assert gate.mode is Mode.ON
            assert checked.state is InputState.GOOD
            assert np.all(decision.values >= CATALOG.controllable_lower - 1e-9)
            assert np.all(decision.values <= CATALOG.controllable_upper + 1e-9)
            assert np.all(np.abs(decision.values - u_now) <= CONFIG.move_limits + 1e-9)
            assert fault != "big_move" or not np.any(np.abs(values - u_now) > CONFIG.move_limits + 1e-9)
        if gate.mode is not Mode.ON:
            assert not decision.publish
        if solution.accepted:
            limits = controller.builder.bounds(TickProblem(offset, u_now, checked.values))
            assert controller.builder.verify(solution.values, TickProblem(offset, u_now, checked.values), limits) == ""
