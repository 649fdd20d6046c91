"""Signed recordings: the genuine one verifies with the public key; anything altered and
consistently re-hashed by someone without the private key fails; a crash cut is a gap."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from mcap.writer import Writer

from boiler_ctrl.audit import audit_run
from boiler_ctrl.commands.cli import main as cli
from boiler_ctrl.core import topics
from boiler_ctrl.io.mcap_scan import scan_mcap
from boiler_ctrl.io.signing import SIGNATURE_RECORD, load_public_key
from test.audit.rewriting import add, edit, rewrite, values


@pytest.fixture(scope="module")
def signed(model_file, tmp_path_factory) -> tuple[Path, Path]:  # type: ignore[no-untyped-def]
    work = tmp_path_factory.mktemp("signed")
    assert cli(["keygen", "--out", str(work / "keys")]) == 0
    args = ["run", "--source", "sim", "--days", "0.3", "--seed", "5", "--mode", "ON", "--models", str(model_file)]
    assert cli([*args, "--record", str(work / "run"), "--sign-key", str(work / "keys" / "recording_key.pem")]) == 0
    return work / "run", work / "keys" / "recording_key.pub.pem"


def test_a_signed_recording_verifies_with_its_key(signed):
    run, public = signed
    report = audit_run(run, load_public_key(public))
    assert report.verdict == "VERIFIED", report.failures[:3]
    assert report.signature.startswith("verified with key")
    assert audit_run(run).signature == "signed, not verified (no --verify-key)"


def test_a_consistent_rewrite_without_the_key_fails(signed, tmp_path):
    """The forger re-records with the project's own recorder: hashes, counts and metadata all
    consistent, only the signatures cannot be made."""
    run, public = signed
    altered = rewrite(run, tmp_path / "run", edit(topics.PLANT_FRAME, 30, values(add(0, 0.5))))
    report = audit_run(altered, load_public_key(public))
    assert report.verdict == "FAILED" and any("signature" in f for f in report.failures), report.failures[:3]


def test_a_different_key_fails(signed, tmp_path):
    run, _ = signed
    assert cli(["keygen", "--out", str(tmp_path / "other")]) == 0
    report = audit_run(run, load_public_key(tmp_path / "other" / "recording_key.pub.pem"))
    assert report.verdict == "FAILED" and any("not the key's" in f for f in report.failures), report.failures[:3]


def test_a_crash_cut_signed_recording_is_a_gap(signed, tmp_path):
    run, public = signed
    cut = tmp_path / "run"
    cut.mkdir()
    data = next(run.glob("*.mcap")).read_bytes()
    (cut / "run.mcap").write_bytes(data[: int(len(data) * 0.6)])
    report = audit_run(cut, load_public_key(public))
    assert report.verdict == "VERIFIED_WITH_GAPS", report.failures[:3]


def test_the_cli_says_signed_and_exits_by_verdict(signed, capsys):
    run, public = signed
    assert cli(["audit", str(run), "--verify-key", str(public), "--json", str(run.parent / "audit.json")]) == 0
    assert "signature: verified with key" in capsys.readouterr().out
    assert json.loads((run.parent / "audit.json").read_text())["signature"].startswith("verified")


# --- signed means complete (issue #23, row 2) --------------------------------------------------


def _strip_and_cut(run: Path, dst: Path, change=None) -> Path:  # type: ignore[no-untyped-def]
    """A forger's rewrite with the mcap library (no project code): every signature record but
    the first left out, the messages as stored (``change`` may alter them), the file ended after
    its last message like a crash (no data end, no summary)."""
    scan = scan_mcap(next(run.glob("*.mcap")))
    first = next(r for r in scan.metadata if r.name == SIGNATURE_RECORD)
    messages = change(list(scan.messages)) if change else scan.messages
    dst.mkdir()
    with (dst / "run.mcap").open("wb") as stream:
        writer = Writer(stream, use_chunking=False)
        writer.start(profile="ros2", library="forger")
        for name, data in scan.attachments.items():
            writer.add_attachment(0, 0, name, "application/json", data)
        schemas: dict[str, int] = {}
        channels: dict[str, int] = {}
        for i, m in enumerate(messages):
            if i == first.after_messages:
                writer.add_metadata(SIGNATURE_RECORD, first.values)
            if m.schema not in schemas:
                text = scan.definitions[m.schema].encode()
                schemas[m.schema] = writer.register_schema(m.schema, "ros2msg", text)
            if m.topic not in channels:
                channels[m.topic] = writer.register_channel(m.topic, "cdr", schemas[m.schema])
            writer.add_message(channels[m.topic], m.log_time_ns, m.data, m.log_time_ns, i)
    return dst


def test_signatures_stripped_then_cut_like_a_crash_fail(signed, tmp_path):
    """A crash leaves at most one flush unsigned; the rest signed, or it is forgery."""
    run, public = signed
    report = audit_run(_strip_and_cut(run, tmp_path / "stripped"), load_public_key(public))
    assert report.exit_code == 4, (report.failures[:3], report.gaps[:3])
    assert any("not signed" in f and "more than one flush" in f for f in report.failures), report.failures[:3]


def test_a_command_altered_in_the_unsigned_tail_fails(signed, tmp_path):
    """The command's and its decision's reason rewritten alike, where nothing was left signed."""

    def reason(m):  # type: ignore[no-untyped-def]
        m.reason = "optimum; approved by the shift lead"

    def alter(messages):  # type: ignore[no-untyped-def]
        return edit(topics.DECISION, -3, reason)(edit(topics.SETPOINT, -3, reason)(messages))

    run, public = signed
    report = audit_run(_strip_and_cut(run, tmp_path / "altered", alter), load_public_key(public))
    assert report.exit_code == 4, (report.failures[:3], report.gaps[:3])
    assert any(f.startswith("signature") for f in report.failures), report.failures[:3]


def test_a_genuine_kill_of_the_signed_recorder_leaves_nothing_unsigned(model_file, signed, tmp_path):
    """SIGKILL of the recorder under --processes: the restarted one continues in NAME_1.mcap. Each
    flush (the tick's messages and their signature) reaches the file in one write: the first file
    ends with a signature, nothing is unsigned, and the recording is verified with gaps."""
    from boiler_ctrl.io.command_keys import make_command_keys
    from boiler_ctrl.nodes.launcher import RunOptions, run_processes

    _, public = signed
    command_key, _ = make_command_keys(tmp_path / "keys")  # ON with --processes signs every command
    key = public.with_name("recording_key.pem")
    record = tmp_path / "run"
    options = RunOptions(
        source="sim",
        models=model_file,
        days=0.4,
        seed=5,
        record=record,
        mode="ON",
        sign_key=key,
        processes=True,
        kill=("recorder", 25),
        stats_file=tmp_path / "stats.json",
        command_key=command_key,
    )
    run_processes(options)
    assert (record / f"{record.name}_1.mcap").exists()  # the recorder was killed and continued
    report = audit_run(record, load_public_key(public))
    assert report.exit_code == 3, (report.failures[:5], report.gaps[:5])
    assert not [line for line in report.failures + report.gaps if "not signed" in line], report.gaps
    assert report.signature.startswith("verified with key")
