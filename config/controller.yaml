# Force/PD controller node (pam_pogo_control controller). Lists are floats (ROS double arrays).
# Task axis order: x, y, z [m], rotation, obliquity [rad], left hip [rad], left knee [m],
# right hip [rad], right knee [m].
controller:
  ros__parameters:
    geometry_file: geometry.yaml        # the plant's geometry and pneumatics (one source)
    sample_period_s: 0.002
    # Table I of the paper (forward, lateral, upward, rotation, obliquity, hips, knees).
    gains_p: [3000.0, 2800.0, 3000.0, 200.0, 200.0, 80.0, 350.0, 80.0, 350.0]
    gains_d: [150.0, 150.0, 150.0, 20.0, 20.0, 5.0, 30.0, 5.0, 30.0]
    # The reference's gain multipliers (replay: gain schedule x assistance level) are clipped
    # to [0, max_gain_scale]: the gains never exceed these times gains_p / gains_d.
    max_gain_scale: 3.0
    # Bumpless transfer: a joint group's PD force fades in (smoothstep) over this time when it
    # comes under position control, so engaging toward a scaled or offset reference, or a body
    # in motion, does not step the force [s]; 0: no fade.
    engage_ramp_s: 0.5
    weight_compensation_n: 60.0         # constant upward force on z (paper: 40-80 N)
    # Seal friction (geometry.yaml model) added to the desired forces: 0.0 is the paper's literal
    # zero-force backdrive; 0.8 keeps a weak walker's rotation >= 80% of its free amplitude while
    # the device still dissipates (the pressure-only work estimate then reads positive).
    friction_compensation: 0.8
    friction_smoothing_mps: 0.01
    # Amplitude scale and offset of the reference are the replay's (SetMode, checked against
    # the workspace and hard stops), not trimmed again here.
    # Inner loop: nonlinear force tracking, two valves per cylinder.
    force_gain: 150.0                   # k_f [1/s] of dF/dt = Fdot_d + k_f (F_d - F)
    pressure_sum_gain: 20.0             # k_s [1/s] of the pressure-sum regulation
    mean_pressure_pa: 160000.0          # regulated mean chamber pressure, absolute [Pa]
    pressure_margin_pa: 10000.0         # keep chambers this far from atmosphere / supply [Pa]
    force_rate_feedforward: true        # Fdot_d from the filtered desired forces
    force_rate_cutoff_hz: 20.0
    valve_lag_compensation: true        # invert the spool lag of the valve model
    force_limit_fraction: 0.9           # of the supply-pressure force range per cylinder
    # Deliberate model errors (controller's model = plant value x factor); 1.0 = exact.
    valve_area_scale: 1.0
    piston_area_scale: 1.0
    dead_volume_scale: 1.0
    # Lockstep reference handshake (wall clock).
    # Lockstep: wait (wall clock) for the reference of the current step, so a replay node slowed
    # by a loaded machine holds the loop instead of falling behind (realtime caps this at half a
    # period). 20 ms let the replay lag past the 20 ms safety watchdog at load 14; with one core
    # kept busy live nodes were measured silent for 1.4 s. Below the plant's lockstep_timeout_s
    # (3 s), so the plant never steps without the command while the controller waits.
    reference_wait_s: 2.0
    reference_timeout_s: 10.0           # no reference for this long (wall): no stream, backdrive
