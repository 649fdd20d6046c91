"""``boiler-ctrl run --speed``: a tick shorter than the graph's decision latency is said, with
the frames decided late; lockstep says nothing about pace."""

from __future__ import annotations

from boiler_ctrl.commands.cli import main as cli


def test_run_says_when_frames_are_decided_late_at_its_speed(model_file, capfd):
    # 0.43 ms of wall time per tick: shorter than any decision of this graph (several hops and a QP)
    assert cli(["run", "--source", "sim", "--models", str(model_file), "--days", "0.2", "--speed", "1000000"]) == 0
    out, err = capfd.readouterr()
    assert "pace: a tick is 0.4 ms of wall time at --speed 1e+06" in out, out
    assert "frames were decided after the next one went out" in out
    assert "--speed is faster than the graph decides: frames were decided late" in err


def test_a_lockstep_run_says_nothing_about_pace(model_file, capfd):
    assert cli(["run", "--source", "sim", "--models", str(model_file), "--days", "0.05"]) == 0
    out, err = capfd.readouterr()
    assert "pace:" not in out and "decided late" not in err
