"""The DCS path as a real DCS drives it: a separate process publishes each tag on its own topic, one by
one in a random order with small delays, a /clock edge per scan, and never waits for the
controller. The invariants are checked where they matter, at the plant: what it applied never
moved more than a move limit in one scan, and every command it took answered the scan it came in.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from boiler_ctrl.audit import audit_run
from boiler_ctrl.commands.cli import main as cli
from boiler_ctrl.core import topics
from boiler_ctrl.core.catalog import load_catalog
from boiler_ctrl.io.mcap_scan import scan_mcap
from boiler_ctrl.io.msgtypes import typestore
from boiler_ctrl.nodes.dcs_sim import applied_moves
from boiler_ctrl.nodes.launcher import RunOptions, run_in_process
from test.nodes.recording_waits import GENEROUS_S, decisions, wait_for_decisions

TICKS = 60
CATALOG = load_catalog()
TRICKLE = ("--trickle-ms", "3", "--command-window-s", "0.5")


def drive(model: Path, run_dir: Path, *dcs_args: str, ticks: int = TICKS, seed: int = 4) -> dict[str, Any]:
    """Run the graph against the DCS process for ``ticks`` scans; returns the DCS side's report."""
    report = run_dir.with_suffix(".json")
    command = [sys.executable, "-m", "boiler_ctrl.nodes.dcs_sim", "--ticks", str(ticks), "--seed", str(seed)]
    plant = subprocess.Popen([*command, "--report", str(report), *TRICKLE, *dcs_args])
    try:
        run_in_process(
            RunOptions(
                source="dcs",
                models=model,
                record=run_dir,
                mode="ON",
                use_sim_time=True,
                ticks=ticks - 2,
                wall_limit_s=120.0,
            )
        )
    finally:
        assert plant.wait(timeout=120) == 0
    return json.loads(report.read_text())


def recorded(run_dir: Path, topic: str) -> list[Any]:
    scan = scan_mcap(next(run_dir.glob("*.mcap")))
    store = typestore()
    return [store.deserialize_cdr(m.data, m.schema) for m in scan.messages if topics.relative(m.topic) == topic]


def recorded_frames(run_dir: Path) -> list[Any]:
    return recorded(run_dir, topics.PLANT_FRAME)


def assert_frames_from_one_scan(report: dict[str, Any], run_dir: Path) -> None:
    """Every value a frame calls good is the DCS's value of the scan the frame is stamped with."""
    scans = {s["stamp_ns"]: np.array(s["frame"]) for s in report["scans"]}
    frames = recorded_frames(run_dir)
    assert frames, "no frame recorded"
    for frame in frames:
        stamp = frame.header.stamp.sec * 10**9 + frame.header.stamp.nanosec
        assert stamp in scans, "a frame stamped with a time the DCS never scanned"
        good = np.asarray(frame.quality) == 0
        mixed = np.flatnonzero(good & (np.asarray(frame.values) != scans[stamp]))
        assert not mixed.size, f"frame {frame.sequence}: {mixed.size} good values from another scan"


def assert_safe_at_the_plant(report: dict[str, Any], supervised_at_least: int, late_scans: int = 0) -> None:
    """Moves within limits at the plant; every command the plant applied answers the scan it came
    in; at most one command in flight per late scan, refused by its echo."""
    moves = applied_moves(report, CATALOG.max_move_per_tick)
    assert moves.size >= supervised_at_least, f"only {moves.size} scans supervised"
    assert moves.max() <= 1.0 + 1e-9, f"the plant moved {moves.max():.2f} move limits in one scan"
    answered = [s["command_answers_scan"] for s in report["scans"] if "command_answers_scan" in s]
    late = [i for i, ok in enumerate(answered) if not ok]
    assert not late, f"{len(late)} commands did not answer the scan they came in (first: command {late[0]})"
    refused = [i for i, s in enumerate(report["scans"]) if "command_refused_stale" in s]
    assert len(refused) <= late_scans, f"{len(refused)} commands answered an older scan (scans {refused})"


def test_start_up_while_the_first_scan_trickles_in(model_file, tmp_path):
    report = drive(model_file, tmp_path / "run", "--wait-for-controller", "--join-mid-scan")
    assert_safe_at_the_plant(report, supervised_at_least=TICKS - 10)
    assert_frames_from_one_scan(report, tmp_path / "run")
    first = recorded_frames(tmp_path / "run")[0]
    assert not any(first.quality), "the first frame must not hold tags the bridge never received in its scan"


@pytest.mark.parametrize("tag", ["zone2_temp_degc", "air_throttle_03_pct"], ids=["target", "controllable read-back"])
def test_a_tag_that_stops_for_four_scans(model_file, tmp_path, tag):
    report = drive(model_file, tmp_path / "run", "--wait-for-controller", "--drop", f"{tag}:20:4")
    assert_frames_from_one_scan(report, tmp_path / "run")
    # HOLD while the tag is bad and a few good frames to resume; every other scan supervised
    assert_safe_at_the_plant(report, supervised_at_least=TICKS - 20)
    dropped = [s for i, s in enumerate(report["scans"]) if 22 <= i < 24]
    assert all(s["applied"] is None or s["applied"] == report["scans"][19]["applied"] for s in dropped)
    modes = [(m.name, m.reason) for m in recorded(tmp_path / "run", topics.MODE)]
    held = [i for i, (name, reason) in enumerate(modes) if name == "HOLD" and tag in reason]
    assert held and modes[-1][0] == "ON", modes  # /controller/mode says HOLD, why, and the return


def test_a_late_scan_gets_no_command_from_the_scan_before(model_file, tmp_path):
    report = drive(model_file, tmp_path / "run", "--wait-for-controller", "--late", "25", "--late", "40")
    assert_frames_from_one_scan(report, tmp_path / "run")
    # a late scan can catch the bridge's answer to the scan before in flight: the echo refuses it
    assert_safe_at_the_plant(report, supervised_at_least=TICKS - 10, late_scans=2)
    refused = [i for i, s in enumerate(report["scans"]) if "command_refused_stale" in s]
    assert all(i in (26, 41) for i in refused), refused  # only right after the late scans


def test_the_audit_sees_the_plant_side_and_fails_a_lagging_plant(model_file, tmp_path):
    """A plant that applies each command one scan late (what the old bridge made of a start-up
    race): the recording must fail the audit, naming the first lagging tick."""
    drive(model_file, tmp_path / "lag", "--wait-for-controller", "--lag-scans", "1", ticks=30)
    report = audit_run(tmp_path / "lag")
    assert report.verdict == "FAILED"
    assert any("plant applied the command" in f and "late" in f for f in report.failures), report.failures[:5]
    assert report.plant_side["lagging"] > 0


def test_the_audit_of_a_healthy_dcs_run_shows_the_plant_side(model_file, tmp_path):
    drive(model_file, tmp_path / "run", "--wait-for-controller", ticks=30)
    report = audit_run(tmp_path / "run")
    assert report.verdict in ("VERIFIED", "VERIFIED_WITH_GAPS"), report.failures[:5]
    side = report.plant_side
    assert side["commands_checked"] >= 20 and side["lagging"] == 0 and side["moves_over_limit"] == 0
    assert side["largest_move_moves"] <= 1.0 + 1e-9
    assert np.isfinite(side["largest_move_moves"])


def test_ctrl_c_ends_a_dcs_run_cleanly_and_counts_the_ticks_served(model_file, tmp_path):
    report = tmp_path / "dcs.json"
    plant = subprocess.Popen(
        [sys.executable, "-m", "boiler_ctrl.nodes.dcs_sim", "--ticks", "400", "--report", str(report), *TRICKLE]
    )
    cli_args = ["run", "--source", "dcs", "--sim-time", "--mode", "ON", "--models", str(model_file)]
    run = subprocess.Popen(
        [sys.executable, "-m", "boiler_ctrl.commands.cli", *cli_args, "--record", str(tmp_path / "run")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        wait_for_decisions(tmp_path / "run", 15)
        run.send_signal(signal.SIGINT)
        out, err = run.communicate(timeout=GENEROUS_S)
    finally:
        plant.kill()
        plant.wait()
    assert run.returncode == 0, err
    served = int(out.split(" ticks served")[0].split()[-1])
    assert served >= 15 and served >= len(decisions(tmp_path / "run")) - 1, out
    assert "lifecycle" not in err and "context is invalid" not in err and "Traceback" not in err, err
    assert (tmp_path / "run" / "metadata.yaml").is_file()


def test_a_start_that_fails_leaves_no_recording_behind(model_file, tmp_path, write_yaml):
    bad = write_yaml({"schema": "boiler_ctrl.controller/1", "compensation_window": 0}, "bad.yaml")
    args = ["run", "--source", "sim", "--days", "0.05", "--models", str(model_file), "--record", str(tmp_path / "run")]
    assert cli([*args, "--config", str(bad)]) == 2
    assert not (tmp_path / "run").exists()
    assert cli(args) == 0  # the corrected retry uses the same name
    assert (tmp_path / "run" / "metadata.yaml").is_file()
