"""The functional core: pure records and functions, tested without ROS.

Signal catalog and controller configuration (loaded once, validated, immutable), plant history
and time, feature layouts, the epsilon-SVR solver, training and the model file, run-time
prediction and the error compensator, the per-tick QP (OSQP), identification test moves, input
validation, frame assembly, the setpoint gate, tag map and topic names, KPIs, hashing and the
error hierarchy. Imports nothing else of boiler_ctrl, and never rclpy or ROS messages.
"""
