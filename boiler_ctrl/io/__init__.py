"""Bag, CSV and message-type I/O of the pure core (rosbags and mcap, never rclpy)."""
