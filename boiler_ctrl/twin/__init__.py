"""The digital-twin boiler (a simulated coal-fired unit under its base control), its history, and
the ROS-free closed loop of the core controller around it, and the true-gain yardstick that probes
copies of the twin. Imports ``core`` only.
"""
