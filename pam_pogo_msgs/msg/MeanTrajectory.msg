# Mean gait cycle from a teach (or a planned pattern), latched. Samples are uniform in T in [0, 1).
std_msgs/Header header        # stamp: time it was computed or loaded
float64 period_s              # T0, mean cycle period [s]
uint32 samples                # number of samples N
uint32 cycles                 # number of gait cycles averaged (0 for a planned pattern)
bool has_pogo                 # axes 5..8 were taught with POGO attached
float64[] position            # N x 9 row-major, axis order as in KinematicState [m or rad]
float64[] velocity            # N x 9 row-major, d/dt at the nominal speed [m/s or rad/s]
string source                 # "teach", a file path, or "planner"
