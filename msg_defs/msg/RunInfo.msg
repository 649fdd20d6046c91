# Identity of the running controller: what a late joiner or an auditor needs.
std_msgs/Header header
string model_sha256
string model_json                      # the whole model file, so a recording can be audited alone
string config_sha256
string config_json                     # catalog and configuration, as loaded
string catalog_sha256                  # the catalog's own hash (config_sha256 covers the controller part)
string software_version
string source                          # what feeds the graph: sim, bag, csv or dcs (closed loop: sim, dcs)
string compensator_state               # the compensator state restored at start (JSON, core.compensator), '' when it started empty
uint8[] link_public_key                # raw ed25519 public half of the key its predictions and solutions are signed with
                                       # (core.link_auth); empty: links unsigned
