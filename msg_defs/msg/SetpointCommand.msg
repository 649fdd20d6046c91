# Setpoints for the DCS (controller/setpoint: only in MODE_ON or MODE_IDENTIFY, after the final bound
# and move check) and every tick's decision (controller/decision: values empty when nothing was commanded).
std_msgs/Header header
builtin_interfaces/Time source_stamp   # stamp of the frame this command answers
string[] names
float64[] values
uint8 mode                             # MODE_* below
string reason                          # why this command (or why none) was issued
uint16 reason_code                     # boiler_ctrl.core.reasons.ReasonCode: COMMANDED, or why none
uint64 heartbeat                       # increments with every command; stops when shed
uint64 sequence                        # commands only: rises with every command, across restarts (anti-replay)
uint8[] signature                      # commands only: ed25519 over names, values, source_stamp, heartbeat,
                                       # mode, sequence and the graph's namespace (boiler_ctrl.core.command_auth)

uint8 MODE_OFF = 0
uint8 MODE_ADVISORY = 1
uint8 MODE_ON = 2
uint8 MODE_HOLD = 3
uint8 MODE_IDENTIFY = 4                 # as ON, with designed test moves (identification)
