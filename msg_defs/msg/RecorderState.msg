# The recorder's state, published after each tick is written to disk (controller/recorded):
# what the graph may take as recorded, and whether the recorder can record at all.
std_msgs/Header header
builtin_interfaces/Time decided_stamp  # the newest frame whose decision is written and flushed (recording
                                       # false: the newest decided, not recorded; a lockstep source goes on)
uint64 messages                        # messages written so far by this recorder
bool recording                         # false: writing failed; nothing may be commanded (see reason)
uint16 reason_code                     # boiler_ctrl.core.reasons.ReasonCode
string reason
