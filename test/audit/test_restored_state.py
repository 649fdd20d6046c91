"""State that belongs to its run (issue #23, row 7): the predictor's compensator state lives in
the recording's own folder, is refused when it is another model's, another unit's or later than
the run, and when restored is announced on /controller/run_info so the audit's replay starts
from it."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from boiler_ctrl.audit import audit_run
from boiler_ctrl.core import topics
from boiler_ctrl.io.mcap_scan import scan_mcap
from boiler_ctrl.io.msgtypes import typestore_for
from boiler_ctrl.io.recording import COMPENSATOR_STATE, recording_files


@pytest.fixture(scope="module")
def earlier(model_file, tmp_path_factory) -> Any:  # type: ignore[no-untyped-def]
    """A run of half a plant day from day 2, and the compensator state it left."""
    from boiler_ctrl.nodes.launcher import RunOptions, run_in_process

    root = tmp_path_factory.mktemp("state")
    options = RunOptions(source="sim", models=model_file, days=0.5, seed=2, record=root / "runs" / "r", mode="ON")
    run_in_process(replace(options, start_day=2.0))
    state = root / "state.json"
    shutil.copy(root / "runs" / "r" / COMPENSATOR_STATE, state)
    return root, options, state


def _messages(run: Path, topic: str) -> list[Any]:
    out = []
    for path in recording_files(run):
        scan = scan_mcap(path)
        store = typestore_for(scan.definitions)
        out += [store.deserialize_cdr(m.data, m.schema) for m in scan.messages if topics.relative(m.topic) == topic]
    return out


def _first_compensation(run: Path) -> float:
    first = next(p for p in _messages(run, topics.PREDICTION) if p.valid)
    return float(max(abs(v) for v in first.compensation))


def test_a_run_under_a_name_used_before_does_not_inherit_its_state(earlier):
    """The earlier run's folder deleted, a new run under its name: nothing of the earlier run is
    restored (its state went with its folder), and nothing is hidden beside the recordings."""
    from boiler_ctrl.nodes.launcher import run_in_process

    root, options, _ = earlier
    shutil.rmtree(root / "runs" / "r")
    run_in_process(replace(options, start_day=0.0))
    assert not [p.name for p in (root / "runs").iterdir() if p.name.startswith(".")]
    report = audit_run(root / "runs" / "r")
    assert report.verdict == "VERIFIED", (report.failures[:5], report.gaps[:3])
    assert _first_compensation(root / "runs" / "r") == 0.0


def test_a_restored_state_is_announced_and_the_replay_starts_from_it(earlier, tmp_path):
    from boiler_ctrl.nodes.launcher import run_in_process

    _, options, earlier_state = earlier
    state = tmp_path / "state.json"  # the predictor goes on saving its own state to it
    shutil.copy(earlier_state, state)
    restored = json.loads(state.read_text())
    run = tmp_path / "later"
    run_in_process(replace(options, record=run, start_day=3.0, state_file=state))
    announced = [json.loads(i.compensator_state) for i in _messages(run, topics.RUN_INFO) if i.compensator_state]
    assert announced and announced[-1] == restored
    assert _first_compensation(run) > 0.0  # the first prediction was compensated with the restored errors
    report = audit_run(run)
    # the recording alone cannot vouch for a state from before it: its compensation is compared
    # again once the replay's window holds only recorded errors, and the span is named
    assert report.verdict == "VERIFIED_WITH_GAPS", (report.failures[:5], report.gaps[:3])
    assert any("cannot vouch for" in g for g in report.gaps), report.gaps


def test_a_state_that_ends_later_than_the_run_is_refused(earlier, tmp_path):
    """Another run's future: the predictor starts empty and says so (nothing announced)."""
    from boiler_ctrl.nodes.launcher import run_in_process

    _, options, earlier_state = earlier
    state = tmp_path / "state.json"
    shutil.copy(earlier_state, state)
    run = tmp_path / "before"
    run_in_process(replace(options, record=run, start_day=1.0, state_file=state))
    assert not [i for i in _messages(run, topics.RUN_INFO) if i.compensator_state]
    assert _first_compensation(run) == 0.0
    assert audit_run(run).verdict == "VERIFIED"


def test_a_restart_announcing_a_state_the_predictor_never_held_fails(genuine, tmp_path):
    """A forger inserts a predictor 'restart' whose announced state biases the zone errors by 25 K
    (hashed like a real one): the replay would start the new instance from it and re-derive its
    predictions exactly, so the state itself is checked against what the replay's compensator
    held at the tick the state names. Found by an attack on the audit."""
    from boiler_ctrl.core.hashing import sha256_json
    from boiler_ctrl.io.mcap_scan import ScannedMessage
    from boiler_ctrl.io.msgtypes import typestore
    from test.audit.rewriting import rewrite

    store = typestore()
    document = json.loads((genuine / COMPENSATOR_STATE).read_text())
    forged = "predictor pid 4242 started 1"
    first = 40

    def restart(messages):  # type: ignore[no-untyped-def]
        frames = [i for i, m in enumerate(messages) if topics.relative(m.topic) == topics.PLANT_FRAME]
        before = store.deserialize_cdr(messages[frames[first - 1]].data, messages[frames[first - 1]].schema)
        state = {k: v for k, v in document.items() if k != "sha256"}
        state["errors"] = [[e + 25.0 if j < 6 else e for j, e in enumerate(row)] for row in state["errors"]]
        state["last_stamp_ns"] = before.header.stamp.sec * 10**9 + before.header.stamp.nanosec
        state["sha256"] = sha256_json(state)
        info_at = [i for i, m in enumerate(messages) if topics.relative(m.topic) == topics.RUN_INFO][-1]
        info = store.deserialize_cdr(messages[info_at].data, messages[info_at].schema)
        info.header.frame_id, info.compensator_state = forged, json.dumps(state)
        at = messages[frames[first]]
        out = list(messages)
        for i in range(frames[first], len(out)):
            if topics.relative(out[i].topic) == topics.PREDICTION:
                msg = store.deserialize_cdr(out[i].data, out[i].schema)
                msg.header.frame_id = forged
                out[i] = ScannedMessage(
                    out[i].topic, out[i].schema, out[i].log_time_ns, store.serialize_cdr(msg, out[i].schema), 0
                )
        announcement = store.serialize_cdr(info, messages[info_at].schema)
        out.insert(
            frames[first],
            ScannedMessage(messages[info_at].topic, messages[info_at].schema, at.log_time_ns, announcement, 0),
        )
        return out

    report = audit_run(rewrite(genuine, tmp_path / "run", restart))
    assert any("announced a compensator state" in f and "not what the predictor held" in f for f in report.failures), (
        report.failures[:5]
    )
