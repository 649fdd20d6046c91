"""Two units on one DDS domain, each under its own namespace, closed loop on its own twin seed:
no message crosses, each recording holds only its own unit, and each audits VERIFIED."""

from __future__ import annotations

import os
import subprocess
import sys

from boiler_ctrl.audit import audit_run
from boiler_ctrl.audit.report import EXIT_VERIFIED
from boiler_ctrl.core import topics
from boiler_ctrl.core.catalog import load_catalog
from boiler_ctrl.io.mcap_scan import scan_mcap
from boiler_ctrl.io.msgtypes import typestore_for
from boiler_ctrl.io.recording import recording_files
from boiler_ctrl.io.run_reader import read_run
from boiler_ctrl.nodes.discovery import RANGE, discovery_settings

DAYS = 0.3


def recorded(run_dir, topic):  # type: ignore[no-untyped-def]
    """The decoded messages on ``topic`` (any namespace) of a recording."""
    out = []
    for path in recording_files(run_dir):
        scan = scan_mcap(path)
        store = typestore_for(scan.definitions)
        out += [store.deserialize_cdr(m.data, m.schema) for m in scan.messages if topics.relative(m.topic) == topic]
    return out


def _run(model_file, tmp_path, unit: str, seed: int, env: dict[str, str]) -> subprocess.Popen[str]:
    command = [
        *(sys.executable, "-m", "boiler_ctrl.commands.cli", "run", "--source", "sim"),
        *("--models", str(model_file), "--days", str(DAYS), "--seed", str(seed), "--mode", "ON"),
        *("--namespace", unit, "--record", str(tmp_path / unit), "--wall-limit-s", "120"),
    ]
    return subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_two_units_on_one_domain_do_not_cross(model_file, tmp_path):
    catalog = load_catalog()
    env = dict(os.environ)  # the same ROS_DOMAIN_ID for both: only the namespaces keep them apart
    runs = {unit: _run(model_file, tmp_path, unit, seed, env) for unit, seed in (("unit1", 11), ("unit2", 12))}
    outputs = {unit: proc.communicate(timeout=180) for unit, proc in runs.items()}
    for unit, proc in runs.items():
        assert proc.returncode == 0, outputs[unit][1][-2000:]
    frames = {}
    for unit in runs:
        names = {m.topic for path in recording_files(tmp_path / unit) for m in scan_mcap(path).messages}
        assert names and all(name.startswith(f"/{unit}/") for name in names), names
        record = read_run(tmp_path / unit, catalog)
        # both twins tick on the same stamps: a frame from the other unit would be a second one
        assert record.counts["plant/frame"] == len(record.frames) > 0
        assert record.counts.get("controller/setpoint", 0) > 0.8 * len(record.frames)
        frames[unit] = record.frames
        report = audit_run(tmp_path / unit)
        assert report.exit_code == EXIT_VERIFIED, report.failures[:5]
        # diagnostics: one status per node, named by its full name, the unit's own only
        statuses = {s.name for d in recorded(tmp_path / unit, topics.DIAGNOSTICS) for s in d.status}
        assert statuses == {f"/{unit}/{node}" for node in ("plant_sim", "predictor", "optimizer", "setpoint")}
    common = sorted(set(frames["unit1"]) & set(frames["unit2"]))
    assert common and any((frames["unit1"][s] != frames["unit2"][s]).any() for s in common)  # two plants


def test_an_unset_discovery_range_becomes_localhost_and_says_so(model_file, tmp_path):
    values, line = discovery_settings({}, None)
    assert values == {RANGE: "LOCALHOST"} and "unset" in line
    assert discovery_settings({RANGE: "SUBNET"}, None)[0] == {}  # an explicit environment is respected
    env = {k: v for k, v in os.environ.items() if k != RANGE}
    assert "ROS_DOMAIN_ID" in env  # the test's own domain stays
    probe = (
        "import os, sys; from boiler_ctrl.commands.cli import main; rc = main(sys.argv[1:]); "
        f"print('EFFECTIVE', os.environ.get('{RANGE}')); sys.exit(rc)"
    )
    done = subprocess.run(
        [
            *(sys.executable, "-c", probe, "run", "--source", "sim", "--models", str(model_file)),
            *("--days", "0.05", "--mode", "ADVISORY", "--wall-limit-s", "60"),
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert f"discovery: {RANGE} was unset; using LOCALHOST" in done.stderr
    assert "EFFECTIVE LOCALHOST" in done.stdout
