"""Re-identification through ``train``: history and the controller's own recording of an
identification run; the region grows from the previous model's by at most the step per side,
every side's decision and the data it came from are in the new model's provenance."""

from __future__ import annotations

import json

import numpy as np

from boiler_ctrl.commands.cli import main as cli
from boiler_ctrl.core.catalog import Role, load_catalog
from boiler_ctrl.io.bag import write_history_bag
from boiler_ctrl.twin.simulate import simulate_history


def test_the_region_grows_by_at_most_the_step_on_each_side(reidentified):
    catalog, previous, model, step = reidentified.catalog, reidentified.previous, reidentified.model, reidentified.step
    old, new = previous.validity, model.validity
    span = old.upper - old.lower
    assert np.all(new.lower >= old.lower - step * span - 1e-9)
    assert np.all(new.upper <= old.upper + step * span + 1e-9)
    for g in catalog.groups.values():
        if g.role is Role.CONTROLLABLE:
            (lo, hi), (new_lo, new_hi) = old.group_sums[g.name], new.group_sums[g.name]
            assert new_lo >= lo - step * (hi - lo) - 1e-9 and new_hi <= hi + step * (hi - lo) + 1e-9


def test_the_new_model_says_which_data_which_model_and_why_each_side_moved(reidentified):
    previous, model = reidentified.previous, reidentified.model
    region = model.training["region"]
    assert region["previous_model_sha256"] == previous.sha256
    assert region["evidence_ticks"] > 200
    assert region["sides"], "the identification run went beyond the region somewhere"
    assert all(s["verdict"] in ("grew", "held", "shrank") and s["reason"] for s in region["sides"])
    assert any(s["ticks_beyond"] > 0 for s in region["sides"])
    (recording,) = model.training["recordings"]
    assert recording["models_in_force"] == [previous.sha256]
    assert all(len(sha) == 64 for sha in recording["files"].values()) and recording["frames"] >= 300
    json.dumps(model.training)  # the provenance is plain JSON


def test_the_search_is_validated_on_each_source_so_the_new_model_beats_persistence(reidentified):
    """Validated on the last rows of the whole, the search saw almost none of the identification
    regime and every target of the re-identified model lost to persistence (zone 1: MSE 646 vs
    98); each source now keeps its share of the validation rows."""
    model = reidentified.model
    zones = [fit for name, fit in zip(model.targets, model.fits, strict=True) if name.startswith("zone")]
    assert all(fit.beats_persistence for fit in zones), [(f.validation_mse, f.persistence_mse) for f in zones]


def test_previous_without_a_recording_is_refused(model_file, tmp_path, capsys):
    catalog = load_catalog()
    bag = write_history_bag(tmp_path / "history", simulate_history(catalog, 1, seed=5))
    code = cli(["train", "--bag", str(bag), "--previous", str(model_file), "--out", str(tmp_path / "m.json")])
    assert code == 2
    assert "--previous needs --recording" in capsys.readouterr().err
    assert not (tmp_path / "m.json").exists()


def test_a_recording_that_overlaps_the_history_is_said(reidentified, tmp_path, capsys):
    """A recording made without --start-day has the history's stamps: its frames were dropped as
    repeated without a word (a fresh-clone trial). Now train says how many and why."""
    catalog = load_catalog()
    bag = write_history_bag(tmp_path / "history", simulate_history(catalog, 14, seed=31))  # covers day 12
    args = ["train", "--bag", str(bag), "--recording", str(reidentified.identify_run), "--lags", "2"]
    assert cli([*args, "--out", str(tmp_path / "m.json")]) == 0
    err = capsys.readouterr().err
    assert "overlaps the history in time" in err and str(reidentified.identify_run) in err, err
