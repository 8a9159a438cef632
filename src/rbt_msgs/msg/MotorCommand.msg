# Command to the roller motor (plant or hardware). Reliable, transient local, depth 1.

std_msgs/Header header
bool enable                     # true: motor on; false: motor off
string reason                   # why (e.g. "calibration run", "slip cut-off")
# Motor authority (docs/driver.md): the plant or the device obeys the controller's session alone.
# Also the type of motor/heartbeat (the commanded state every heartbeat period; liveness only).
string session                  # the controller session (random id per driver start)
uint64 sequence                 # increases by one per message of the session (per topic)
string auth                     # HMAC-SHA256 (hex) under the cell's session key; '' when none
