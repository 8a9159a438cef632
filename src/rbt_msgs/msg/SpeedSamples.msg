# Consecutive samples of one speed sensor (roller or idler encoder).
# Sensor data travel in blocks: default 1 kHz sampling, 10 samples a block; block size 1 works.

std_msgs/Header header          # stamp: time of the first sample; frame_id: "roller" or "idler"
uint64 first_index              # index of the first sample since the sensor started (gap detection)
float64 sample_period           # [s] time between consecutive samples
float64[] angular_velocity      # [rad/s], positive in the rollers' driving direction
int64[] count                   # [counts] cumulative encoder counts per sample; empty if speed-only sensor
uint32 counts_per_revolution    # [counts/rev]; 0 if not an encoder
