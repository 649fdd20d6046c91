"""Launch the boiler_ctrl graph on a ROS 2 Jazzy install (``ros2 launch boiler_ctrl boiler_ctrl.launch.py``).

Arguments: ``namespace`` (one per unit, e.g. ``unit2``), ``params_file`` (default: the installed
``config/graph.params.yaml``), ``source`` (``dcs_bridge``, ``plant_sim`` or ``sensor_replay``).
Every topic and service is relative, so the namespace puts the whole graph under it; the time
source's /clock is remapped onto the unit's own clock. The predictor, optimizer and setpoint
nodes need their ``models`` parameter (the model file) in the params file.
"""

from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution, PythonExpression

CONTROLLER_NODES = ("predictor", "optimizer", "setpoint")


def generate_launch_description() -> LaunchDescription:
    namespace = LaunchConfiguration("namespace")
    params_file = LaunchConfiguration("params_file")
    source = LaunchConfiguration("source")
    clock = PythonExpression(["'/' + '", namespace, "'.strip('/') + '/clock' if '", namespace, "' else '/clock'"])
    arguments = [
        DeclareLaunchArgument("namespace", default_value="", description="ROS namespace of this unit's graph"),
        DeclareLaunchArgument(
            "params_file",
            default_value=PathJoinSubstitution([FindPackageShare("boiler_ctrl"), "config", "graph.params.yaml"]),
            description="ros2 parameters file for the nodes",
        ),
        DeclareLaunchArgument(
            "source", default_value="dcs_bridge", description="frame source: dcs_bridge, plant_sim or sensor_replay"
        ),
    ]
    nodes = [
        Node(
            package="boiler_ctrl",
            executable=executable,
            name=executable,
            namespace=namespace,
            # the setpoint node is a lifecycle node: it configures and activates itself
            parameters=[params_file, {"autostart": True}] if executable == "setpoint" else [params_file],
            remappings=[("/clock", clock)],
            output="screen",
        )
        for executable in CONTROLLER_NODES
    ]
    nodes.append(
        Node(
            package="boiler_ctrl",
            executable=source,
            name=source,
            namespace=namespace,
            parameters=[params_file],
            remappings=[("/clock", clock)],
            output="screen",
        )
    )
    return LaunchDescription([*arguments, *nodes])
