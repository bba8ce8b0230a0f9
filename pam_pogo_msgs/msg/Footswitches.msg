# Heel footswitches, sampled with the cylinder states at 500 Hz.
std_msgs/Header header        # stamp: sample time
uint64 step                   # plant step index of this sample
bool left                     # true: left heel switch closed (foot loaded)
bool right                    # true: right heel switch closed (foot loaded)
