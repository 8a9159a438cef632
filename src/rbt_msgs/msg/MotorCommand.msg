# Command to the roller motor (plant or hardware). Reliable, transient local, depth 1.

std_msgs/Header header
bool enable                     # true: motor on; false: motor off
string reason                   # why (e.g. "calibration run", "slip cut-off")
