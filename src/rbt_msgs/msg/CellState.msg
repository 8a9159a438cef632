# State of the cell controller. Published on every transition (transient local, depth 1).

uint8 IDLE = 0
uint8 WAITING_FOR_WHEEL = 1
uint8 SPINNING_UP = 2
uint8 READY = 3
uint8 CALIBRATING = 4
uint8 TESTING = 5
uint8 STOPPED = 6
uint8 FAULT = 7
uint8 EMERGENCY_STOP = 8

std_msgs/Header header
uint8 state                     # one of the constants above
bool wheel_present
bool motor_on
string test_id
string reason                   # why the last transition happened (e.g. "slip cut-off 27.4 %")
string[] alarms                 # active alarms (stream integrity, motor authority); motion is refused while any is active
string vehicle_id               # of the test in test_id, as its start_test request named it ('' = unknown)
string tire_id                  # of the test in test_id, as its start_test request named it ('' = unknown)
