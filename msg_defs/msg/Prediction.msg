# Predicted targets for the next step and their affine form in the controllable variables:
#   predicted = gain @ u + offset, with u ordered as controllable_names.
# offset already includes the compensation.
std_msgs/Header header
builtin_interfaces/Time source_stamp   # stamp of the frame this prediction answers
string[] target_names
string[] controllable_names
float64[] predicted                    # at u = current controllable values, compensated
float64[] compensation                 # mean of the last S errors, per target
float64[] error_spread                 # std of those errors about their mean (the compensated spread), per target
float64[] margin_low                   # per target: how far its floor is raised this tick (core.margins)
float64[] margin_high                  # per target: how far its ceiling is lowered this tick
float64[] window_sum                   # per target: the values already in its rolling-mean window (a permit)
float64[] window_count                 # per target: how many values that is (0: no rolling mean)
float64[] gain                         # row-major, len(target_names) x len(controllable_names)
float64[] offset                       # per target
string model_sha256
bool valid                             # false when the predictor could not form a prediction
string reason                          # why not valid (empty when valid)
uint16 reason_code                     # boiler_ctrl.core.reasons.ReasonCode: PREDICTED, or why not
uint8 input_state                      # INPUT_* below: how good the frame behind this tick was
uint8[] signature                      # ed25519 by the controller's key over every field but header and signature (core.link_auth)

uint8 INPUT_GOOD = 0                   # frame usable
uint8 INPUT_DEGRADED = 1               # this tick dropped (a signal bad, not for long)
uint8 INPUT_SHED = 2                   # a critical signal stayed bad: the controller must HOLD
