# Assistance of the replay (pam_pogo_core.assist), published by the replay node when a replay
# starts, at every replay cycle boundary (T_rep wrapping) and when a vent resets the level
# (samples 0 when no cycle ended: a start or a reset): what the finished cycle measured,
# the level and the gain schedule in force for the cycle now starting. Axis order as in
# KinematicState (x, y, z, rotation, obliquity, left hip, left knee, right hip, right knee).
std_msgs/Header header        # stamp: sim time of the boundary
uint32 cycle                  # replay cycles completed since the replay started (0: it starts)
uint32 samples                # plant steps in the finished cycle (0 when the replay starts)
string assist                 # "fixed" or "adaptive"
float64[9] level              # assistance level per axis for the cycle now starting (P and D gain multiplier) [1]
float64 mean_level            # mean level over the adapting, replayed axes [1]
float64[9] error              # finished cycle's RMS shape error per axis (the pose against the reference at the
                              # walker's estimated phase T_est, not at T_rep) / the reference half-range [1]
float64 pattern_error         # RMS of error over the adapting, replayed axes (the walker's pattern error) [1]
string gain_schedule          # the schedule in force ("constant": none)
string schedule_origin        # "reference" (its lateral minimum) or "right_heel_strike"
float64[] schedule_phases     # breakpoints [cycles from the origin]
float64[] schedule_p          # P multipliers, len(schedule_phases) rows of 9, row-major [1]
float64[] schedule_d          # D multipliers, the same layout [1]
