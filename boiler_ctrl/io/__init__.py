"""File formats: rosbag2 bags of plant history, historian CSV exports, the run recorder and the
readers of its MCAP recordings. Imports ``core`` only; never rclpy (rosbags and mcap do the work).
"""
