# ROS 2 parameters of the graph's nodes, in the ros2 params-file form. Every key is '/**/<node>':
# rclpy matches keys against a node's fully qualified name (/unit3/predictor), so a bare
# 'predictor:' would reach only a node at the root; '/**/predictor' reaches it under any namespace
# (or none). '/unit3/predictor:' is one unit only, '/**:' every node (each takes the parameters it
# has). The same file serves 'boiler-ctrl run --params' (which lays its options over it), the
# console scripts (--ros-args --params-file) and the launch file. Each node declares its
# parameters with descriptors (description, ranges, read-only) and reads them once at start.
/**/predictor:
  ros__parameters:
    state_every_ticks: 5          # save the compensator state every N ticks (restart resumes from it)
/**/optimizer:
  ros__parameters:
    solver_fault: ""              # fault campaign only
/**/setpoint:
  ros__parameters:
    mode: "ADVISORY"              # at activation: OFF, ADVISORY or ON; run's --mode overrides (default ADVISORY)
    watchdog_s: 864.0             # no fresh solution for this long: diagnostics ERROR (2 ticks)
    command_hold_ticks: 2         # the DCS keeps a command this long; each command is checked against the last
/**/recorder:
  ros__parameters:
    sign_key: ""                  # ed25519 private key (PEM) that signs the recording's chain; empty: unsigned
/**/plant_sim:
  ros__parameters:
    heartbeat_timeout_ticks: 2    # the DCS sheds to base control after this many ticks without a command
    decision_timeout_s: 10.0      # lockstep: wall seconds to wait for a decision
/**/sensor_replay:
  ros__parameters:
    decision_timeout_s: 10.0
/**/dcs_bridge:
  ros__parameters:
    frame_timeout_s: 600.0        # plant s after the first message: frames go out even if a tag was never received
    settle_s: 2.0                 # wall s after a scan's first tag to wait for the rest (then: stale, with its age)
