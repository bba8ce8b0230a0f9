# Output of the force/PD controller every cycle, for the safety monitors and for analysis.
std_msgs/Header header        # stamp: stamp of the KinematicState it was computed from
uint64 step                   # plant step it answers
string mode                   # "safe" (valves closed, vented graph), "backdrive" or "position"
float64[9] task_force_desired # tau_d of eq. (1) plus weight compensation [N or N*m]
float64[10] force_desired_n   # desired net cylinder forces [N]
float64[10] force_measured_n  # net cylinder forces from measured pressures [N]
float64[10] force_error_n     # force_desired_n - force_measured_n [N]
