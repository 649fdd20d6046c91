"""Mode IDENTIFY through the graph: test moves recorded with every solution, commands inside the
limits, and an audit that re-derives each test-moved command from the recording."""

from __future__ import annotations

import numpy as np

from boiler_ctrl.audit import audit_run
from boiler_ctrl.audit.report import EXIT_VERIFIED
from boiler_ctrl.commands.demo import commands_outside_limits
from boiler_ctrl.core.catalog import load_catalog
from boiler_ctrl.core.gate import Mode
from boiler_ctrl.core.setup import load_setup
from boiler_ctrl.io.run_reader import read_run
from boiler_ctrl.nodes.launcher import RunOptions, run_in_process


def test_identification_runs_inside_the_limits_and_audits(model_file, tmp_path):
    catalog = load_catalog()
    run_in_process(
        RunOptions(source="sim", models=model_file, days=0.5, seed=21, record=tmp_path / "run", mode="IDENTIFY")
    )
    record = read_run(tmp_path / "run", catalog)
    moved = [s for s in record.solutions.values() if s.accepted and len(s.test_move)]
    assert len(moved) > 0.8 * len(record.solutions)
    assert sum("test move superimposed" in s.reason for s in moved) > 0.5 * len(moved)
    assert all(int(c.mode) == Mode.IDENTIFY for c in record.decisions.values() if c.heartbeat)
    n_commands, outside = commands_outside_limits(load_setup(model_file), record)
    assert n_commands > 0.8 * len(record.frames) and outside == 0
    spread = np.std([np.asarray(s.test_move) for s in moved], axis=0)
    assert np.all(spread > 0)  # every controllable is excited
    report = audit_run(tmp_path / "run")
    assert report.exit_code == EXIT_VERIFIED, report.failures[:5]
