# Result of one brake test, published by the driver on `test/result` and stored with the test.
# Not in contract v1 (issue 6 asks for a per-test result).

std_msgs/Header header
string test_id
float64 peak_brake_force            # [N] uncorrected
float64 peak_brake_force_corrected  # [N]
float64 peak_efficiency             # [-] peak brake_force / W
float64 peak_efficiency_corrected   # [-] peak brake_force_corrected / W
float64 slip_at_peak                # [-] slip at the corrected peak
string cutoff_reason                # why the test ended
float64 duration                    # [s]
