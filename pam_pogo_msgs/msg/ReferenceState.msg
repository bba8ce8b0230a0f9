# Desired task state for the position controller (eq. 1), one plant step ahead of the replay timer.
# Axis order as in KinematicState.
std_msgs/Header header        # stamp: sim time of the step this reference is for
uint64 step                   # plant step this reference is for
bool pam_active               # PAM axes 0..4 under position control (else backdrive)
bool pogo_active              # POGO axes 5..8 under position control (else backdrive)
float64[9] position           # x_d(T_rep), amplitude-scaled and offset [m or rad]
float64[9] velocity           # dx_d/dt at the replay speed [m/s or rad/s]
float64 replay_time           # normalized replay time T_rep in [0, 1) [1]
float64[9] gain_scale_p [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]  # multiplier of the controller's P gains this step: gain schedule x assistance level [1]
float64[9] gain_scale_d [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]  # the same for the D gains [1]
