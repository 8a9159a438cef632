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
