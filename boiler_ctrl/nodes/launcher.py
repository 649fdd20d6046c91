"""``boiler-ctrl run``: compose the graph (ros2 launch is not available from PyPI wheels).

Three rooms: ``options`` (what to start, checked and loaded before anything starts; no ROS),
``in_process`` (every node in this process, on one executor: rclpy's EventsExecutor by
default, ``--executor single`` for the classic single-threaded one) and ``supervisor`` (one
process per node with ``--processes``; a node that dies is restarted). Ctrl-C or SIGTERM shuts
the graph down in order and closes the recording.
"""

from boiler_ctrl.nodes.in_process import Graph, build_graph, run_in_process, shutdown_graph
from boiler_ctrl.nodes.options import PreparedRun, RunOptions, RunReport, load_params_file, node_parameters
from boiler_ctrl.nodes.supervisor import run_processes

__all__ = [
    "Graph",
    "PreparedRun",
    "RunOptions",
    "RunReport",
    "build_graph",
    "load_params_file",
    "node_parameters",
    "run_in_process",
    "run_processes",
    "shutdown_graph",
]
