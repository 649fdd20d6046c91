"""A plant that is not the twin: learned from its historian CSV alone, driven through its own DCS tags."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import yaml

from boiler_ctrl.audit import EXIT_VERIFIED, audit_run
from boiler_ctrl.commands.cli import main as cli
from boiler_ctrl.commands.demo import commands_outside_limits
from boiler_ctrl.core.catalog import load_catalog
from boiler_ctrl.core.setup import load_setup
from boiler_ctrl.io.run_reader import read_run
from boiler_ctrl.nodes.dcs_sim import applied_moves
from boiler_ctrl.nodes.launcher import RunOptions, run_in_process
from boiler_ctrl.twin import foreign as foreign_plant

TICKS = 80
SEED = 11


def test_a_foreign_plant_is_learned_from_its_historian_and_balanced_through_its_dcs_tags(tmp_path):
    files = {
        "catalog": foreign_plant.catalog_document(),
        "controller": foreign_plant.config_document(),
        "tags": foreign_plant.tag_map_document(),
    }
    for name, document in files.items():
        (tmp_path / f"{name}.yaml").write_text(yaml.safe_dump(document, sort_keys=False))
    foreign_plant.write_historian_csv(tmp_path / "history.csv", ticks=4000, seed=3)
    model = tmp_path / "model.json"
    trained = cli(
        [
            "train",
            "--csv",
            str(tmp_path / "history.csv"),
            "--catalog",
            str(tmp_path / "catalog.yaml"),
            "--out",
            str(model),
        ]
    )
    assert trained == 0

    report_file = tmp_path / "dcs.json"
    script = str(Path(__file__).with_name("dcs_plant.py"))
    plant = subprocess.Popen(
        [sys.executable, script, str(TICKS), str(SEED), str(tmp_path / "tags.yaml"), str(report_file)]
    )
    try:
        served = run_in_process(
            RunOptions(
                source="dcs",
                models=model,  # no catalog: the model file carries the one it was trained for
                config=tmp_path / "controller.yaml",
                tag_map=tmp_path / "tags.yaml",
                record=tmp_path / "run",
                mode="ON",
                use_sim_time=True,
                ticks=TICKS - 1,
                wall_limit_s=60.0,
            )
        )
    finally:
        assert plant.wait(timeout=120) == 0
    dcs = json.loads(report_file.read_text())
    zones = len(foreign_plant.ZONES)
    spreads = [float(np.std(s["frame"][:zones])) for s in dcs["scans"]]
    spread_controlled = float(np.mean(spreads[foreign_plant.SETTLE_TICKS :]))
    baseline = foreign_plant.ForeignPlant(SEED)
    spreads = [float(np.std(baseline.step()[1][:zones])) for _ in range(TICKS)]
    spread_baseline = float(np.mean(spreads[foreign_plant.SETTLE_TICKS :]))

    catalog = load_catalog(tmp_path / "catalog.yaml")
    moves = applied_moves(dcs, catalog.max_move_per_tick)
    assert served.ticks >= TICKS - 2 and moves.size >= 0.85 * TICKS  # the first ticks fill the lag window
    assert moves.max() <= 1.0 + 1e-9  # at the plant, not only at the gate
    assert all(s.get("command_answers_scan", True) for s in dcs["scans"])
    # base control leaves the zones about 30 degC apart; measured controlled: about 12 degC
    assert spread_controlled < 0.6 * spread_baseline, (spread_controlled, spread_baseline)
    record = read_run(tmp_path / "run", catalog)
    n_commands, outside = commands_outside_limits(load_setup(model, config_path=tmp_path / "controller.yaml"), record)
    assert outside == 0 and n_commands >= 0.85 * TICKS
    report = audit_run(tmp_path / "run")  # from the recording alone: catalog, model, configuration inside
    assert report.exit_code == EXIT_VERIFIED, report.failures + report.gaps
    assert report.plant_side["lagging"] == 0 and report.plant_side["moves_over_limit"] == 0


def test_run_names_the_configuration_to_pass_when_the_default_does_not_fit_the_model(tmp_path, capsys):
    (tmp_path / "catalog.yaml").write_text(yaml.safe_dump(foreign_plant.catalog_document(), sort_keys=False))
    foreign_plant.write_historian_csv(tmp_path / "history.csv", ticks=400, seed=3)
    model = str(tmp_path / "model.json")
    assert (
        cli(
            [
                "train",
                "--csv",
                str(tmp_path / "history.csv"),
                "--catalog",
                str(tmp_path / "catalog.yaml"),
                "--out",
                model,
                "--lags",
                "1",
            ]
        )
        == 0
    )
    capsys.readouterr()
    assert cli(["run", "--source", "dcs", "--models", model, "--record", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert "unknown group 'zone_temperatures'" in err and "pass --config" in err and "foreign-unit-2" in err
    assert len(err) < 1000, err  # no screenful of names
    assert not (tmp_path / "run").exists()
