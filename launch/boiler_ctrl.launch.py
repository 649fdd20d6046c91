"""Launch one unit's boiler_ctrl graph on a ROS 2 Jazzy install:

    ros2 launch boiler_ctrl boiler_ctrl.launch.py namespace:=unit2 model:=/plant/unit2/model.json \
        params_file:=/plant/unit2/graph.params.yaml source:=dcs_bridge record_dir:=/plant/unit2/run_0001

Arguments:

- ``namespace``: the unit's ROS namespace (``unit2``; empty: none). Every topic and service of the
  graph is relative, so the whole graph goes under it; the time source's /clock is remapped onto
  the unit's own clock.
- ``params_file``: the nodes' ros2 params file (default: the installed
  ``config/graph.params.yaml``). rclpy matches its keys against each node's fully qualified name
  (``/unit2/predictor``): write ``/**/predictor:``, ``/unit2/predictor:`` or ``/**:``; a bare
  ``predictor:`` reaches only a node without a namespace.
- ``model``: the model file (``boiler-ctrl train``), given to every node as its ``model``
  parameter; empty (the default): the params file must give each node its ``model``. Without one
  the launch refuses to start, naming the node.
- ``source``: the frame source, ``dcs_bridge`` (default), ``plant_sim`` or ``sensor_replay``
  (``bag`` or ``csv`` in the params file).
- ``record_dir``: the recorder node records every topic into this rosbag2 directory (must not
  exist); empty (the default): no recorder runs and nothing is recorded.
- ``sim_time``: ``true`` when the DCS side publishes /clock (``dcs_bridge`` only; the twin and a
  replay always publish the plant's clock).
- ``autostart``: ``true`` (default): this launch file drives the lifecycle nodes (``recorder``,
  ``setpoint``) through configure and activate with launch_ros lifecycle events, the recorder
  first and the setpoint node only once the recorder is active, so nothing is decided unrecorded;
  a failed configure leaves the node unconfigured and says why in its log. ``false``: both wait
  unconfigured for a lifecycle manager (``ros2 lifecycle set /unit2/setpoint configure``, ...).

The files are checked before any node starts, as ``boiler-ctrl run`` checks them
(``boiler_ctrl.nodes.options.launch_plan``); a bad one stops the launch with its name.
"""

from launch.actions import DeclareLaunchArgument, EmitEvent, LogInfo, OpaqueFunction, RegisterEventHandler
from launch.events import matches_action
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import LifecycleNode, Node
from launch_ros.event_handlers import OnStateTransition
from launch_ros.events.lifecycle import ChangeState
from launch_ros.substitutions import FindPackageShare
from lifecycle_msgs.msg import Transition

from boiler_ctrl.core.topics import CLOCK, clean_namespace
from boiler_ctrl.nodes.options import launch_plan
from launch import LaunchDescription

ARGUMENTS = {
    "namespace": ("", "ROS namespace of this unit's graph (empty: none)"),
    "params_file": (None, "ros2 params file for the nodes"),
    "model": ("", "model file for every node (empty: 'model' from the params file)"),
    "source": ("dcs_bridge", "frame source: dcs_bridge, plant_sim or sensor_replay"),
    "record_dir": ("", "record every topic into this rosbag2 directory (empty: nothing is recorded)"),
    "sim_time": ("false", "dcs_bridge: follow the /clock the DCS side publishes"),
    "autostart": ("true", "configure and activate the lifecycle nodes (false: a lifecycle manager does)"),
}


def _change(node: LifecycleNode, transition: int) -> EmitEvent:
    return EmitEvent(event=ChangeState(lifecycle_node_matcher=matches_action(node), transition_id=transition))


def _drive(node: LifecycleNode, after: LifecycleNode | None) -> list:
    """Configure ``node`` at start (or once ``after`` is active), activate it once configured."""
    configured = OnStateTransition(
        target_lifecycle_node=node,
        start_state="configuring",
        goal_state="inactive",
        entities=[_change(node, Transition.TRANSITION_ACTIVATE)],
    )
    events = [RegisterEventHandler(configured)]
    if after is None:
        return [*events, _change(node, Transition.TRANSITION_CONFIGURE)]
    ready = OnStateTransition(
        target_lifecycle_node=after,
        start_state="activating",
        goal_state="active",
        entities=[_change(node, Transition.TRANSITION_CONFIGURE)],
    )
    return [*events, RegisterEventHandler(ready)]


def _graph(context) -> list:
    arg = {name: LaunchConfiguration(name).perform(context) for name in ARGUMENTS}
    nodes, warnings = launch_plan(
        arg["namespace"],
        arg["params_file"],
        arg["model"],
        arg["source"],
        arg["record_dir"],
        arg["sim_time"].lower() == "true",
    )
    namespace = clean_namespace(arg["namespace"])
    actions: list = [LogInfo(msg=f"boiler_ctrl: {arg['params_file']}: {warning}") for warning in warnings]
    lifecycle = {}
    for node in nodes:
        kind = LifecycleNode if node.lifecycle else Node
        action = kind(
            package="boiler_ctrl",
            executable=node.name,
            name=node.name,
            namespace=namespace,
            parameters=[arg["params_file"], node.parameters],  # the launch's own win over the file
            remappings=[("/clock", f"{namespace}/{CLOCK}")],
            output="screen",
        )
        actions.append(action)
        if node.lifecycle:
            lifecycle[node.name] = action
    if arg["autostart"].lower() == "true":
        recorder = lifecycle.get("recorder")
        if recorder is not None:
            actions += _drive(recorder, None)
        actions += _drive(lifecycle["setpoint"], recorder)
    return actions


def generate_launch_description() -> LaunchDescription:
    default_params = PathJoinSubstitution([FindPackageShare("boiler_ctrl"), "config", "graph.params.yaml"])
    declared = [
        DeclareLaunchArgument(name, default_value=default_params if default is None else default, description=text)
        for name, (default, text) in ARGUMENTS.items()
    ]
    return LaunchDescription([*declared, OpaqueFunction(function=_graph)])
