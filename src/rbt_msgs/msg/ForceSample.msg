# One sample of a ForceSamples block, with its own time stamp (topic samples/load_cell).
# Not in contract v1: added for plotting tools (docs/interfaces.md).

std_msgs/Header header          # stamp: time of this sample (block stamp + k * sample_period); frame_id of the block
uint64 index                    # index of this sample since the sensor started (block first_index + k)
float64 force                   # [N] at the load cell, positive when the wheel brakes
