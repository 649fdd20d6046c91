"""boiler_ctrl: a supervisory combustion controller for coal-fired boilers (ROS 2 Jazzy).

The package is a functional core (this package, minus ``boiler_ctrl.nodes``) that never imports
rclpy, and a thin ROS shell in ``boiler_ctrl.nodes``.
"""

__version__ = "0.1.0"
