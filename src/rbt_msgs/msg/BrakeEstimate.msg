# Estimator output for one aligned block of samples.

# Status bit flags (field `status` is the OR over the block; `sample_status` is per sample).
uint32 STATUS_OK = 0
uint32 STATUS_NOT_CALIBRATED = 1       # no valid Jc: corrected values are NaN
uint32 STATUS_GAP = 2                  # samples missing before or inside this block (index gap)
uint32 STATUS_DUPLICATE = 4            # duplicate samples were dropped
uint32 STATUS_OUT_OF_ORDER = 8         # a block arrived out of order and was dropped
uint32 STATUS_SATURATED = 16           # load cell at or beyond its range: force values are bounds
uint32 STATUS_LOW_SPEED = 32           # roller speed too low for a meaningful slip: slip is NaN
uint32 STATUS_INVALID_INPUT = 64       # NaN or inf in an input sample: outputs are NaN
uint32 STATUS_SENSOR_TIMEOUT = 128     # a sensor stream stopped delivering
uint32 STATUS_NEGATIVE_SPEED = 256     # a speed below zero (rollers turning backwards)
uint32 STATUS_WARMUP = 512             # acceleration filter not yet converged
uint32 STATUS_STREAM_MISSING = 1024    # a sample with no partner in another stream (held or NaN)
uint32 STATUS_TRANSIENT = 2048         # the filter's model was wrong for a moment (large load-cell innovation or a motor event): do not use
uint32 STATUS_STREAM_CONFLICT = 4096   # a sensor block inconsistent with its stream (a second publisher, an index or time jump) was dropped
uint32 STATUS_DRIVE_UNIDENTIFIED = 8192 # the drive inertia is not identified yet (kinematic filter until a braking test): reduced accuracy

std_msgs/Header header                 # stamp: time of the first sample
uint64 first_index                     # index of the first sample on the estimator's grid
float64 sample_period                  # [s]
float64[] roller_angular_acceleration  # [rad/s^2]
float64[] slip                         # [-]
float64[] brake_force                  # [N] uncorrected (L/r_r)*F_l: what today's testers show
float64[] brake_force_corrected        # [N] (L/r_r)*(F_l - Jc*accel/L)
float64[] mu                           # [-] brake_force / W (braking efficiency, uncorrected)
float64[] mu_corrected                 # [-] brake_force_corrected / W
float64[] mu_tire                      # [-] brake_force_corrected / N (tire-surface friction)
float64 inertia_jc                     # [kg m^2] Jc in use; NaN when not calibrated
uint32 status                          # OR of the STATUS_* flags of all samples in the block
# Additions to contract v1:
uint32[] sample_status                 # STATUS_* flags of each sample
float64[] roller_angular_velocity      # [rad/s] filtered roller speed
float64[] idler_angular_velocity       # [rad/s] filtered idler speed
float64 load_cell_zero                 # [N] load-cell zero subtracted (tare at standstill before the motor switch-on)
