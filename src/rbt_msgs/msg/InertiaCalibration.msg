# Result of a no-wheel spin-up identification of Jc = J_ring + 2 J_r (paper Eqs. 45-46).

builtin_interfaces/Time stamp
float64 inertia_jc              # [kg m^2]
float64 inertia_jc_stddev       # [kg m^2], 1 sigma
uint32 sample_count             # [-] samples used by the fit
float64 residual_rms            # [N m] RMS of the torque-balance residual
string method                   # e.g. "integral-ls"
bool valid                      # false when the data could not identify Jc (see message)
string message                  # why it is invalid, or a summary when valid
# Additions to contract v1 (provenance of the calibration record):
string data_source              # bag path or "live"
string tester_configuration     # tester identification / parameter digest
float64 load_cell_offset        # [N] fitted load-cell offset (0 when not fitted)
float64 viscous_coefficient     # [N m s/rad] fitted viscous term (0 when not fitted)
# Identified with Jc (docs/estimator.md, "What the estimator learns"); NaN = not identified:
float64 load_cell_noise                 # [N] load-cell noise, 1 sigma
float64 drive_free_acceleration         # [rad/s^2] a0 of the drive's free acceleration a0 - a1*omega (no wheel)
float64 drive_acceleration_slope        # [1/s] a1
float64 drive_acceleration_slope_stddev # [1/s] 1 sigma
float64 drive_no_load_speed             # [rad/s] roller speed where the free acceleration is 0
float64 drive_line_min_speed            # [rad/s] lowest speed of the fitted line (not used below)
float64 drive_inertia                   # [kg m^2] drive-side inertia at the roller (from braking data)
float64 drive_inertia_stddev            # [kg m^2] 1 sigma
string drive_inertia_source             # the data J_d came from ("" = not identified)
