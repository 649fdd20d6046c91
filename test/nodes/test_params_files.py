"""One ros2 params file for every start path: its node keys resolve as rclpy resolves them.

rclpy matches a params file's node keys against a node's fully qualified name (``/unit3/predictor``),
with ``*`` for one name and ``**`` for any number, every matching key applied in the file's order.
``boiler-ctrl run --params`` resolves the same way (``nodes.options.resolve_parameters``); here
that is checked against rclpy itself, and the same file is started both ways under a namespace
and read back from the running nodes with the GetParameters service.
"""

from __future__ import annotations

import itertools
import sys
from pathlib import Path
from typing import Any

import pytest
import rclpy
import yaml
from rcl_interfaces.msg import ParameterDescriptor
from rcl_interfaces.srv import GetParameters
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import parameter_value_to_python

from boiler_ctrl.core.errors import ConfigError
from boiler_ctrl.core.paths import config_dir
from boiler_ctrl.nodes.options import RunOptions, load_params_file, node_fqn, node_parameters, resolve_parameters
from test.nodes.ros_processes import Caller, NodeProcess, node_script

FQNS = (("predictor", ""), ("predictor", "/unit3"), ("predictor", "/plant/unit3"), ("setpoint", "/unit3"))
KEYS = (
    "/**",
    "**",
    "/*",
    "*",
    "predictor",
    "/predictor",
    "unit3/predictor",
    "/unit3/predictor",
    "/*/predictor",
    "/**/predictor",
    "/unit3/*",
    "/unit3/**",
    "/plant/*/predictor",
    "/**/unit3/predictor",
    "/unit3/**/predictor",
    "/unit3/*/predictor",
    "/**/*",
)
SENTINEL = -1


def _write(tmp_path: Path, document: dict[str, Any], name: str = "params.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(document, sort_keys=False))
    return path


def _applied_by_rclpy(params_file: Path, names: list[str]) -> dict[str, dict[str, Any]]:
    """What rclpy gives each node of FQNS from ``--ros-args --params-file``: each parameter the
    file names, declared with a sentinel default."""
    context = Context()
    rclpy.init(args=["--ros-args", "--params-file", str(params_file)], context=context)
    try:
        applied = {}
        for name, namespace in FQNS:
            node = Node(name, namespace=namespace, context=context)
            any_type = ParameterDescriptor(dynamic_typing=True)
            values = {p: node.declare_parameter(p, SENTINEL, any_type).value for p in names}
            applied[node.get_fully_qualified_name()] = {p: v for p, v in values.items() if v != SENTINEL}
            node.destroy_node()
        return applied
    finally:
        rclpy.shutdown(context=context)


@pytest.mark.parametrize("key", KEYS)
def test_each_form_of_node_key_applies_where_rclpy_applies_it(tmp_path, key):
    path = _write(tmp_path, {key: {"ros__parameters": {"state_every_ticks": 7}}})
    entries = load_params_file(path)
    ours = {node_fqn(ns, name): resolve_parameters(entries, node_fqn(ns, name)) for name, ns in FQNS}
    assert ours == _applied_by_rclpy(path, ["state_every_ticks"])


@pytest.mark.parametrize(
    "order", list(itertools.permutations(["/**", "/unit3/predictor", "/**/predictor", "/unit3/*"]))
)
def test_several_matching_keys_apply_in_the_files_order_as_in_rclpy(tmp_path, order):
    document = {key: {"ros__parameters": {"state_every_ticks": i + 10}} for i, key in enumerate(order)}
    document[order[1]]["ros__parameters"]["state_file"] = "s.json"  # a parameter only one key sets
    path = _write(tmp_path, document)
    entries = load_params_file(path)
    ours = {node_fqn(ns, name): resolve_parameters(entries, node_fqn(ns, name)) for name, ns in FQNS}
    assert ours == _applied_by_rclpy(path, ["state_every_ticks", "state_file"])


@pytest.mark.parametrize(
    ("key", "words"),
    [
        ("/unit*/predictor", "not a ROS node name"),
        ("/unit3/predictor/", "not a ROS node name"),
        ("/unit3/predicter", "predicter"),
    ],
)
def test_a_key_rcl_refuses_or_an_unknown_node_is_refused_naming_it(tmp_path, key, words):
    path = _write(tmp_path, {key: {"ros__parameters": {"state_every_ticks": 7}}})
    with pytest.raises(ConfigError) as err:
        load_params_file(path)
    assert words in str(err.value) and str(path) in str(err.value)


def test_a_wildcard_key_takes_any_nodes_parameter_and_refuses_one_no_node_has(tmp_path):
    good = _write(tmp_path, {"/**": {"ros__parameters": {"model": "m.json", "decision_timeout_s": 3.0}}}, "good.yaml")
    (entry,) = load_params_file(good)
    assert entry.parameters == {"model": "m.json", "decision_timeout_s": 3.0}
    wrong_type = _write(tmp_path, {"/**": {"ros__parameters": {"decision_timeout_s": "soon"}}}, "type.yaml")
    with pytest.raises(ConfigError, match="decision_timeout_s"):
        load_params_file(wrong_type)
    unknown = _write(tmp_path, {"/**": {"ros__parameters": {"decision_timeout": 3.0}}}, "unknown.yaml")
    with pytest.raises(ConfigError, match="no node of the graph has parameter 'decision_timeout'"):
        load_params_file(unknown)


def test_the_committed_params_file_applies_to_every_node_under_any_namespace():
    entries = load_params_file(config_dir() / "graph.params.yaml")
    nodes = {entry.node for entry in entries}
    assert nodes >= {"predictor", "optimizer", "setpoint", "plant_sim", "sensor_replay", "dcs_bridge"}
    for node in nodes:
        plain = resolve_parameters(entries, f"/{node}")
        assert plain, f"graph.params.yaml sets nothing for {node}"
        for namespace in ("/unit3", "/plant/unit3"):
            assert resolve_parameters(entries, f"{namespace}/{node}") == plain


# --- the same file, started both ways, read back from the running nodes ------------------------
NAMESPACE = "/unit3"
CHECKED = {  # parameters the file sets and the command line of `run` does not
    "predictor": ("catalog", "config", "state_every_ticks"),
    "setpoint": ("catalog", "config", "command_hold_ticks"),
    "plant_sim": ("catalog", "decision_timeout_s", "heartbeat_timeout_ticks"),
}


def _forms(model: Path) -> dict[str, tuple[dict[str, Any], dict[str, dict[str, Any]]]]:
    """Params files in the forms a ROS engineer writes, each with what the nodes under /unit3 get."""
    every = {"/**": {"ros__parameters": {"model": str(model), "catalog": str(config_dir() / "signals.yaml")}}}
    every["/**"]["ros__parameters"]["config"] = str(config_dir() / "controller.yaml")
    files = {"catalog": str(config_dir() / "signals.yaml"), "config": str(config_dir() / "controller.yaml")}
    applied = {
        "predictor": {**files, "state_every_ticks": 7},
        "setpoint": {**files, "command_hold_ticks": 3},
        "plant_sim": {"catalog": files["catalog"], "decision_timeout_s": 4.5, "heartbeat_timeout_ticks": 4},
    }
    defaults = {
        "predictor": {**files, "state_every_ticks": 5},
        "setpoint": {**files, "command_hold_ticks": 2},
        "plant_sim": {"catalog": files["catalog"], "decision_timeout_s": 10.0, "heartbeat_timeout_ticks": 2},
    }

    def sections(prefix: str) -> dict[str, Any]:
        return {
            f"{prefix}predictor": {"ros__parameters": {"state_every_ticks": 7}},
            f"{prefix}setpoint": {"ros__parameters": {"command_hold_ticks": 3}},
            f"{prefix}plant_sim": {"ros__parameters": {"decision_timeout_s": 4.5, "heartbeat_timeout_ticks": 4}},
        }

    other_unit = {"/unit2/predictor": {"ros__parameters": {"state_every_ticks": 9}}}
    return {
        "any_namespace": ({**every, **sections("/**/")}, applied),
        "fully_qualified": ({**every, **sections(f"{NAMESPACE}/"), **other_unit}, applied),
        # a bare name is the node at the root: rclpy ignores it under a namespace, and so does run
        "bare_names": ({**every, **sections("")}, defaults),
    }


def _read_back(caller: Caller, fqn: str, names: tuple[str, ...], proc: NodeProcess) -> dict[str, Any]:
    response = caller.call(
        GetParameters, f"{fqn}/get_parameters", GetParameters.Request(names=list(names)), proc, resend_after_s=5.0
    )
    return {n: parameter_value_to_python(v) for n, v in zip(names, response.values, strict=True)}


def _console_scripts(params: Path) -> dict[str, NodeProcess]:
    """Each node's console script, as ``ros2 run boiler_ctrl NODE --ros-args --params-file ...``."""
    ros = ["--params-file", str(params), "-r", f"__ns:={NAMESPACE}", "-r", f"/clock:={NAMESPACE}/clock"]
    return {node: node_script(node, *ros, log=params.parent / f"{node}.log") for node in CHECKED}


def _run(params: Path, model: Path, *extra: str) -> dict[str, NodeProcess]:
    """``boiler-ctrl run --params``: one process for the graph (or, with --processes, its supervisor)."""
    # --speed 1: one frame, then the graph waits a plant tick (432 s) for the next: alive and idle
    command = [
        *(sys.executable, "-m", "boiler_ctrl.commands.cli", "run", "--source", "sim", "--models", str(model)),
        *("--params", str(params), "--namespace", NAMESPACE.strip("/"), "--speed", "1", "--wall-limit-s", "120"),
        *extra,
    ]
    return dict.fromkeys(CHECKED, NodeProcess(command, params.parent / "run.log"))


@pytest.mark.parametrize(
    ("form", "path"),
    [
        *itertools.product(["any_namespace", "fully_qualified", "bare_names"], ["console_scripts", "run"]),
        ("fully_qualified", "run_processes"),  # the supervisor hands each process what run resolved
    ],
)
def test_one_params_file_gives_the_same_parameters_on_every_start_path_under_a_namespace(
    model_file, tmp_path, form, path
):
    document, expected = _forms(model_file)[form]
    params = _write(tmp_path, document)
    if path == "console_scripts":
        procs = _console_scripts(params)
    else:
        procs = _run(params, model_file, *(["--processes"] if path == "run_processes" else []))
    caller = Caller("params_reader")
    try:
        for node, names in CHECKED.items():
            got = _read_back(caller, node_fqn(NAMESPACE, node), names, procs[node])
            assert got == expected[node], f"{path}, {form}: {node}"
    finally:
        caller.close()
        for proc in set(procs.values()):
            proc.stop()
    if path == "run" and form == "bare_names":
        log = procs["predictor"].output()
        assert "params file key 'predictor' applies to no node under /unit3" in log, log[-2000:]


def test_run_lays_its_options_over_the_resolved_file(tmp_path):
    params = _write(
        tmp_path,
        {
            "/**": {"ros__parameters": {"catalog": "from_file.yaml", "decision_timeout_s": 3.5}},
            "/**/setpoint": {"ros__parameters": {"mode": "OFF"}},
        },
    )
    options = RunOptions(source="sim", models=Path("m.json"), mode="ADVISORY", params_file=params, namespace="unit3")
    nodes = node_parameters(options)
    assert nodes["plant_sim"]["decision_timeout_s"] == 3.5
    assert nodes["predictor"]["catalog"] == nodes["plant_sim"]["catalog"] == "from_file.yaml"  # --catalog not given
    assert nodes["setpoint"]["mode"] == "ADVISORY"  # the command line wins
    given = node_parameters(RunOptions(source="sim", models=Path("m.json"), catalog=Path("c.yaml"), params_file=params))
    assert given["predictor"]["catalog"] == "c.yaml"
