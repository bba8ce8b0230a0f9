# Safety node (pam_pogo_safety safety): thresholds, debounce windows, watchdog timeouts and the
# streams it watches. Fault table and reactions: docs/SAFETY.md. Every value is validated at
# start-up and on `ros2 param set` (a bad value is refused with the reason, never clamped).
# Numbers are floats: write 1.0, not 1 (ROS parameter types are fixed at declaration).
# A *_window_s is the debounce window of a noisy signal: the condition must be held (net of the
# time it was clear) that long before the monitor trips; 0 trips on the first bad sample.
safety:
  ros__parameters:
    geometry_file: geometry.yaml      # hard stops, stroke and supply are checked against it

    # Streams watched (each is also its node's heartbeat) and their watchdog timeouts [s], in the
    # clock the node runs on (sim time in lockstep, system time in realtime): a stream is stale
    # once its newest stamp is that old. cylinder_states
    # must be watched; an unwatched stream is not subscribed and its monitors are disabled.
    watched_streams: [cylinder_states, kinematic_state, controller_status, gait_phase]
    watchdog_timeout_s: [0.02, 0.02, 0.02, 0.02]
    watchdog_check_period_s: 0.004    # realtime: wall timer that catches a stream stopping entirely
                                      # (in sim time the ages are checked on every /clock tick)
    arm_wall_timeout_s: 1.0           # arming also needs every stream seen within this wall time
    # Realtime deadlines: the command answering plant sample k is due before the plant steps k + 1;
    # the plant counts the cycles in a row it stepped without it (CylinderStates.missed_cycles).
    # The run is how many of the newest samples had no answer when the plant took the next (a loop
    # one cycle late throughout has a run of 1). 10 cycles = 20 ms, the controller watchdog's
    # timeout: a stopped controller in realtime is named by this monitor, a stalled loop too.
    # Measured on an idle 2-core VM: runs up to 8 in 4 s (another day, the same VM: 10-60,
    # issue 13). Lockstep: 0 unless the controller is silent for the plant's
    # lockstep_timeout_s, when each step it takes with the valves closed counts.
    missed_cycles_max: 10.0

    # Inconsistent kinematics: six PAM cylinders sense five DOF (paper, section II.A.1).
    # Normal walking (simulated subjects, potentiometer noise): up to 0.1 mm.
    redundancy_residual_max_m: 0.0005 # RMS misfit of the six lengths to the best 5-DOF pose
    redundancy_window_s: 0.01
    kinematics_invalid_window_s: 0.004  # solver reports valid=false this long

    # Abnormally high velocity (filtered task velocities of the kinematics node). About four
    # times the peaks of normal treadmill walking of the simulated subjects (0.17 m/s, 0.65 rad/s).
    pelvis_velocity_limit: [0.6, 0.6, 0.6, 2.5, 2.0]   # x, y, z [m/s], rotation, obliquity [rad/s]
    pogo_velocity_limit: [8.0, 0.8, 8.0, 0.8]          # left hip [rad/s], left knee cyl [m/s], right ...
    overspeed_window_s: 0.01

    # Large force-tracking error |desired - measured| net cylinder force, while controlling.
    # Normal: mostly under 6 N in replay, up to 47 N for tens of ms while the chambers fill at
    # arming, and (once in 10 minutes of replay) 30 N for a quarter of a second. A valve stuck
    # open to supply leaves 30-50 N (POGO 30 N) that does not go away.
    force_error_max_n: [25.0, 25.0, 25.0, 25.0, 25.0, 25.0, 15.0, 15.0, 15.0, 15.0]
    force_error_window_s: 1.0

    # Hard-stop limits (paper: +-40 deg rotation, +-15 deg obliquity, adjustable). Must not
    # exceed the mechanical stops of geometry.yaml, or the monitor could never trip.
    rotation_limit_rad: 0.6981
    obliquity_limit_rad: 0.2618
    hard_stop_window_s: 0.004

    # Pressures, absolute [Pa]. The chamber range must contain atmosphere and the supply.
    chamber_pressure_min_pa: 20000.0
    chamber_pressure_max_pa: 600000.0
    supply_pressure_min_pa: 300000.0
    supply_pressure_max_pa: 450000.0
    pressure_window_s: 0.01

    # Potentiometer range: the stroke of geometry.yaml widened by this margin (sensor fault).
    cylinder_length_margin_m: 0.005
    cylinder_length_window_s: 0.004

    # The plant must follow the vent command: vented while armed (after the re-arm answer), or
    # not vented while the vent is commanded, for longer than this is a fault [s].
    plant_vent_grace_s: 0.1

    # A reset is refused until every fault condition has been clear this long [s] (an
    # oscillating over-speed still "holds" between its peaks).
    reset_clear_s: 0.2

    diagnostics_period_s: 0.5         # /diagnostics and fault_active refresh (wall clock)
    # A limit monitor (speeds, force error, stops, redundancy) whose value reached this fraction
    # of its limit within the last diagnostics period is WARN there ("pelvis_overspeed: |y|
    # reached 0.51 m/s, 85 % of the 0.6 m/s limit"), with a log line: before the vent, the
    # operator can lower the amplitude or the speed. Read-only.
    diagnostics_warn_ratio: 0.8
