# Kinematics node (pam_pogo_control kinematics): cylinder lengths -> pelvis pose and POGO state.
kinematics:
  ros__parameters:
    geometry_file: geometry.yaml     # the plant's geometry (one source, never a copy)
    sample_period_s: 0.002           # plant step (500 Hz)
    velocity_cutoff_hz: 20.0         # low-pass after the numerical derivative (gait content < 5 Hz)
    velocity_filter_order: 2         # Butterworth order, 1 or 2
    redundancy_bound_m: 0.001        # RMS misfit of the 6 PAM lengths to the best 5-DOF pose
    length_margin_m: 0.005           # readings further beyond the stroke are sensor faults
    max_gap_steps: 10                # a longer gap restarts the velocity filters
    max_iterations: 10               # Gauss-Newton cap (2-3 needed)
    tolerance: 1.0e-6                # Gauss-Newton step tolerance [m or rad] (quadratic: error ~1e-12)
