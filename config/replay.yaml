# Replay node (pam_pogo_control replay): teach-and-replay with phase synchronization,
# Aoyagi et al. 2007 sections II.D-E. Every value can be set at run time (validated), except
# those marked read-only.
replay:
  ros__parameters:
    sample_period_s: 0.002          # plant step [s] (read-only); the reference is one step ahead
    # Replay timer, eqs. (3)-(6): u = f0 + K e, saturated to [min, max] x f0.
    feedback_gain: 2.5              # K, the paper's value after trial and error with unimpaired subjects
    min_speed_ratio: 0.0            # never backwards; 0 lets the replay "pause" for a slow step
    max_speed_ratio: 2.0            # never faster than twice the taught speed
    # Phase estimate, eq. (2): weights W of the 9 positions then the 9 velocities (x, y, z,
    # rotation, obliquity, left hip, left knee, right hip, right knee). Uniform as in the paper;
    # signals the reference does not carry (POGO when not taught, constant ones) count zero.
    weights: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0,
              1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
    # Teach (section II.D): segment at the lateral minimum, normalize time, average.
    reference_samples: 1000         # samples N of the mean cycle
    teach_min_cycles: 5             # fewest regular cycles (the paper taught about 30 s, ~25 cycles)
    teach_min_period_s: 0.5         # plausible gait-cycle period range [s]
    teach_max_period_s: 3.0
    teach_max_period_cv: 0.15       # larger period variation: the teach is irregular
    teach_period_outlier: 0.3       # a cycle 30% off the median period is dropped (a stumble)
    teach_max_shape_error: 0.5      # RMS shape deviation of a cycle, relative to half-range
    teach_max_outlier_fraction: 0.34  # more than a third of the cycles dropped: irregular
    teach_min_lateral_amplitude_m: 0.003  # less lateral motion than this is no gait [m]
    teach_max_duration_s: 600.0     # longest recording kept [s] (read-only)
    # Legacy footswitch algorithm (section II.D), the selectable baseline.
    footswitch_gain: 1.0            # speed set to 1 / (period between right-heel rising edges)
    footswitch_lead_lag: 0.05       # the "small constant", fraction of f0, + when leading, - lagging
    footswitch_period_window: [0.5, 2.0]  # stride periods outside this x T0 are ignored
    # Estimator "anchored" (an extension): the walker's phase from their own right heel strikes,
    # for walkers whose body the robot moves (pam_pogo_core.phase.HeelAnchor).
    anchor_gain: 1.0                # fraction of each new stride period taken into P
    heel_debounce_s: 0.08           # open before / closed after a strike at least this long [s]
    anchor_lead: 0.0                # a stride is eq. (2)'s if at its strike (and the one before)
    anchor_trail: 0.0               # eq. (2) is up to this ahead of / behind the heel's, else
                                    # kept within [cycles]
    # Reference shaping (Table IV (F)): refused beyond these limits. A running replay's new
    # scale / offset is blended in, and a new reference (the legs' teach) faded in, over
    # shaping_ramp_s (smoothstep, cubic Hermite; 0: at once).
    shaping_ramp_s: 1.0
    max_amplitude_scale: 2.0
    max_offset_m: 0.05
    max_offset_rad: 0.2
    check_workspace: true           # also refuse shaping that reaches a hard stop or stroke end
    # What the safety node vents at (its parameters file; read-only): SetMode refuses a shaped
    # reference beyond its hard-stop limits, or faster than its over-speed limits at the taught
    # speed, and lowers the replay timer's top speed (max_speed_ratio) where the scaled pattern
    # would reach them sooner. The body rides on the reference: a fraction below 1 keeps room.
    safety_file: safety.yaml
    # ... until the safety node says otherwise: its limits are run-time parameters, read from it
    # when it arms and followed through /parameter_events ("" follows the file alone).
    safety_node: safety
    reference_velocity_fraction: 1.0  # of pelvis_velocity_limit / pogo_velocity_limit (read-only)
    # Assistance only as needed (pam_pogo_core.assist): the reference carries per-axis gain
    # multipliers = phase schedule x assistance level, never above max_gain_scale (the
    # controller clips at its own max_gain_scale too).
    max_gain_scale: 3.0             # ceiling of schedule x level relative to the configured gains
    gain_schedules_file: gain_schedules.yaml   # the schedules SetMode's gain_schedule names (read-only)
    # assist: adaptive, once per replay cycle: a <- clip(f a + g max(0, e - e_tol), min, max)
    # per axis, e the cycle's RMS shape error (the pose against the reference at the walker's
    # estimated phase) relative to the reference's half-range (Emken et al. 2007).
    assist_forgetting: 0.9          # f: a level with no error left decays to 0.9^n of itself
    assist_error_gain: 1.0          # g per unit relative error
    assist_error_tolerance: 0.03    # e_tol: a person's own cycle-to-cycle variability, no need
    assist_initial_level: 1.0       # a_0: a replay starts here (and returns here on a vent)
    assist_min_level: 0.0
    assist_max_level: 2.0
    # axes whose level adapts (x, y, z, rotation, obliquity, left_hip, left_knee, right_hip,
    # right_knee); forward and vertical keep a_0 (their excursions are a few mm: noise-dominated)
    assist_axes: [false, true, false, true, true, true, true, true, true]
    reference_file: ""              # mean-trajectory .npz to load at start-up (read-only)
