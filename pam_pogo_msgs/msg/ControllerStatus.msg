# Output of the force/PD controller every cycle, for the safety monitors and for analysis.
std_msgs/Header header        # stamp: stamp of the KinematicState it was computed from
uint64 step                   # plant step it answers
string mode                   # "safe" (valves closed, vented graph), "backdrive" or "position"
float64[9] task_force_desired # tau_d of eq. (1) plus weight compensation [N or N*m]
float64[10] force_desired_n   # desired net cylinder forces [N]
float64[10] force_measured_n  # net cylinder forces from measured pressures [N]
float64[10] force_error_n     # force_desired_n - force_measured_n [N]
bool[10] force_saturated      # desired force of this cylinder exceeded what the supply pressure can produce
                              # (PAM: all six scaled down together; POGO: clipped)
bool reference_used           # a ReferenceState drove position control this cycle
uint64 reference_step         # ReferenceState.step used (0 when reference_used is false)
string reason                 # why this mode, e.g. "safety not armed", "kinematics invalid", "position: PAM"
