"""The genuine recording the audit tests alter: 0.6 plant days on the twin, closed loop, mode ON."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def genuine(model_file, tmp_path_factory) -> Path:  # type: ignore[no-untyped-def]
    from boiler_ctrl.nodes.launcher import RunOptions, run_in_process

    run_dir = tmp_path_factory.mktemp("genuine") / "run"
    run_in_process(RunOptions(source="sim", models=model_file, days=0.6, seed=9, record=run_dir, mode="ON"))
    return run_dir
