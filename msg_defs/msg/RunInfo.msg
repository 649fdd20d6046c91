# Identity of the running controller: what a late joiner or an auditor needs.
std_msgs/Header header
string model_sha256
string model_json                      # the whole model file, so a recording can be audited alone
string config_sha256
string config_json                     # catalog and configuration, as loaded
string software_version
