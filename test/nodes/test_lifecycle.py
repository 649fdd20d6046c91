"""The lifecycle nodes (setpoint, recorder) are driven from outside: a lifecycle manager or launch
file owns their transitions through ``change_state``; with ``autostart`` the console script's main
does it (what ``run --processes`` uses). Started as console scripts under a namespace."""

from __future__ import annotations

import pytest
from boiler_ctrl_msgs.msg import ModeState
from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState

from boiler_ctrl.core import topics
from boiler_ctrl.core.reasons import ReasonCode
from boiler_ctrl.io.recording import recording_files
from boiler_ctrl.nodes.common import STATE_QOS
from test.nodes.ros_processes import Caller, NodeProcess, node_script

NAMESPACE = "/unit3"


def _state(caller: Caller, node: str, proc: NodeProcess) -> int:
    return int(caller.call(GetState, f"{NAMESPACE}/{node}/get_state", GetState.Request(), proc).current_state.id)


def _transition(caller: Caller, node: str, transition: int, proc: NodeProcess) -> bool:
    request = ChangeState.Request(transition=Transition(id=transition))
    return bool(caller.call(ChangeState, f"{NAMESPACE}/{node}/change_state", request, proc).success)


def test_a_lifecycle_manager_owns_the_setpoint_and_recorder_transitions(model_file, tmp_path):
    record = tmp_path / "rec"
    ros = ["-r", f"__ns:={NAMESPACE}", "-p", f"model:={model_file}"]
    procs = {
        "setpoint": node_script("setpoint", *ros, "-p", "mode:=ADVISORY", log=tmp_path / "setpoint.log"),
        "recorder": node_script("recorder", *ros, "-p", f"record_dir:={record}", log=tmp_path / "recorder.log"),
    }
    caller = Caller("lifecycle_manager")
    modes: list[ModeState] = []
    caller.node.create_subscription(ModeState, f"{NAMESPACE}/{topics.MODE}", modes.append, STATE_QOS)
    try:
        for node, proc in procs.items():  # autostart false: each waits for its manager
            assert _state(caller, node, proc) == State.PRIMARY_STATE_UNCONFIGURED
        assert not recording_files(record)
        for node, proc in procs.items():
            assert _transition(caller, node, Transition.TRANSITION_CONFIGURE, proc), proc.output()[-2000:]
            assert _state(caller, node, proc) == State.PRIMARY_STATE_INACTIVE
        assert recording_files(record)  # the recorder opened its recording on configure
        assert modes == []  # nothing announced before activation
        for node, proc in procs.items():
            assert _transition(caller, node, Transition.TRANSITION_ACTIVATE, proc)
            assert _state(caller, node, proc) == State.PRIMARY_STATE_ACTIVE
        caller.spin_until(lambda: modes, "the setpoint node's mode at activation")
        assert modes[-1].name == "ADVISORY" and modes[-1].reason_code == ReasonCode.ACTIVATED
        for transition in (Transition.TRANSITION_DEACTIVATE, Transition.TRANSITION_CLEANUP):
            assert _transition(caller, "recorder", transition, procs["recorder"])
        assert (record / "metadata.yaml").is_file()  # cleanup closed the recording
    finally:
        caller.close()
        codes = {node: proc.stop() for node, proc in procs.items()}
    assert codes == {"setpoint": 0, "recorder": 0}, {n: p.output()[-1000:] for n, p in procs.items()}


def test_autostart_makes_the_console_script_configure_and_activate_the_node(model_file, tmp_path):
    proc = node_script(
        "setpoint",
        "-r",
        f"__ns:={NAMESPACE}",
        "-p",
        f"model:={model_file}",
        "-p",
        "autostart:=true",
        log=tmp_path / "log",
    )
    caller = Caller()
    try:
        caller.spin_until(lambda: _state(caller, "setpoint", proc) == State.PRIMARY_STATE_ACTIVE, "setpoint active")
    finally:
        caller.close()
        assert proc.stop() == 0, proc.output()[-2000:]


@pytest.mark.parametrize("node", ["setpoint", "recorder"])
def test_autostart_on_a_configuration_that_fails_refuses_to_start(tmp_path, node):
    extra = ["-p", f"record_dir:={tmp_path / 'rec'}"] if node == "recorder" else []
    proc = node_script(
        node, "-p", f"model:={tmp_path / 'no_model.json'}", *extra, "-p", "autostart:=true", log=tmp_path / "log"
    )
    assert proc.proc.wait(timeout=60) == 2  # refused: a launcher must not restart it
    assert "configure failed" in proc.output() and "no_model.json" in proc.output()
