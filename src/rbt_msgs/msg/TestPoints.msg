# The mu-slip points of the current (or the last) test so far (topic test/points), republished
# while the test runs. Not in contract v1: added so that a plot of the latest message shows the
# curve of one test (docs/interfaces.md). Points are estimate samples with finite slip and mu;
# past max_points the set is thinned to every 2nd, 4th, ... sample (stride).

std_msgs/Header header          # stamp: time of the newest point (or of the state change)
string test_id                  # CellState.test_id of the test ('' when no cell state was seen)
bool testing                    # true while the test runs; false once it ended (the points are final)
uint32 stride                   # the points are every stride-th sample of the test
float64[] slip                  # [-]
float64[] mu                    # [-] uncorrected braking efficiency
float64[] mu_corrected          # [-] corrected braking efficiency (NaN while not calibrated)
