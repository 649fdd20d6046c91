"""File formats: rosbag2 bags of plant history, historian CSV exports (their formats and tag
names), the run recorder, the readers of its MCAP recordings and their signatures, the Foxglove
layout. Imports ``core`` only; never rclpy (rosbags and mcap do the work).
"""
