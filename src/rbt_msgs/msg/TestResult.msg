# Result of one brake test, published by the driver on `test/result` and stored with the test.
# Not in contract v1: added so that every test leaves a result record (docs/interfaces.md).

std_msgs/Header header
string test_id
float64 peak_brake_force            # [N] uncorrected
float64 peak_brake_force_corrected  # [N]
float64 peak_efficiency             # [-] peak brake_force / W
float64 peak_efficiency_corrected   # [-] peak brake_force_corrected / W
float64 slip_at_peak                # [-] slip at the corrected peak
string cutoff_reason                # why the test ended
float64 duration                    # [s]
# Additions (driver):
uint8 mode                          # rbt_msgs/srv/StartTest MODE_* of the test
float64 peak_mu_tire                # [-] peak corrected Fx/N (tire-surface friction mu_p)
float64 max_slip                    # [-] highest slip seen during the test
float64 min_roller_surface_speed    # [m/s] lowest roller surface speed while under load (NaN: never loaded)
bool retainer_warning               # mu_p reached sin(beta): a retainer on the non-tested wheel was needed
uint32 sample_count                 # estimate samples the result is computed from
string vehicle_id                   # the start_test request's vehicle_id ('' = unknown)
string tire_id                      # the start_test request's tire_id ('' = unknown)
