"""boiler_ctrl: a supervisory combustion controller for coal-fired boilers (ROS 2 Jazzy).

The layers, each a subpackage; imports point down only (``test/test_layers.py`` holds this):

* ``commands``: the ``boiler-ctrl`` command line, one module per command (may import all below);
* ``bench``: the benchmarks (``boiler-ctrl bench ...``);
* ``nodes``: the thin ROS 2 shell, one node per file, and the launcher; the only layer that
  imports rclpy (``bench`` and ``commands`` run it);
* ``audit``: proving a recording, from the recording alone;
* ``io``: file formats (bags, historian CSV, MCAP recordings); ``twin``: the digital-twin boiler
  and the ROS-free closed loop around it;
* ``core``: the functional core (catalog, configuration, models, compensator, QP, gate, input
  validation), which imports nothing else of the package.
"""

__version__ = "0.1.0"
