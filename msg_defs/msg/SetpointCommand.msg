# Setpoints for the DCS. Published only in MODE_ON and only after the final bound and move check.
std_msgs/Header header
builtin_interfaces/Time source_stamp   # stamp of the frame this command answers
string[] names
float64[] values
uint8 mode                             # MODE_* below
string reason                          # why this command (or why none) was issued
uint64 heartbeat                       # increments with every command; stops when shed

uint8 MODE_OFF = 0
uint8 MODE_ADVISORY = 1
uint8 MODE_ON = 2
uint8 MODE_HOLD = 3
uint8 MODE_IDENTIFY = 4                 # as ON, with designed test moves (identification)
