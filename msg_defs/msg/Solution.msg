# The optimizer's answer to one prediction.
std_msgs/Header header
builtin_interfaces/Time source_stamp   # stamp of the frame this solution answers
string[] names                         # controllable names
float64[] values                       # chosen values (the held values on a fallback)
float64 objective
string status                          # solver status text, e.g. "solved", "fallback:max_iter"
int32 status_code
uint32 iterations
float64 solve_time_s
bool accepted                          # true only when values are a verified solver optimum
string reason                          # why not accepted (empty when accepted)
uint16 reason_code                     # boiler_ctrl.core.reasons.ReasonCode: OPTIMUM, or why not
uint8 input_state                      # Prediction.INPUT_* of the prediction this answers
float64[] test_move                    # mode IDENTIFY: the designed test move superimposed (empty otherwise)
uint8[] signature                      # ed25519 by the controller's key over every field but header and signature (core.link_auth)
