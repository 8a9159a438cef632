# One sample of a BrakeEstimate block, with its own time stamp (topic samples/estimate).
# Not in contract v1: added for plotting tools (docs/interfaces.md). Fields as in BrakeEstimate.

std_msgs/Header header                 # stamp: time of this sample (block stamp + k * sample_period)
uint64 index                           # index on the estimator's (roller) grid (block first_index + k)
float64 slip                           # [-]
float64 mu                             # [-] brake_force / W (braking efficiency, uncorrected)
float64 mu_corrected                   # [-] brake_force_corrected / W
float64 mu_tire                        # [-] brake_force_corrected / N
float64 brake_force                    # [N] uncorrected
float64 brake_force_corrected          # [N]
float64 roller_angular_acceleration    # [rad/s^2]
float64 roller_angular_velocity        # [rad/s] filtered roller speed (NaN: not in the block)
float64 idler_angular_velocity         # [rad/s] filtered idler speed (NaN: not in the block)
uint32 status                          # BrakeEstimate STATUS_* flags of this sample
