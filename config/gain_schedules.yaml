# Phase-scheduled PD gains (pam_pogo_core.assist; paper section V: "schedule the PD gains as a
# function of the gait phase ... more lateral support during swing phase and/or more rotational
# support at foot landing"). Chosen per replay with SetMode's gain_schedule; a new schedule takes
# effect at the next replay cycle boundary. "constant" (every multiplier 1) is built in.
#
# Per schedule: phases (breakpoints in [0, 1) of the replayed reference's cycle, measured from
# `origin`: "reference" = the reference's lateral minimum, "right_heel_strike" = the reference's
# taught right heel strike), then per task axis (x, y, z, rotation, obliquity, left_hip,
# left_knee, right_hip, right_knee) one multiplier of the configured P gain per breakpoint (p)
# and of the D gain (d; omitted: the same as p). Axes not named keep 1. Linear between the
# breakpoints, periodic. SetMode refuses a schedule whose peak times the largest assistance
# level exceeds the replay node's max_gain_scale.
schedules:
  lateral_support_in_swing:
    description: >-
      Stiffer laterally while one foot is in the air (single support, where a person with SCI
      loses lateral balance), softer in double support, where both feet carry the pelvis.
      Heel strikes at 0 (right) and 0.5 (left); toe-offs at about 0.1 (left) and 0.6 (right)
      for a stance of 60 % of the cycle: mid-swing of the left leg at 0.3, of the right at 0.8.
    origin: right_heel_strike
    phases: [0.05, 0.30, 0.55, 0.80]
    p:
      y: [0.5, 1.5, 0.5, 1.5]
  rotation_at_heel_strike:
    description: >-
      More rotational support at foot landing: the pelvis rotation stiffened around each heel
      strike (right at 0, left at 0.5), relaxed in mid-stance.
    origin: right_heel_strike
    phases: [0.0, 0.15, 0.35, 0.5, 0.65, 0.85]
    p:
      rotation: [1.5, 0.8, 0.8, 1.5, 0.8, 0.8]
