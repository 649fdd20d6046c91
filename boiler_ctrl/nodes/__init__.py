"""The ROS 2 shell: one node per module, each a thin layer over the pure core."""
