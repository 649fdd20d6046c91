"""The command path attacked as someone on the plant network would (issue #22): the twin behind the
DCS topics in a process of its own (``dcs_sim``), the controller's graph here, and the attacker in
a third process with its own DDS participant (``intruder.py``). Only the controller's own checked,
signed commands may reach the DCS, and every intruder is named while it is there.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from boiler_ctrl.audit import audit_run
from boiler_ctrl.core import topics
from boiler_ctrl.core.catalog import load_catalog
from boiler_ctrl.core.reasons import ReasonCode
from boiler_ctrl.io.mcap_scan import scan_mcap
from boiler_ctrl.io.msgtypes import typestore_for
from boiler_ctrl.io.recording import recording_files
from boiler_ctrl.nodes.dcs_sim import applied_moves
from boiler_ctrl.nodes.launcher import RunOptions, run_in_process
from boiler_ctrl.nodes.recorder import MAX_MESSAGE_BYTES

CATALOG = load_catalog()
TICK_NS = round(CATALOG.tick_s * 1e9)
HERE = Path(__file__).resolve().parent
TRICKLE = ("--trickle-ms", "3", "--command-window-s", "0.5")
DCS_SIM = (sys.executable, "-m", "boiler_ctrl.nodes.dcs_sim")


def recorded(run_dir: Path, topic: str) -> list[tuple[int, Any]]:
    """``(log time, message)`` of every recorded message on ``topic`` (any namespace)."""
    out = []
    for path in recording_files(run_dir):
        scan = scan_mcap(path)
        store = typestore_for(scan.definitions)
        out += [
            (m.log_time_ns, store.deserialize_cdr(m.data, m.schema))
            for m in scan.messages
            if topics.relative(m.topic) == topic
        ]
    return out


def stamp_ns_of(stamp: Any) -> int:
    return int(stamp.sec) * 10**9 + int(stamp.nanosec)


def stamp_of(msg: Any) -> int:
    return stamp_ns_of(msg.header.stamp)


def attack(
    model: Path,
    tmp_path: Path,
    mode: str,
    *,
    ticks: int = 44,
    after: int = 12,
    scans: int = 8,
    name: str = "intruder",
    intruder_options: tuple[str, ...] = (),
    **options: Any,
) -> tuple[dict[str, Any], dict[str, Any], Path]:
    """The graph against the DCS process, with the intruder in a third; returns the DCS side's
    report, the intruder's report and the recording."""
    dcs_report, intruder_report, run_dir = tmp_path / "dcs.json", tmp_path / "intruder.json", tmp_path / "run"
    dcs = subprocess.Popen(
        [*DCS_SIM, "--ticks", str(ticks), "--seed", "5", "--report", str(dcs_report), "--wait-for-controller", *TRICKLE]
    )
    attacker = (sys.executable, str(HERE / "intruder.py"), mode, str(intruder_report))
    intruder = subprocess.Popen(
        [*attacker, "--after", str(after), "--scans", str(scans), "--linger-s", "1", "--name", name, *intruder_options]
    )
    try:
        run_in_process(
            RunOptions(
                source="dcs",
                models=model,
                record=run_dir,
                mode="ON",
                use_sim_time=True,
                ticks=ticks - 2,
                wall_limit_s=150.0,
                **options,
            )
        )
    finally:
        assert dcs.wait(timeout=120) == 0
        assert intruder.wait(timeout=60) == 0
    return json.loads(dcs_report.read_text()), json.loads(intruder_report.read_text()), run_dir


def modes(run_dir: Path) -> list[Any]:
    return [msg for _, msg in recorded(run_dir, topics.MODE)]


def bridge_errors(run_dir: Path) -> list[Any]:
    """The DCS bridge's ERROR statuses on /diagnostics."""
    statuses = [s for _, d in recorded(run_dir, topics.DIAGNOSTICS) for s in d.status]
    return [s for s in statuses if s.name.endswith("/dcs_bridge") and int(s.level) == 2]


def value_of(status: Any, key: str) -> str:
    return {kv.key: kv.value for kv in status.values}.get(key, "")


def code_in(status: Any) -> ReasonCode | None:
    code = value_of(status, "reason_code")
    return ReasonCode(int(code)) if code else None


def assert_held_for(run_dir: Path, code: ReasonCode, began_ns: int, *words: str) -> Any:
    """HOLD for ``code`` within two scans of ``began_ns``, its reason naming ``words``; returns it."""
    held = [m for m in modes(run_dir) if m.name == "HOLD" and m.reason_code == code]
    assert held, [(m.name, m.reason) for m in modes(run_dir)]
    first = held[0]
    assert stamp_of(first) - began_ns <= 2 * TICK_NS, (stamp_of(first) - began_ns) / TICK_NS
    for word in words:
        assert word in first.reason, first.reason
    return first


def assert_back_on_after(run_dir: Path, ended_ns: int) -> None:
    """The mode returned to ON once the intruder was gone, and not before it was."""
    after = [m for m in modes(run_dir) if m.name == "ON" and stamp_of(m) >= ended_ns]
    assert after, [(m.name, m.reason, (stamp_of(m) - ended_ns) / TICK_NS) for m in modes(run_dir)]


def test_a_forged_command_reaches_no_dcs_topic(model_file, tmp_path):
    dcs, intruder, run_dir = attack(model_file, tmp_path, "forge-command")
    assert intruder["attacks"] >= 6, intruder
    forged = set(intruder["forged_values"])
    assert not forged & set(intruder["seen_on_dcs_out"]), "a forged value reached dcs/out"
    assert applied_moves(dcs, CATALOG.max_move_per_tick).max() <= 1.0 + 1e-9
    refusals = [s for s in bridge_errors(run_dir) if code_in(s) is ReasonCode.COMMAND_UNSIGNED]
    assert refusals, [s.message for s in bridge_errors(run_dir)]
    path = "controller/setpoint"
    assert_held_for(run_dir, ReasonCode.FOREIGN_PUBLISHER, intruder["began_at_stamp_ns"], path, intruder["node"])
    assert_back_on_after(run_dir, intruder["ended_at_stamp_ns"])


def test_a_second_writer_with_a_forged_echo_holds_within_two_scans(model_file, tmp_path):
    _, intruder, run_dir = attack(model_file, tmp_path, "forge-echo")
    assert intruder["attacks"] >= 1, intruder
    began = intruder["began_at_stamp_ns"]
    held = assert_held_for(run_dir, ReasonCode.FOREIGN_PUBLISHER, began, "dcs/out/", intruder["node"])
    named = [s for s in bridge_errors(run_dir) if intruder["node"] in s.message]
    assert named, "the bridge's diagnostics do not name the other participant"
    # while it is there, nothing is commanded
    decisions = [msg for _, msg in recorded(run_dir, topics.DECISION)]
    during = [d for d in decisions if stamp_of(held) < stamp_of(d) < intruder["ended_at_stamp_ns"]]
    assert during and not any(len(d.values) for d in during)
    assert_back_on_after(run_dir, intruder["ended_at_stamp_ns"])


def test_a_second_node_with_a_graph_nodes_name_holds(model_file, tmp_path):
    _, intruder, run_dir = attack(model_file, tmp_path, "impostor")
    assert intruder["impostor"] == "/setpoint"
    assert_held_for(run_dir, ReasonCode.DUPLICATE_NODE, intruder["began_at_stamp_ns"], "/setpoint")
    assert_back_on_after(run_dir, intruder["ended_at_stamp_ns"])


def test_a_replayed_signed_command_is_refused(model_file, tmp_path):
    dcs, intruder, run_dir = attack(model_file, tmp_path, "replay")
    assert intruder["attacks"] >= 1, intruder
    commanded = sum(1 for _, d in recorded(run_dir, topics.DECISION) if len(d.values))
    # each heartbeat the DCS saw is one command the bridge forwarded: the copies were not
    assert dcs["heartbeats"] <= commanded, (dcs["heartbeats"], commanded)
    replays = [s for s in bridge_errors(run_dir) if code_in(s) is ReasonCode.COMMAND_REPLAYED]
    assert replays, [s.message for s in bridge_errors(run_dir)]


def test_a_forged_plant_clock_is_refused_named_and_outlived(model_file, tmp_path):
    """A second writer of the plant clock, each edge ten days ahead of the DCS's: taken, it made
    every genuine frame ten days old, and the bridge's scans ignored every genuine edge after it.
    Now every node refuses those edges and names the writer, the controller holds while it
    writes, and commands again when it has gone; the recording is proven as it was."""
    dcs, intruder, run_dir = attack(model_file, tmp_path, "forge-clock")
    assert intruder["attacks"] >= 6, intruder
    began, ended = intruder["began_at_stamp_ns"], intruder["ended_at_stamp_ns"]
    assert_held_for(run_dir, ReasonCode.FOREIGN_PUBLISHER, began, "/clock")
    # named once discovery has its name ("a participant whose node name is not yet known" before)
    held = [m.reason for m in modes(run_dir) if m.reason_code == ReasonCode.FOREIGN_PUBLISHER]
    assert any(intruder["node"] in reason for reason in held), held
    assert applied_moves(dcs, CATALOG.max_move_per_tick).max() <= 1.0 + 1e-9
    statuses = [s for _, d in recorded(run_dir, topics.DIAGNOSTICS) for s in d.status]
    refused = [s for s in statuses if code_in(s) is ReasonCode.CLOCK_REFUSED]
    assert {s.name for s in refused} >= {"/predictor", "/setpoint"}, [s.message for s in refused]
    # (a word said after it left, with the count of the last refusals, names who is there then)
    assert any(intruder["node"] in s.message for s in refused), [s.message for s in refused]
    # no frame was taken for stale: no node's clock went ahead of the plant's
    decisions = [msg for _, msg in recorded(run_dir, topics.DECISION)]
    assert not [d.reason for d in decisions if " old (" in d.reason]
    assert_back_on_after(run_dir, ended)
    assert [d for d in decisions if len(d.values) and stamp_ns_of(d.source_stamp) > ended]
    report = audit_run(run_dir)
    assert report.verdict == "VERIFIED", report.failures


def test_a_forged_clock_that_takes_the_dcs_sides_name_and_confirms_itself_moves_no_clock(model_file, tmp_path):
    """A reviewer's attack on the first guard: two edges ten days ahead, 3 ms apart, from a node
    named ``dcs_sim`` like the DCS side (so no second name on /clock to hold for). The pair seemed
    to go on from itself and was taken: the bridge made no frame for the rest of the run. Now a
    jump is taken only after running on for seconds with no genuine edge among its edges: no
    clock moves, and the controller goes on commanding through the attack."""
    dcs, intruder, run_dir = attack(model_file, tmp_path, "forge-clock-pair", name="dcs_sim")
    assert intruder["attacks"] >= 6, intruder
    assert applied_moves(dcs, CATALOG.max_move_per_tick).max() <= 1.0 + 1e-9
    decisions = [msg for _, msg in recorded(run_dir, topics.DECISION)]
    assert not [d.reason for d in decisions if " old (" in d.reason or "ahead of this node" in d.reason]
    began, ended = intruder["began_at_stamp_ns"], intruder["ended_at_stamp_ns"]
    during = [d for d in decisions if began < stamp_ns_of(d.source_stamp) <= ended]
    assert during and 2 * sum(1 for d in during if len(d.values)) >= len(during)
    assert [d for d in decisions if len(d.values) and stamp_ns_of(d.source_stamp) > ended]
    assert audit_run(run_dir).verdict in ("VERIFIED", "VERIFIED_WITH_GAPS")


def test_a_clock_creeping_inside_the_tolerance_under_the_dcs_sides_name_is_refused_and_named(model_file, tmp_path):
    """A reviewer's attack on the third guard: for each frame one edge 1,290 s ahead of it, just
    inside the three scans a frame may be old, from a node named ``dcs_sim`` like the DCS side.
    Every edge was near the frames and taken; the bridge opened its scans at the forged times:
    nothing commanded while it went on, nothing said, the audit failed. An edge more than a scan
    and a half past the clock is not the plant's next scan: now each is refused and said, naming
    both writers, and the genuine clock drives the scans through the attack."""
    dcs, intruder, run_dir = attack(model_file, tmp_path, "creep-clock", name="dcs_sim")
    assert intruder["attacks"] >= 6, intruder
    assert applied_moves(dcs, CATALOG.max_move_per_tick).max() <= 1.0 + 1e-9
    decisions = [msg for _, msg in recorded(run_dir, topics.DECISION)]
    began, ended = intruder["began_at_stamp_ns"], intruder["ended_at_stamp_ns"]
    during = [d for d in decisions if began < stamp_ns_of(d.source_stamp) <= ended]
    assert during and 2 * sum(1 for d in during if len(d.values)) >= len(during), [d.reason for d in during]
    statuses = [s for _, d in recorded(run_dir, topics.DIAGNOSTICS) for s in d.status]
    refused = [s.message for s in statuses if code_in(s) is ReasonCode.CLOCK_REFUSED]
    assert any("/dcs_sim, /dcs_sim" in m for m in refused), refused  # two writers of one name
    assert audit_run(run_dir).verdict in ("VERIFIED", "VERIFIED_WITH_GAPS")


def twin_attack(
    model: Path, tmp_path: Path, mode: str, *extra: str, days: float = 0.14, speed: float = 1500.0
) -> tuple[dict[str, Any], Path]:
    """The graph on the twin in this process, the intruder in another from the start (12 scans,
    then 8 attacked, then the run's last 8 of 28 at 0.14 days); returns the intruder's report and the recording. Paced (a scan every
    ``432 / speed`` s wall), not lockstep: a lockstep twin can run its scans before a busy
    machine's discovery has matched the intruder at all."""
    report, run_dir, ready = tmp_path / "intruder.json", tmp_path / "run", tmp_path / "ready"
    attacker = [sys.executable, str(HERE / "intruder.py"), mode, str(report), *extra]
    intruder = subprocess.Popen([*attacker, "--after", "12", "--scans", "8", "--linger-s", "1", "--ready", str(ready)])
    deadline = time.monotonic() + 60
    while not ready.exists() and intruder.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    options = RunOptions(source="sim", models=model, days=days, seed=3, record=run_dir, mode="ON", speed=speed)
    try:
        run_in_process(options)
    finally:
        assert intruder.wait(timeout=60) == 0
    return json.loads(report.read_text()), run_dir


@pytest.mark.parametrize("mode, topic", [("forge-decision", topics.DECISION), ("forge-recorded", topics.RECORDED)])
def test_a_second_writer_of_decisions_or_of_the_recorders_word_holds_and_is_named(model_file, tmp_path, mode, topic):
    """Forged decisions would pace a lockstep source; a forged "recording" would hide a recorder
    that cannot write. Neither is the graph's: the setpoint node holds while it is there, naming
    the topic and the writer, and commands again when it has gone."""
    # a scan every 0.54 s wall: the hold is due within two scans of the writer's appearing
    state, run_dir = twin_attack(model_file, tmp_path, mode, speed=800.0)
    assert state["attacks"] >= 4, state
    full = "/" + topic
    assert_held_for(run_dir, ReasonCode.FOREIGN_PUBLISHER, state["began_at_stamp_ns"], full, state["node"])
    assert_back_on_after(run_dir, state["ended_at_stamp_ns"])


def test_an_impostor_named_optimizer_forging_solutions_commands_nothing(model_file, tmp_path):
    """Without a bridge (the twin) a second writer named ``optimizer`` is taken for a restart whose
    predecessor is still listed, and not held for; its solutions, first for each scan and inside
    every bound, move and sum, are still not the controller's: none decides anything."""
    state, run_dir = twin_attack(model_file, tmp_path, "forge-solution", "--name", "optimizer")
    assert state["attacks"] >= 6, state
    forged = set(state["forged_values"])
    feeder = CATALOG.controllables.index("coal_feed_01_tph")
    commanded = [d for _, d in recorded(run_dir, topics.DECISION) if len(d.values)]
    assert commanded and not {float(d.values[feeder]) for d in commanded} & forged
    statuses = [s for _, d in recorded(run_dir, topics.DIAGNOSTICS) for s in d.status]
    words = [s for s in statuses if s.name == "/setpoint" and code_in(s) is ReasonCode.LINK_FORGED]
    refused = sum(int(value_of(s, "refused")) for s in words)
    assert refused >= state["attacks"] - 1, [s.message for s in words]
    # the audit names each as a forgery the controller refused, and proves the run without them
    report = audit_run(run_dir)
    assert report.verdict == "VERIFIED", report.failures
    assert len(report.forgeries) == refused and all("refused by the controller" in f for f in report.forgeries)


def test_a_flood_of_forged_solutions_is_tallied_kept_off_the_disk_and_outlived(model_file, tmp_path):
    """60 forged solutions a scan, and one of 2 MiB: refused as before, but said in a few words with
    their count (a word each flooded /diagnostics, whose queue then dropped refusals the recorder
    had kept the forgeries of, and the audit failed); the huge ones never reach the disk; the
    controller commands again after, and the audit proves the run."""
    state, run_dir = twin_attack(model_file, tmp_path, "flood-solution", "--name", "optimizer", speed=1000.0)
    assert state["attacks"] >= 6 and state["oversize"] >= 6, state
    feeder = CATALOG.controllables.index("coal_feed_01_tph")
    commanded = [d for _, d in recorded(run_dir, topics.DECISION) if len(d.values)]
    assert not {float(d.values[feeder]) for d in commanded} & set(state["forged_values"])
    assert [d for d in commanded if stamp_ns_of(d.source_stamp) > state["ended_at_stamp_ns"]]
    statuses = [s for _, d in recorded(run_dir, topics.DIAGNOSTICS) for s in d.status]
    words = [s for s in statuses if s.name == "/setpoint" and code_in(s) is ReasonCode.LINK_FORGED]
    refused = sum(int(value_of(s, "refused")) for s in words)
    assert refused >= 10 * len(words), (refused, [s.message for s in words])
    largest = max(
        len(m.data)
        for path in recording_files(run_dir)
        for m in scan_mcap(path).messages
        if topics.relative(m.topic) != topics.RUN_INFO
    )
    assert largest <= MAX_MESSAGE_BYTES
    left_out = [s for s in statuses if s.name == "/recorder" and value_of(s, "not_recorded")]
    assert left_out and "/optimizer" in left_out[0].message, [s.message for s in left_out]
    report = audit_run(run_dir)
    assert report.verdict == "VERIFIED", report.failures
    assert len(report.forgeries) >= refused // 2


def _controller(model: Path, *extra: str) -> subprocess.Popen[str]:
    command = [sys.executable, "-m", "boiler_ctrl.commands.cli", "run", "--source", "dcs", "--sim-time"]
    return subprocess.Popen(
        [*command, "--mode", "ON", "--models", str(model), *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def decisions_in(run_dir: Path) -> int:
    return len(recorded(run_dir, topics.DECISION)) if run_dir.is_dir() else 0


def test_a_second_controller_on_an_occupied_namespace_refuses_to_start(model_file, tmp_path):
    dcs = subprocess.Popen([*DCS_SIM, "--ticks", "400", "--report", str(tmp_path / "dcs.json"), *TRICKLE])
    first = _controller(model_file, "--record", str(tmp_path / "first"), "--wall-limit-s", "120")
    second = None
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and decisions_in(tmp_path / "first") < 5:
            time.sleep(0.5)
        assert decisions_in(tmp_path / "first") >= 5, "the first controller never ran"
        second = _controller(model_file, "--wall-limit-s", "40")
        _, err = second.communicate(timeout=90)
        assert second.returncode == 2, (second.returncode, err[-2000:])
        assert "/setpoint" in err and "/dcs_bridge" in err, err[-2000:]
        assert "Traceback" not in err
    finally:
        for proc in (second, first):
            if proc is not None and proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        first.communicate(timeout=60)
        dcs.kill()
        dcs.wait()
    held = [m for m in modes(tmp_path / "first") if m.name == "HOLD"]
    assert not held, [m.reason for m in held]  # the refused one never disturbed the first


def test_a_namespace_typo_says_no_frames_at_once(model_file, tmp_path, write_yaml, capfd):
    """The controller on unit2, the DCS on unit_2: a WARN naming the namespace and the topics the
    graph listens on, and /controller/mode HOLD with that reason, long before two 432 s ticks."""
    tags = write_yaml(
        {
            "in": {name: f"/unit_2/dcs/in/{name}" for name in CATALOG.names},
            "out": {name: f"/unit_2/dcs/out/{name}" for name in CATALOG.controllables},
            "heartbeat": "/unit_2/dcs/out/heartbeat",
            "answers": "/unit_2/dcs/out/answers_scan_s",
        },
        "unit_2.yaml",
    )
    dcs = subprocess.Popen(
        [*DCS_SIM, "--ticks", "60", "--report", str(tmp_path / "dcs.json"), "--tag-map", str(tags), *TRICKLE]
    )
    started = time.monotonic()
    try:
        report = run_in_process(
            RunOptions(
                source="dcs",
                models=model_file,
                record=tmp_path / "run",
                mode="ON",
                use_sim_time=True,
                namespace="unit2",
                wall_limit_s=25.0,
            )
        )
    finally:
        dcs.kill()
        dcs.wait()
    assert report.ticks == 0
    err = capfd.readouterr().err
    warned = [line for line in err.splitlines() if "WARN" in line and "/unit2" in line and "dcs/in/" in line]
    assert warned, err[-3000:]
    held = [m for m in modes(tmp_path / "run") if m.name == "HOLD" and m.reason_code == ReasonCode.NO_FRAMES]
    assert held and "/unit2" in held[0].reason, [(m.name, m.reason) for m in modes(tmp_path / "run")]
    # every age the diagnostics give is measured from the start, never from time 0
    elapsed_s = time.monotonic() - started
    for _, d in recorded(tmp_path / "run", topics.DIAGNOSTICS):
        for status in d.status:
            ages = [float(kv.value) for kv in status.values if kv.key.endswith("_s") and kv.key.startswith("silent")]
            assert all(age <= elapsed_s for age in ages), (status.message, ages)
            assert "1767" not in status.message, status.message


def test_the_dcs_takes_each_command_atomically_and_verifies_its_signature(model_file, tmp_path):
    from boiler_ctrl.commands.cli import main as cli

    keys = tmp_path / "keys"
    assert cli(["keygen", "--commands", "--out", str(keys)]) == 0
    report = tmp_path / "dcs.json"
    checked = ("--atomic", "--command-key", str(keys / "command_key.pub.pem"))
    dcs = subprocess.Popen(
        [*DCS_SIM, "--ticks", "40", "--report", str(report), "--wait-for-controller", *checked, *TRICKLE]
    )
    try:
        run_in_process(
            RunOptions(
                source="dcs",
                models=model_file,
                record=tmp_path / "run",
                mode="ON",
                use_sim_time=True,
                ticks=38,
                wall_limit_s=120.0,
                command_key=keys / "command_key.pem",
            )
        )
    finally:
        assert dcs.wait(timeout=120) == 0
    side = json.loads(report.read_text())
    taken = [s for s in side["scans"] if s.get("command_answers_scan")]
    assert len(taken) >= 25, len(taken)
    assert side["atomic"]["verified"] >= len(taken) and side["atomic"]["refused"] == 0, side["atomic"]
    assert applied_moves(side, CATALOG.max_move_per_tick).max() <= 1.0 + 1e-9
    assert np.isfinite(applied_moves(side, CATALOG.max_move_per_tick)).all()
