# Servovalve commands for every cylinder, two proportional valves per cylinder (one per chamber).
# Cylinder order as in CylinderStates.
std_msgs/Header header        # stamp: time of the sample this command was computed from
uint64 step                   # CylinderStates.step this command answers (the lockstep handshake)
float64[10] valve_a           # cap-side valve spool: -1 full exhaust .. 0 closed .. +1 full supply [1]
float64[10] valve_b           # rod-side valve spool: -1 full exhaust .. 0 closed .. +1 full supply [1]
