# Wheel-present switch (the idler's pressure switch). Published on every change and periodically.
# Not in contract v1, which names no topic for the switch; added so that the driver's interlocks
# can act on the switch itself rather than on a speed heuristic. Topic: sensors/wheel_present.

std_msgs/Header header          # stamp: time the switch was read
bool present                    # true when a wheel presses the idler
