# Consecutive load-cell samples.

std_msgs/Header header          # stamp: time of the first sample; frame_id: "load_cell"
uint64 first_index              # index of the first sample since the sensor started (gap detection)
float64 sample_period           # [s] time between consecutive samples
float64[] force                 # [N] at the load cell, positive when the wheel brakes
float64 range_min               # [N] lowest force the load cell can report (saturation below); NaN if unknown
float64 range_max               # [N] highest force the load cell can report (saturation above); NaN if unknown
