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
from boiler_ctrl.core.config import load_config
from boiler_ctrl.io.run_reader import read_run
from boiler_ctrl.nodes.launcher import RunOptions, run_in_process
from test import foreign_plant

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

    plant = subprocess.Popen(
        [
            sys.executable,
            str(Path(__file__).with_name("dcs_plant.py")),
            str(TICKS),
            str(SEED),
            str(tmp_path / "tags.yaml"),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        run_in_process(
            RunOptions(
                source="dcs",
                models=model,
                catalog=tmp_path / "catalog.yaml",
                config=tmp_path / "controller.yaml",
                tag_map=tmp_path / "tags.yaml",
                record=tmp_path / "run",
                mode="ON",
                use_sim_time=True,
                wall_limit_s=30.0,
            )
        )
    finally:
        out, _ = plant.communicate(timeout=120)
    served = json.loads(out.splitlines()[-1])
    commanded, spread_controlled = served["commanded"], served["zone_spread_after_settling"]

    baseline = foreign_plant.ForeignPlant(SEED)
    spreads = [float(np.std(baseline.step()[1][: len(foreign_plant.ZONES)])) for _ in range(TICKS)]
    spread_baseline = float(np.mean(spreads[foreign_plant.SETTLE_TICKS :]))

    assert commanded >= 0.9 * TICKS
    # base control leaves the zones about 30 degC apart; measured controlled: about 12 degC
    assert spread_controlled < 0.6 * spread_baseline, (spread_controlled, spread_baseline)
    catalog = load_catalog(tmp_path / "catalog.yaml")
    record = read_run(tmp_path / "run", catalog)
    n_commands, outside = commands_outside_limits(catalog, load_config(catalog, tmp_path / "controller.yaml"), record)
    assert outside == 0 and n_commands >= 0.9 * TICKS
    report = audit_run(tmp_path / "run")  # from the recording alone: catalog, model, configuration inside
    assert report.exit_code == EXIT_VERIFIED, report.failures + report.gaps
