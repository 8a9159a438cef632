# Simulator ground truth on the sensor sample grid (one entry per sensor sample).

std_msgs/Header header                 # stamp: time of the first sample
uint64 first_index                     # index of the first sample since the simulation started
float64 sample_period                  # [s]
float64[] roller_angular_velocity      # [rad/s]
float64[] roller_angular_acceleration  # [rad/s^2]
float64[] wheel_angular_velocity       # [rad/s]
float64[] slip                         # [-] (r_r*w_r - r_w*w_w) / (r_r*w_r); 0 free rolling, 1 locked
float64[] friction_force               # [N] Fx, total tangential force on both rollers
float64[] brake_torque                 # [N m] applied by the vehicle's brake
float64[] load_cell_force              # [N] noise-free load-cell force
float64 wheel_load                     # [N] W
float64 normal_force                   # [N] N = W / cos(beta/2)
float64 inertia_jc                     # [kg m^2] true Jc = J_ring + 2 J_r
# Additions to contract v1 (allowed: "add fields freely"):
float64[] idler_angular_velocity       # [rad/s]
float64[] motor_torque                 # [N m] electromagnetic torque at the motor shaft
bool[] wheel_present                   # true while a wheel rests on the rollers
