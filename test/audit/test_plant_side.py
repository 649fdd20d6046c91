"""The plant side judged as the plant's, not its fuel master's (issue #23, row 6): a DCS master
that rescales the feeders to its own demand, configured as the README says for a DCS without a
master demand tag (``band_fraction_of_current: 0``), is no lag and no move over a limit; a
plant that really applies a command late, or moves more than a limit, still fails."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

from boiler_ctrl.audit.plant_side import PlantSide
from boiler_ctrl.audit.report import AuditReport, Node
from boiler_ctrl.audit.ticks import Tick
from boiler_ctrl.core.paths import config_dir
from boiler_ctrl.core.setup import load_setup


def _band0_config(path: Path) -> Path:
    document = yaml.safe_load((config_dir() / "controller.yaml").read_text())
    document["constraints"]["sums"] = [
        {"group": "coal_feeders", "band_fraction_of_current": 0.0},  # no demand tag: the total stays
        {"group": "air_throttles", "band_fraction_of_current": 0.1},
    ]
    path.write_text(yaml.safe_dump(document))
    return path


def test_an_honest_run_on_a_plant_whose_fuel_master_rescales_verifies(model_file, tmp_path):
    """The twin's fuel master rescales the commanded feeders to its demand every tick."""
    from boiler_ctrl.audit import audit_run
    from boiler_ctrl.nodes.launcher import RunOptions, run_in_process

    config = _band0_config(tmp_path / "band0.yaml")
    run = tmp_path / "run"
    run_in_process(RunOptions(source="sim", models=model_file, config=config, days=2.0, seed=4, record=run, mode="ON"))
    report = audit_run(run)
    assert report.verdict == "VERIFIED", (report.failures[:5], report.gaps[:5])
    side = report.plant_side
    assert side["lagging"] == 0 and side["moves_over_limit"] == 0, side
    assert side["rescaled_by_master"] >= 0.9 * side["commands_checked"], side  # the master was at work
    assert side["largest_move_moves"] <= 1.0 + 1e-6


@pytest.fixture
def setup(model_file, tmp_path):  # type: ignore[no-untyped-def]
    return load_setup(model_file, config_path=_band0_config(tmp_path / "band0.yaml"))


def _frame(setup, u: np.ndarray):  # type: ignore[no-untyped-def]
    values = np.zeros(len(setup.catalog.names))
    values[setup.u_cols] = u
    return SimpleNamespace(values=values, quality=np.zeros(len(values), dtype=np.uint8))


def _ticks(setup, applied, commands):  # type: ignore[no-untyped-def]
    """Frames showing ``applied[k]`` as the read-back, each answered by ``commands[k]``."""
    tick_ns = int(setup.catalog.tick_s * 1e9)
    return [
        Tick((k * tick_ns, 0), frame=_frame(setup, u), command=SimpleNamespace(values=c))
        for k, (u, c) in enumerate(zip(applied, commands, strict=True))
    ]


def _judged(setup, ticks, restart_at: int | None = None) -> AuditReport:  # type: ignore[no-untyped-def]
    """The plant side of a complete recording, with a setpoint restart between the ticks before
    and at ``restart_at``."""
    tick_ns = setup.catalog.tick_s * 1e9
    report = AuditReport(run_dir="synthetic", complete=True, tick_ns=tick_ns)
    if restart_at is not None:
        report.restarted(
            "setpoint restarted", Node.SETPOINT, int((restart_at - 1) * tick_ns), int(restart_at * tick_ns)
        )
    side = PlantSide(setup)
    for tick in ticks:
        side.tick(tick)
    side.finish(report, "dcs")
    return report


def _closed_loop(setup, n: int, late: int = 0, seed: int = 0, late_at: int = -1):  # type: ignore[no-untyped-def]
    """``(read-backs, commands)`` of ``n`` ticks: each command a move limit at most from the frame
    it answers, the feeders' total kept (band 0); the plant applies it ``late`` ticks late (the
    command of ``late_at`` alone: one tick late), and its master rescales the feeders by a few %
    to its own demand."""
    rng = np.random.default_rng(seed)
    limits = setup.limits
    applied = [(limits.lower + limits.upper) / 2]
    commands: list[np.ndarray] = []
    for k in range(n):
        move = rng.uniform(-1, 1, applied[-1].size) * limits.max_move
        move[:12] -= move[:12].mean()
        commands.append(applied[-1] + np.clip(move, -limits.max_move, limits.max_move))
        followed = commands[max(k - (1 if k == late_at else late), 0)].copy()
        followed[:12] *= 1.0 + rng.uniform(-0.03, 0.03)
        applied.append(followed)
    return applied[:n], commands


def test_the_masters_rescale_is_no_move_and_no_lag(setup):
    applied, commands = _closed_loop(setup, 40)
    report = _judged(setup, _ticks(setup, applied, commands))
    assert not report.failures, report.failures
    assert report.plant_side["rescaled_by_master"] == report.plant_side["commands_checked"] == 39
    assert report.plant_side["largest_move_moves"] <= 1.0 + 1e-9


def test_a_command_applied_a_tick_late_still_fails_beside_the_master(setup):
    applied, commands = _closed_loop(setup, 40, late=1)
    report = _judged(setup, _ticks(setup, applied, commands))
    assert any("1 tick(s) late" in f for f in report.failures), report.failures


def test_a_command_applied_late_beside_a_restart_is_a_gap_and_anywhere_else_a_failure(setup):
    """A restarted setpoint node's first command may miss the scan it was meant for; a lag many
    ticks from any restart is the plant's (or a bridge's) and fails however the run restarted."""
    ticks = _ticks(setup, *_closed_loop(setup, 40, late_at=20))
    beside = _judged(setup, ticks, restart_at=19)
    assert not [f for f in beside.failures if "late" in f], beside.failures
    assert any("beside a restart" in g and "1 tick(s) late" in g for g in beside.gaps), beside.gaps
    far = _judged(setup, ticks, restart_at=5)
    assert any("1 tick(s) late" in f for f in far.failures), far.failures
    assert not [g for g in far.gaps if "late" in g], far.gaps


def test_a_move_over_the_limit_at_the_plant_still_fails(setup):
    applied, commands = _closed_loop(setup, 20)
    applied[10][12] = commands[9][12] = applied[9][12] + 1.5 * setup.limits.max_move[12]  # a throttle, 1.5 limits
    report = _judged(setup, _ticks(setup, applied, commands))
    assert any("air_throttle_01_pct moved 1.5 move limits" in f for f in report.failures), report.failures
