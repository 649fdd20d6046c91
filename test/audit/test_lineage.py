"""The models in force across recordings: each change placed in time, each re-identified model
after its parent, trained on the recordings given, byte for byte, that ended before it."""

from __future__ import annotations

import shutil

from boiler_ctrl.audit.lineage import check_lineage
from boiler_ctrl.commands.cli import main as cli
from boiler_ctrl.core.history import iso_from_ns


def test_a_re_identified_model_after_its_parent_and_its_data_verifies(reidentified, capsys):
    lineage = check_lineage([reidentified.next_run, reidentified.identify_run])  # given in any order
    assert lineage.verdict == "VERIFIED", (lineage.failures, lineage.gaps)
    assert [r.model_sha256 for r in lineage.runs] == [reidentified.previous.sha256, reidentified.model.sha256]
    first_decision = lineage.runs[1].first_decision_ns
    assert any(
        c.startswith(iso_from_ns(first_decision)) and f"re-identified from {reidentified.previous.sha256[:12]}" in c
        for c in lineage.changes
    ), lineage.changes
    code = cli(["audit", str(reidentified.identify_run), str(reidentified.next_run)])
    assert code == 0 and "model lineage over 2 recordings: VERIFIED" in capsys.readouterr().out


def test_its_data_not_given_is_a_gap(reidentified):
    lineage = check_lineage([reidentified.next_run])
    assert lineage.verdict == "VERIFIED_WITH_GAPS" and not lineage.failures
    assert any("no recording given ran" in g for g in lineage.gaps)
    assert any("not among the recordings given" in g for g in lineage.gaps)


def test_a_training_recording_that_is_not_the_one_it_learned_from_fails(reidentified, tmp_path):
    altered = tmp_path / reidentified.identify_run.name
    shutil.copytree(reidentified.identify_run, altered)
    mcap = next(altered.glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes() + b"\0")  # one byte more: not the file the model learned from
    lineage = check_lineage([altered, reidentified.next_run])
    assert any("whose files are not the ones given" in f for f in lineage.failures), lineage.failures


def test_a_model_running_before_its_training_data_ended_fails(reidentified, model_file, tmp_path):
    """The identification recording was the model's data: a run of the re-identified model inside
    that time (the twin's clock started half a day into it) cannot have been decided by it."""
    from boiler_ctrl.nodes.launcher import RunOptions, run_in_process

    early = tmp_path / "early"
    run_in_process(
        RunOptions(
            source="sim", models=reidentified.model_path, days=0.2, seed=21, record=early, mode="ON", start_day=12.5
        )
    )
    lineage = check_lineage([reidentified.identify_run, early])
    assert any("overlap in time" in f for f in lineage.failures), lineage.failures
    assert any("had not ended when this model took effect" in f for f in lineage.failures), lineage.failures


def test_one_recording_given_twice_is_named_so(reidentified, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(reidentified.identify_run, copy)
    lineage = check_lineage([reidentified.identify_run, copy, reidentified.next_run])
    assert any("given twice" in f for f in lineage.failures), lineage.failures
    assert not any("overlap" in f for f in lineage.failures), lineage.failures


def test_a_model_grown_from_recordings_that_names_none_fails(reidentified, tmp_path):
    """A model file rewritten (and re-hashed) without its recordings: its region grew on evidence
    nobody can check any more."""
    from dataclasses import replace

    from boiler_ctrl.core.model import save_model
    from boiler_ctrl.nodes.launcher import RunOptions, run_in_process

    forged = replace(reidentified.model, training={**reidentified.model.training, "recordings": []})
    save_model(forged, tmp_path / "forged.json")
    run = tmp_path / "forged_run"
    run_in_process(
        RunOptions(source="sim", models=tmp_path / "forged.json", days=0.1, seed=21, record=run, start_day=16.0)
    )
    lineage = check_lineage([reidentified.identify_run, run])
    assert any("names no recording it learned from" in f for f in lineage.failures), lineage.failures
