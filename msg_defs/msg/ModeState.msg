# The controller's mode as it is, published on every change (transient local): an operator's
# request, the controller shedding to HOLD on bad input, and the mode it returns to.
std_msgs/Header header
uint8 mode                             # SetpointCommand.MODE_*
string name                            # OFF, ADVISORY, ON, HOLD or IDENTIFY
string reason                          # why the mode is what it is (who asked, which input is bad, ...)
uint16 reason_code                     # boiler_ctrl.core.reasons.ReasonCode of that reason
