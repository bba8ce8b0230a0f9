# Phase estimation and replay-timer state (eqs. 2-6), published every cycle.
uint8 ESTIMATOR_STATE=0       # state comparison, eq. (2)
uint8 ESTIMATOR_FOOTSWITCH=1  # legacy footswitch algorithm, section II.D
uint8 ESTIMATOR_ANCHORED=2    # the walker's own right heel strikes, for eqs. 3-6 (an extension)
std_msgs/Header header        # stamp: stamp of the KinematicState it was computed from
uint64 step                   # KinematicState.step it was computed from
uint8 estimator               # ESTIMATOR_STATE, ESTIMATOR_FOOTSWITCH or ESTIMATOR_ANCHORED
bool sync                     # true: replay speed adjusted by u = f0 + K e; false: u = f0
bool replaying                # a reference is being replayed
float64 t_est                 # estimated gait phase T_est in [0, 1) [1]
float64 t_rep                 # replay timer T_rep in [0, 1) [1]
float64 error                 # timing error e = T_est - T_rep wrapped to [-0.5, 0.5] [1]
float64 speed                 # integrator input u after saturation [1/s]
float64 nominal_speed         # f0 = 1 / T0 [1/s]
float64 match_distance        # minimum weighted norm of eq. (2) [1]
