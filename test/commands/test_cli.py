"""The boiler-ctrl command line: help, exit codes and messages for bad input."""

from __future__ import annotations

import pytest

from boiler_ctrl.commands.cli import main


def test_help_lists_every_command(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    for command in ("catalog", "simulate", "plot"):
        assert command in out


def test_simulate_then_plot(tmp_path, capsys):
    assert (
        main(
            [
                "simulate",
                "--days",
                "0.5",
                "--seed",
                "3",
                "--out",
                str(tmp_path / "bag"),
                "--csv",
                str(tmp_path / "h.csv"),
            ]
        )
        == 0
    )
    assert "100 frames" in capsys.readouterr().out
    png = tmp_path / "h.png"
    assert main(["plot", str(tmp_path / "bag"), "--out", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (
        main(
            [
                "plot",
                "--csv",
                str(tmp_path / "h.csv"),
                "--out",
                str(tmp_path / "o2.png"),
                "--signals",
                "o2_left_pct,o2_right_pct",
            ]
        )
        == 0
    )


@pytest.mark.parametrize("days", ["0", "-2"])
def test_simulate_refuses_non_positive_days(days, tmp_path, capsys):
    assert main(["simulate", "--days", days, "--out", str(tmp_path / "bag")]) == 2
    assert "--days must be positive" in capsys.readouterr().err
    assert not (tmp_path / "bag").exists()


def test_plot_refuses_an_unknown_signal(tmp_path, capsys):
    assert main(["simulate", "--days", "0.2", "--out", str(tmp_path / "bag")]) == 0
    assert main(["plot", str(tmp_path / "bag"), "--out", str(tmp_path / "x.png"), "--signals", "zone9_temp"]) == 2
    assert "unknown signals 'zone9_temp' (catalog" in capsys.readouterr().err


def test_simulate_refuses_an_existing_output(tmp_path, capsys):
    (tmp_path / "bag").mkdir()
    assert main(["simulate", "--days", "0.2", "--out", str(tmp_path / "bag")]) == 2
    assert "exists already" in capsys.readouterr().err


def test_audit_of_a_folder_that_does_not_exist_says_so(tmp_path, capsys):
    assert main(["audit", str(tmp_path / "nope")]) != 0
    assert "nope: no such recording folder" in capsys.readouterr().err


def test_commanding_on_targets_no_better_than_persistence_is_warned(model_file, monkeypatch, capsys):
    """Training warns of such targets; a run that commands on them warns again, where it matters."""
    from dataclasses import replace

    from boiler_ctrl.commands.run import _warn_of_weak_targets
    from boiler_ctrl.core import model as model_module

    model = model_module.load_model(model_file)
    weak = replace(model, fits=(replace(model.fits[0], persistence_mse=0.0), *model.fits[1:]))
    monkeypatch.setattr(model_module, "load_model", lambda path: weak)
    _warn_of_weak_targets(model_file, "ON")
    err = capsys.readouterr().err
    assert f"mode ON on a model no better than persistence on its test rows for {model.targets[0]}" in err, err
