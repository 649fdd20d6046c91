"""``launch/boiler_ctrl.launch.py`` against stand-ins for launch and launch_ros (neither has a PyPI
wheel): the nodes and parameters it produces are the ones the parameter table knows, its
docstring names real parameters, it refuses a start without a model, and what it describes,
started the way launch_ros starts it, runs under a namespace: the params file's values read back
with GetParameters, the lifecycle nodes driven by its events, decisions made and recorded."""

from __future__ import annotations

import re
import sys
from importlib.metadata import distribution
from pathlib import Path
from typing import Any

import pytest
import yaml
from boiler_ctrl_msgs.msg import RecorderState, SetpointCommand
from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rcl_interfaces.srv import GetParameters
from rclpy.parameter import parameter_value_to_python

from boiler_ctrl.audit import EXIT_VERIFIED, audit_run
from boiler_ctrl.core import topics
from boiler_ctrl.core.catalog import load_catalog
from boiler_ctrl.core.errors import BoilerCtrlError, ConfigError
from boiler_ctrl.core.history import NS_PER_S
from boiler_ctrl.core.paths import config_dir
from boiler_ctrl.nodes.common import TICK_QOS
from boiler_ctrl.nodes.convert import stamp_ns
from boiler_ctrl.nodes.options import CONTROLLER_NODES, load_params_file, node_fqn, parameters_from_file
from boiler_ctrl.nodes.parameters import NODE_PARAMETERS, check_parameters, parameter_table
from boiler_ctrl.twin.plant import TwinParams
from boiler_ctrl.twin.simulate import ticks_for_days
from test.nodes import launch_standins as ls
from test.nodes.ros_processes import Caller, NodeProcess

ROOT = Path(__file__).resolve().parents[2]
LAUNCH_FILE = ROOT / "launch" / "boiler_ctrl.launch.py"
SHARE = {"boiler_ctrl": ROOT}  # the installed share/boiler_ctrl holds config/ as the checkout does
CONSOLE_SCRIPTS = {e.name for e in distribution("boiler_ctrl").entry_points if e.group == "console_scripts"}
LIFECYCLE = {"setpoint", "recorder"}


@pytest.fixture
def launch_file(monkeypatch):  # type: ignore[no-untyped-def]
    return ls.load_launch_file(LAUNCH_FILE, monkeypatch)


def _parameters(node: ls.Node, context: ls.LaunchContext) -> tuple[list[str], dict[str, Any]]:
    """A node's params files and its dict of parameters (the launch file gives both, in order)."""
    files = [ls.perform(p, context) for p in node.kwargs["parameters"] if not isinstance(p, dict)]
    given = {k: v for p in node.kwargs["parameters"] if isinstance(p, dict) for k, v in p.items()}
    return files, given


def test_the_launch_file_starts_nodes_and_parameters_the_parameter_table_knows(launch_file, model_file, tmp_path):
    launched = ls.describe(
        launch_file,
        {"namespace": "unit3", "model": str(model_file), "source": "plant_sim", "record_dir": str(tmp_path / "rec")},
        SHARE,
    )
    nodes = launched.nodes
    assert set(nodes) == {*CONTROLLER_NODES, "recorder", "plant_sim"}
    for name, node in nodes.items():
        assert ls.perform(node.kwargs["executable"], launched.context) == name and name in CONSOLE_SCRIPTS
        assert ls.perform(node.kwargs["namespace"], launched.context) == "/unit3"
        assert isinstance(node, ls.LifecycleNode) == (name in LIFECYCLE), name
        assert node.kwargs["remappings"] == [("/clock", "/unit3/clock")]
        files, given = _parameters(node, launched.context)
        assert files == [str(config_dir() / "graph.params.yaml")]
        check_parameters(name, given, "the launch file")  # every name and value is in the table
        from_file = parameters_from_file(load_params_file(Path(files[0])), "/unit3", name)
        assert from_file, f"graph.params.yaml gives /unit3/{name} nothing"  # its keys reach the namespace
        if name != "plant_sim":
            assert given["model"] == str(model_file)
    assert {k: v for k, v in _parameters(nodes["plant_sim"], launched.context)[1].items() if "wait" in k} == {
        "wait_for_subscribers": 4,
        "wait_for_recorder": True,
    }
    for name in LIFECYCLE:  # the launch file drives the transitions, not the node itself
        assert _parameters(nodes[name], launched.context)[1]["autostart"] is False


def test_the_launch_file_drives_the_recorder_first_and_the_setpoint_node_once_it_records(
    launch_file, model_file, tmp_path
):
    launched = ls.describe(launch_file, {"model": str(model_file), "record_dir": str(tmp_path / "rec")}, SHARE)
    done: list[tuple[str, int]] = []
    states = {"configure": ("configuring", "inactive"), "activate": ("activating", "active")}

    def change_state(node: ls.Node, transition: int) -> tuple[str, str]:
        done.append((ls.perform(node.kwargs["name"], launched.context), transition))
        return states["configure" if transition == Transition.TRANSITION_CONFIGURE else "activate"]

    ls.lifecycle_driver(launched, change_state)
    configure, activate = Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE
    assert done == [("recorder", configure), ("recorder", activate), ("setpoint", configure), ("setpoint", activate)]
    without = ls.describe(launch_file, {"model": str(model_file), "autostart": "false"}, SHARE)
    assert "recorder" not in without.nodes  # no record_dir: nothing is recorded
    assert not without.of(ls.EmitEvent) and not without.of(ls.RegisterEventHandler)  # a manager's job


def test_the_docstring_names_the_real_arguments_and_parameters(launch_file):
    doc = launch_file.__doc__
    declared = {
        e.name for e in launch_file.generate_launch_description().entities if isinstance(e, ls.DeclareLaunchArgument)
    }
    assert set(re.findall(r"^- ``(\w+)``:", doc, re.MULTILINE)) == declared
    assert set(re.findall(r"(\w+):=", doc)) <= declared
    every_parameter = {p.name for name in NODE_PARAMETERS for p in parameter_table(name)}
    named = re.findall(r"``(\w+)`` parameter", doc) + re.findall(r"its ``(\w+)``", doc)
    assert named and set(named) <= every_parameter, named


def test_the_launch_file_refuses_a_start_without_a_model_naming_the_node(launch_file, model_file, tmp_path):
    with pytest.raises(ConfigError, match=r"no model for /unit3/\w+: give model:="):
        ls.describe(launch_file, {"namespace": "unit3"}, SHARE)  # the shipped params file names none
    params = tmp_path / "unit3.params.yaml"
    document = yaml.safe_load((config_dir() / "graph.params.yaml").read_text())
    params.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"model": str(model_file)}}, **document}))
    launched = ls.describe(launch_file, {"namespace": "unit3", "params_file": str(params)}, SHARE)
    assert "model" not in _parameters(launched.nodes["predictor"], launched.context)[1]  # the file gives it
    with pytest.raises(ConfigError, match="sensor_replay needs 'bag' or 'csv'"):
        ls.describe(launch_file, {"params_file": str(params), "source": "sensor_replay"}, SHARE)
    with pytest.raises(BoilerCtrlError, match="no such model file"):
        ls.describe(launch_file, {"model": str(tmp_path / "none.json")}, SHARE)


def _read_back(caller: Caller, fqn: str, names: list[str], proc: NodeProcess) -> dict[str, Any]:
    response = caller.call(
        GetParameters, f"{fqn}/get_parameters", GetParameters.Request(names=names), proc, resend_after_s=5.0
    )
    return {n: parameter_value_to_python(v) for n, v in zip(names, response.values, strict=True)}


def test_what_the_launch_file_describes_runs_under_a_namespace(launch_file, model_file, tmp_path):
    """Started as launch_ros starts it: the processes, the params file under /unit3, the lifecycle
    events; the twin runs closed loop in ADVISORY, every decision is recorded, the audit verifies."""
    params = tmp_path / "unit3.params.yaml"
    document = yaml.safe_load((config_dir() / "graph.params.yaml").read_text())
    document["/**/plant_sim"]["ros__parameters"].update(days=0.1, seed=4)
    params.write_text(yaml.safe_dump({**document, "/unit3/predictor": {"ros__parameters": {"state_every_ticks": 7}}}))
    record, ticks = tmp_path / "rec", ticks_for_days(load_catalog(), 0.1)
    arguments = {"namespace": "unit3", "params_file": str(params), "model": str(model_file), "source": "plant_sim"}
    launched = ls.describe(launch_file, {**arguments, "record_dir": str(record)}, SHARE)
    bin_dir = Path(sys.executable).parent  # where pip put the console scripts (colcon: lib/boiler_ctrl)
    procs = {
        name: NodeProcess(ls.command_line(node, launched.context, bin_dir, tmp_path), tmp_path / f"{name}.log")
        for name, node in launched.nodes.items()
    }
    caller = Caller("launch_standin")
    decisions: list[SetpointCommand] = []
    caller.node.create_subscription(SetpointCommand, f"/unit3/{topics.DECISION}", decisions.append, TICK_QOS)
    # the twin's last frame (start_day 0), known beforehand: the twin's one diagnostics message that
    # said so was lost once to a subscription matched late on a busy machine, and the test waited on
    last_frame_ns = TwinParams().start_ns + (ticks - 1) * round(load_catalog().tick_s * NS_PER_S)
    recorded_ns = [-1]  # the newest decided frame on disk

    def on_recorded(msg: RecorderState) -> None:
        recorded_ns[0] = max(recorded_ns[0], stamp_ns(msg.decided_stamp))

    caller.node.create_subscription(RecorderState, f"/unit3/{topics.RECORDED}", on_recorded, TICK_QOS)
    names = {action: name for name, action in launched.nodes.items()}

    def change_state(node: ls.Node, transition: int) -> tuple[str, str]:
        name = names[node]
        request = ChangeState.Request(transition=Transition(id=transition))
        response = caller.call(ChangeState, f"/unit3/{name}/change_state", request, procs[name])
        assert response.success, procs[name].output()[-2000:]
        return (
            ("configuring", "inactive") if transition == Transition.TRANSITION_CONFIGURE else ("activating", "active")
        )

    try:
        ls.lifecycle_driver(launched, change_state)
        for name in LIFECYCLE:
            state = caller.call(GetState, f"/unit3/{name}/get_state", GetState.Request(), procs[name])
            assert state.current_state.id == State.PRIMARY_STATE_ACTIVE
        got = _read_back(caller, "/unit3/predictor", ["state_every_ticks", "model", "use_sim_time"], procs["predictor"])
        assert got == {"state_every_ticks": 7, "model": str(model_file), "use_sim_time": True}
        got = _read_back(caller, node_fqn("unit3", "setpoint"), ["mode", "autostart"], procs["setpoint"])
        assert got == {"mode": "ADVISORY", "autostart": False}
        caller.spin_until(lambda: recorded_ns[0] >= last_frame_ns, "the last frame decided and recorded")
        assert decisions, "no decision reached a subscriber of /unit3/controller/decision"
        assert all(d.mode == SetpointCommand.MODE_ADVISORY and not d.values for d in decisions)
    finally:
        caller.close()
        procs["plant_sim"].stop()  # the frames' side first, then the controller and the recorder
        codes = {name: proc.stop() for name, proc in procs.items()}
    assert all(code == 0 for code in codes.values()), {n: p.output()[-1500:] for n, p in procs.items()}
    report = audit_run(record)
    assert report.exit_code == EXIT_VERIFIED, report.failures[:5]
    assert report.ticks == ticks
