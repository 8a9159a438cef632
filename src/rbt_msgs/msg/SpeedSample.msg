# One sample of a SpeedSamples block, with its own time stamp (topics samples/roller_speed and
# samples/idler_speed). Not in contract v1: added so that plotting tools (Foxglove, PlotJuggler)
# show one 1 kHz series instead of one series per position in the block (docs/interfaces.md).

std_msgs/Header header          # stamp: time of this sample (block stamp + k * sample_period); frame_id of the block
uint64 index                    # index of this sample since the sensor started (block first_index + k)
float64 angular_velocity        # [rad/s]
