"""The models in force across recordings: each change placed in time, each re-identified model
after its parent, trained on the recordings given, byte for byte, that ended before it."""

from __future__ import annotations

import json
import shutil

from boiler_ctrl.audit.lineage import check_lineage
from boiler_ctrl.commands.cli import main as cli
from boiler_ctrl.core.hashing import sha256_json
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


# --- the change decided again (issue #23, row 1) ------------------------------------------------


def _forged(model_path, tmp_path, change, name="forged.json"):  # type: ignore[no-untyped-def]
    """The model file edited as a forger would, outside the project: JSON, then re-hashed."""
    document = json.loads(model_path.read_text())
    change(document)
    document.pop("sha256")
    document["sha256"] = sha256_json(document)
    path = tmp_path / name
    path.write_text(json.dumps(document))
    return path


def _run_with(model_path, tmp_path, name="forged_run"):  # type: ignore[no-untyped-def]
    from boiler_ctrl.nodes.launcher import RunOptions, run_in_process

    run = tmp_path / name
    run_in_process(
        RunOptions(source="sim", models=model_path, days=0.2, seed=21, record=run, mode="ON", start_day=14.5)
    )
    return run


def _raise_feeder_1(document):  # type: ignore[no-untyped-def]
    """coal feeder 1's region raised by 8 t/h (the region record still says what it granted)."""
    side = document["validity"]["controllables"]["coal_feed_01_tph"]
    side[1] = min(side[1] + 8.0, 34.9)


def test_a_region_grown_beyond_the_decision_fails_naming_the_side(reidentified, tmp_path):
    forged = _forged(reidentified.model_path, tmp_path, _raise_feeder_1)
    run = _run_with(forged, tmp_path)
    lineage = check_lineage([reidentified.identify_run, run])
    assert lineage.exit_code == 4, (lineage.failures, lineage.gaps)
    granted = float(reidentified.model.validity.upper[0])
    said = [f for f in lineage.failures if "coal_feed_01_tph high" in f]
    assert said and f"{granted:.6g}" in said[0] and "policy allows one step" in said[0], lineage.failures
    assert cli(["audit", str(reidentified.identify_run), str(run)]) == 4


def test_a_policy_looser_than_allowed_fails_even_when_consistent(reidentified, tmp_path):
    """A forger with the project's own code: the decision taken again under a step of the whole
    span, region and record consistent. Only the policy allowed can refuse it."""
    from dataclasses import replace

    from boiler_ctrl.core.model import save_model
    from boiler_ctrl.core.reidentification import GrowthPolicy, proposed_region, region_decision
    from boiler_ctrl.io.run_reader import read_run, recordings_evidence

    model, previous, catalog = reidentified.model, reidentified.previous, reidentified.catalog
    evidence = recordings_evidence(previous, [read_run(reidentified.identify_run, catalog)], catalog)
    proposed = proposed_region(previous.validity, model.training["region"]["sides"], catalog)
    granted, record = region_decision(previous, proposed, evidence, catalog, GrowthPolicy(max_step_fraction=1.0))
    save_model(replace(model, validity=granted, training={**model.training, "region": record}), tmp_path / "m.json")
    run = _run_with(tmp_path / "m.json", tmp_path)
    lineage = check_lineage([reidentified.identify_run, run])
    assert any("looser policy than allowed" in f and "step of 1" in f for f in lineage.failures), lineage.failures
    # the same model, audited under a policy that allows it: the decision holds
    allowed = check_lineage([reidentified.identify_run, run], allowed=GrowthPolicy(max_step_fraction=1.0))
    assert not allowed.failures, allowed.failures


def test_evidence_the_recordings_do_not_hold_fails(reidentified, tmp_path):
    def more_evidence(document):  # type: ignore[no-untyped-def]
        side = document["training"]["region"]["sides"][0]
        side["ticks_beyond"] += 40

    run = _run_with(_forged(reidentified.model_path, tmp_path, more_evidence), tmp_path)
    lineage = check_lineage([reidentified.identify_run, run])
    assert any("ticks_beyond" in f and "the recordings give" in f for f in lineage.failures), lineage.failures


def test_given_its_history_the_data_region_is_derived_again_and_holds(reidentified):
    from boiler_ctrl.audit.lineage import History
    from boiler_ctrl.io.bag import read_history_bag

    history = History(reidentified.history, lambda catalog: read_history_bag(reidentified.history, catalog))
    lineage = check_lineage([reidentified.identify_run, reidentified.next_run], histories=[history])
    assert lineage.verdict == "VERIFIED", (lineage.failures, lineage.gaps)
    assert any("the data region from its history" in c and c.endswith("the same") for c in lineage.changes), (
        lineage.changes
    )


def test_a_model_trained_on_history_and_recordings_without_a_parent_is_their_data_region(reidentified, tmp_path):
    """``train --recording`` without ``--previous``: the data's region of the history and the
    recordings together (each source's own box joined). The audit derived it from the history
    alone and failed it on every side the recording widened (a fresh-clone trial: 44 failures);
    now it merges the recordings the model names, and without them it is a gap, not a failure."""
    from dataclasses import replace

    from boiler_ctrl.audit.lineage import History
    from boiler_ctrl.io.bag import read_history_bag
    from boiler_ctrl.nodes.launcher import RunOptions, run_in_process

    trained = tmp_path / "data_region.json"
    args = ["train", "--bag", str(reidentified.history), "--recording", str(reidentified.identify_run)]
    assert cli([*args, "--lags", "2", "--out", str(trained)]) == 0
    options = RunOptions(source="sim", models=trained, days=0.1, seed=3, record=tmp_path / "run", mode="ON")
    run_in_process(replace(options, start_day=14.0))
    history = History(reidentified.history, lambda catalog: read_history_bag(reidentified.history, catalog))
    lineage = check_lineage([reidentified.identify_run, tmp_path / "run"], histories=[history])
    assert lineage.verdict == "VERIFIED", (lineage.failures, lineage.gaps)
    assert any("derived again from the history" in c for c in lineage.changes), lineage.changes
    alone = check_lineage([tmp_path / "run"], histories=[history])
    assert not alone.failures and any("recording" in g for g in alone.gaps), (alone.failures, alone.gaps)


def test_a_first_model_given_its_history_is_its_data_region(model_file, tmp_path):
    """A model trained from history only names the history's hash: given that history, its region
    is derived again; raised and re-hashed, it fails."""
    from boiler_ctrl.audit.lineage import History
    from boiler_ctrl.core.paths import config_dir
    from boiler_ctrl.io.bag import read_history_bag
    from boiler_ctrl.nodes.launcher import RunOptions, run_in_process

    bag = config_dir().parent / "bags" / "twin_3d"
    trained = tmp_path / "first.json"
    assert cli(["train", "--bag", str(bag), "--lags", "1", "--out", str(trained)]) == 0
    history = History(bag, lambda catalog: read_history_bag(bag, catalog))
    genuine = tmp_path / "genuine"
    run_in_process(RunOptions(source="sim", models=trained, days=0.1, seed=3, record=genuine, mode="ON"))
    lineage = check_lineage([genuine], histories=[history])
    assert lineage.verdict == "VERIFIED", (lineage.failures, lineage.gaps)
    assert any("derived again from the history" in c for c in lineage.changes), lineage.changes
    forged = _run_with(_forged(trained, tmp_path, _raise_feeder_1, "raised.json"), tmp_path, "raised")
    lineage = check_lineage([forged], histories=[history])
    assert any("coal_feed_01_tph high" in f and "its history" in f for f in lineage.failures), lineage.failures
    assert cli(["audit", str(forged), "--history", str(bag)]) == 4
