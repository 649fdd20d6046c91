"""The graph on loopback: closed loop on the twin, modes, bag replay, the DCS bridge, Ctrl-C."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from boiler_ctrl.commands.demo import commands_outside_limits
from boiler_ctrl.core import topics
from boiler_ctrl.core.setup import load_setup
from boiler_ctrl.io.mcap_scan import scan_mcap
from boiler_ctrl.io.run_reader import read_run
from boiler_ctrl.nodes.launcher import RunOptions, run_in_process

EVERY_TOPIC = {
    topics.PLANT_FRAME,
    topics.PREDICTION,
    topics.SOLUTION,
    topics.DECISION,
    topics.SETPOINT,
    topics.RUN_INFO,
    topics.MODE,
    topics.DIAGNOSTICS,
}


def test_closed_loop_commands_every_tick_inside_limits(catalog, model_file, tmp_path):
    report = run_in_process(
        RunOptions(source="sim", models=model_file, days=0.5, seed=3, record=tmp_path / "run", mode="ON")
    )
    assert report.ticks == 100 and report.timeouts == 0
    record = read_run(tmp_path / "run", catalog)
    assert set(record.counts) == EVERY_TOPIC
    assert len(record.frames) == len(record.decisions) == 100
    n_commands, outside = commands_outside_limits(load_setup(model_file), record)
    assert n_commands >= 100 - 4  # the first ticks fill the lag window
    assert outside == 0
    for stamp, decision in record.decisions.items():
        assert decision.reason  # every tick says why
        if stamp in record.commands:
            assert decision.mode == 2 and len(decision.values) == len(catalog.controllables)


@pytest.mark.parametrize("mode", ["OFF", "ADVISORY"])
def test_off_and_advisory_publish_no_commands(catalog, model_file, tmp_path, mode):
    run_in_process(RunOptions(source="sim", models=model_file, days=0.1, seed=3, record=tmp_path / "run", mode=mode))
    record = read_run(tmp_path / "run", catalog)
    assert topics.SETPOINT not in record.counts
    assert len(record.decisions) == 20
    assert all(len(d.values) == 0 for d in record.decisions.values())
    expected = "mode OFF" if mode == "OFF" else "advisory"
    assert sum(expected in d.reason for d in record.decisions.values()) >= 15


def test_bag_replay_records_every_topic(catalog, model_file, tmp_path):
    from boiler_ctrl.io.bag import write_history_bag
    from boiler_ctrl.twin.simulate import simulate_history

    bag = write_history_bag(tmp_path / "history", simulate_history(catalog, 0.3, seed=8))
    report = run_in_process(RunOptions(source="bag", bag=bag, models=model_file, record=tmp_path / "run", mode="ON"))
    assert report.ticks == 60
    record = read_run(tmp_path / "run", catalog)
    assert set(record.counts) == EVERY_TOPIC
    assert len(record.frames) == 60


def test_ctrl_c_leaves_a_complete_recording(catalog, model_file, tmp_path):
    run_dir = tmp_path / "run"
    command = [
        sys.executable,
        "-m",
        "boiler_ctrl.commands.cli",
        "run",
        "--source",
        "sim",
        "--models",
        str(model_file),
        "--days",
        "30",
        "--speed",
        "2000",
        "--record",
        str(run_dir),
    ]
    proc = subprocess.Popen(command, env=os.environ.copy())
    deadline = time.monotonic() + 90
    mcap = run_dir / "run.mcap"

    def decided() -> int:  # read from the file being written, as a crash would leave it
        messages = scan_mcap(mcap).messages if mcap.exists() else []
        return sum(1 for m in messages if topics.relative(m.topic) == topics.DECISION)

    while time.monotonic() < deadline and decided() < 8:
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=30) == 0
    assert (run_dir / "metadata.yaml").is_file()
    record = read_run(run_dir, catalog)
    assert len(record.frames) > 5
    assert np.all(np.isfinite(np.array(list(record.frames.values()))))
    assert set(record.frames) == set(record.decisions)  # the frame in flight at Ctrl-C was decided


def test_nothing_at_run_time_imports_scikit_learn(model_file, tmp_path):
    script = (
        "import sys\n"
        "sys.modules['sklearn'] = None\n"
        "from pathlib import Path\n"
        "from boiler_ctrl.nodes.launcher import RunOptions, run_in_process\n"
        f"report = run_in_process(RunOptions(source='sim', models=Path({str(model_file)!r}), days=0.05, record=Path({str(tmp_path / 'run')!r})))\n"
        "assert report.ticks == 10, report\n"
        "assert not [m for m, v in sys.modules.items() if m.startswith('sklearn') and v is not None]\n"
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=False, timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]


def test_parameters_cannot_be_changed_at_run_time(model_file):
    import rclpy
    from rclpy.parameter import Parameter

    from boiler_ctrl.nodes.optimizer import OptimizerNode

    rclpy.init()
    try:
        node = OptimizerNode(parameter_overrides=[Parameter("model", value=str(model_file))])
        result = node.set_parameters([Parameter("model", value="/tmp/other.json")])[0]
        assert not result.successful and "read-only" in result.reason
        node.destroy_node()
    finally:
        rclpy.try_shutdown()


def test_a_bad_model_file_stops_the_node_with_a_clear_message(tmp_path):
    bad = tmp_path / "model.json"
    bad.write_text("{not json")
    result = subprocess.run(
        [sys.executable, "-m", "boiler_ctrl.nodes.predictor", "--ros-args", "-p", f"model:={bad}"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert result.returncode == 2
    assert "model.json: not valid JSON" in result.stderr


def test_node_parameters_come_from_the_params_file_with_options_on_top(tmp_path):
    from boiler_ctrl.nodes.launcher import node_parameters

    params = tmp_path / "graph.params.yaml"
    params.write_text(
        "plant_sim:\n  ros__parameters:\n    decision_timeout_s: 3.5\nsetpoint:\n  ros__parameters:\n    mode: 'OFF'\n"
    )
    nodes = node_parameters(RunOptions(source="sim", models=Path("m.json"), mode="ADVISORY", params_file=params))
    assert nodes["plant_sim"]["decision_timeout_s"] == 3.5
    assert nodes["setpoint"]["mode"] == "ADVISORY"  # the command line wins


def test_the_mode_service_switches_advisory_to_on_and_refuses_hold(model_file, tmp_path):
    import rclpy
    from boiler_ctrl_msgs.msg import SetpointCommand
    from boiler_ctrl_msgs.srv import SetMode
    from rclpy.experimental import EventsExecutor
    from rclpy.node import Node

    from boiler_ctrl.nodes.launcher import Graph, build_graph, shutdown_graph

    rclpy.init()
    graph = Graph()
    try:
        build_graph(RunOptions(source="sim", models=model_file, days=0.3, seed=2, mode="ADVISORY").prepare(), graph)
        source, nodes = graph.source, list(graph.nodes)
        assert source is not None
        operator = Node("operator")
        commands: list = []
        operator.create_subscription(SetpointCommand, topics.SETPOINT, commands.append, 10)
        client = operator.create_client(SetMode, "/" + topics.SET_MODE)
        executor = EventsExecutor()
        for node in [*nodes, operator]:
            executor.add_node(node)

        def call(mode: int):  # type: ignore[no-untyped-def]
            future = client.call_async(SetMode.Request(mode=mode, requested_by="test"))
            deadline = time.monotonic() + 10
            while not future.done() and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.05)
            return future.result()

        deadline = time.monotonic() + 20
        while source.sequence < 20 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert commands == []  # advisory: nothing commanded
        refused = call(SetpointCommand.MODE_HOLD)
        assert not refused.accepted and "cannot be requested" in refused.message
        accepted = call(SetpointCommand.MODE_ON)
        assert accepted.accepted and accepted.mode == SetpointCommand.MODE_ON
        while not source.finished and time.monotonic() < deadline + 20:
            executor.spin_once(timeout_sec=0.05)
        assert len(commands) >= 10
        assert all(c.mode == SetpointCommand.MODE_ON for c in commands)
        operator.destroy_node()
    finally:
        shutdown_graph(graph)
        rclpy.try_shutdown()


def test_a_run_stopped_after_n_ticks_stops_there_with_every_frame_decided(catalog, model_file, tmp_path):
    """``--ticks N`` ends the run at N: no more frames go into the graph once it stops, and the
    frames already in flight are decided and recorded before the recording closes."""
    from boiler_ctrl.audit import audit_run

    report = run_in_process(
        RunOptions(source="sim", models=model_file, days=1.0, seed=3, record=tmp_path / "run", mode="ON", ticks=10)
    )
    assert 10 <= report.ticks <= 11, f"{report.ticks} ticks served for --ticks 10"
    record = read_run(tmp_path / "run", catalog)
    assert set(record.frames) == set(record.decisions)
    audit = audit_run(tmp_path / "run")
    assert audit.verdict == "VERIFIED", audit.failures[:5]
    # what came before the first /clock is logged at the plant's first time, not at 0 (1970)
    info = yaml.safe_load((tmp_path / "run" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["starting_time"]["nanoseconds_since_epoch"] == min(record.frames)
