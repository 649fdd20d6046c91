# The DCS bridge's word on the command path (controller/command_path), on every scan and after every
# command it was given: whether only the graph's own participants write the command path (the setpoint
# node on controller/setpoint, the bridge on dcs/out/* and its frames), and what became of the last
# command. The setpoint node holds while it is not clean, and in a DCS graph while it has no word on
# the scan a solution answers.
std_msgs/Header header                 # stamp: the bridge's clock (the plant's, under sim time)
builtin_interfaces/Time scan_stamp     # the newest scan the bridge assembled (0: none yet)
bool clean                             # no other participant on the command path
uint16 reason_code                     # boiler_ctrl.core.reasons.ReasonCode: FOREIGN_PUBLISHER or DUPLICATE_NODE, else 0
string reason                          # who, on which topic
builtin_interfaces/Time command_stamp  # the scan the last command answered (0: no command yet)
uint64 command_heartbeat               # its heartbeat
uint16 command_code                    # ReasonCode: FORWARDED, or why it was refused (5xx)
string command_reason
uint64 forwarded                       # commands forwarded so far
uint64 refused                         # commands refused so far (not counting late ones)
uint64 late                            # commands not forwarded because the plant had left their scan
