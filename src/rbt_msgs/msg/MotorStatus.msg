# Feedback of what executes motor commands (the simulated plant, the device): what the motor does.
# Topic motor/status, reliable, transient local, depth 1: on every change and every 0.1 s.

std_msgs/Header header
bool on                         # the motor is switched on
bool commanded                  # the holding session's last accepted command (enable)
string session                  # the controller session holding the motor ('' = none yet)
uint64 command_sequence         # the sequence of that session's last accepted motor/command
uint32 refused                  # motor messages refused since the executor started
string reason                   # why the motor is in this state
string last_refused             # why the last refused message was refused ('' = none)
