"""Signed recordings: the genuine one verifies with the public key; anything altered and
consistently re-hashed by someone without the private key fails; a crash cut is a gap."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from boiler_ctrl.audit import audit_run
from boiler_ctrl.commands.cli import main as cli
from boiler_ctrl.core import topics
from boiler_ctrl.io.signing import load_public_key
from test.audit.test_tamper import add, edit, rewrite, values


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
