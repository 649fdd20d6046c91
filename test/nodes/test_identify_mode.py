"""Mode IDENTIFY through the graph: test moves recorded with every solution, commands inside the
limits, and an audit that re-derives each test-moved command from the recording."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from boiler_ctrl.audit import audit_run
from boiler_ctrl.audit.report import EXIT_FAILED, EXIT_VERIFIED
from boiler_ctrl.commands.demo import commands_outside_limits
from boiler_ctrl.core import topics
from boiler_ctrl.core.catalog import load_catalog
from boiler_ctrl.core.gate import Mode
from boiler_ctrl.core.setup import load_setup
from boiler_ctrl.io.run_reader import read_run
from boiler_ctrl.nodes.launcher import RunOptions, run_in_process
from test.audit.rewriting import edit, rewrite, set_item, unkeyed, values


@pytest.fixture(scope="module")
def identify_run(model_file, tmp_path_factory) -> Path:  # type: ignore[no-untyped-def]
    run = tmp_path_factory.mktemp("identify") / "run"
    run_in_process(RunOptions(source="sim", models=model_file, days=0.5, seed=21, record=run, mode="IDENTIFY"))
    return run


def test_identification_runs_inside_the_limits_and_audits(model_file, identify_run):
    catalog = load_catalog()
    record = read_run(identify_run, catalog)
    moved = [s for s in record.solutions.values() if s.accepted and len(s.test_move)]
    assert len(moved) > 0.8 * len(record.solutions)
    assert sum("test move superimposed" in s.reason for s in moved) > 0.5 * len(moved)
    assert all(int(c.mode) == Mode.IDENTIFY for c in record.decisions.values() if c.heartbeat)
    n_commands, outside = commands_outside_limits(load_setup(model_file), record)
    assert n_commands > 0.8 * len(record.frames) and outside == 0
    spread = np.std([np.asarray(s.test_move) for s in moved], axis=0)
    assert np.all(spread > 0)  # every controllable is excited
    report = audit_run(identify_run)
    assert report.exit_code == EXIT_VERIFIED, report.failures[:5]


def test_a_recorded_test_move_larger_than_the_design_draws_fails(model_file, identify_run, tmp_path):
    """A command passed off as a test move: the replay would re-derive the solution plus whatever
    the recording calls its test move, so a move the design cannot draw is a failure, named."""
    setup = load_setup(model_file)
    damper = setup.catalog.controllables.index("air_throttle_05_pct")
    too_large = 1.5 * setup.config.identification.amplitude_moves * setup.config.move_limits[damper]
    forged = rewrite(
        identify_run,
        tmp_path / "run",
        unkeyed(edit(topics.SOLUTION, 40, values(set_item(damper, too_large), "test_move"))),
    )
    report = audit_run(forged)
    assert report.exit_code == EXIT_FAILED
    assert any("recorded test move of air_throttle_05_pct is" in f and "the design" in f for f in report.failures)


def test_a_recorded_test_move_the_sequence_did_not_draw_fails(identify_run, tmp_path):
    """Within the design's size but of a forger's choosing (a damper pushed the other way): not the
    move the optimizer's sequence drew from the design's seed, so a failure, named; the genuine
    ticks after it still match their draws."""

    def flipped(move: np.ndarray) -> None:
        j = int(np.argmax(np.abs(move)))  # a channel that moved (a damper's common-mode half can cancel its own)
        move[j] = -move[j]

    forged = rewrite(identify_run, tmp_path / "run", unkeyed(edit(topics.SOLUTION, 40, values(flipped, "test_move"))))
    report = audit_run(forged)
    assert report.exit_code == EXIT_FAILED
    off = [f for f in report.failures if "is not the next one the design's sequence draws" in f]
    assert len(off) == 1, report.failures[:5]


def test_a_recorded_test_move_of_the_wrong_length_fails_without_a_crash(identify_run, tmp_path):
    def shortened(msg) -> None:  # type: ignore[no-untyped-def]
        msg.test_move = np.asarray(msg.test_move, dtype=float)[:-1]

    report = audit_run(rewrite(identify_run, tmp_path / "run", unkeyed(edit(topics.SOLUTION, 40, shortened))))
    assert report.exit_code == EXIT_FAILED
    assert any("recorded test move of 27 values, not 28 finite ones" in f for f in report.failures)
