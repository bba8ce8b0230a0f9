# Simulated plant (pam_pogo_sim plant): MuJoCo model of PAM + POGO + the walker, pneumatics,
# sensors. Every value is validated at start-up and when set at run time (rejected with a reason).
plant:
  ros__parameters:
    lockstep: true                     # read-only; pam-pogo up sets it from the graph's time_mode
    geometry_file: geometry.yaml       # read-only: the one geometry (and pneumatics)
    emg_file: emg.yaml                 # read-only: simulated surface EMG on /pam/emg ('' : none)
    belt_piece_kg: 2.4                 # read-only: belt piece; + 6 x 0.6 kg of rods = 6 kg moving mass
    subject_file: subjects/SCI2.yaml   # who walks (Table II); settable: a new person steps on
    seed: 0                            # one random generator for walker and sensors
    walker.cadence_scale: 1.0          # multiplies the natural cadence (replay tests: +-15 %)
    walker.trainer_assist: 0.0         # trainer assistance [0..1] (protocol raises it in B and E)
    walker.trainer_at_pelvis: true     # a trainer holds the pelvis too (false: the legs only, PAM in their place)
    walker.scenario_file: ''           # fatigue/trips (scenarios/*.yaml), clock from when set ('': none)
    walker.lateral_balance: impedance  # read-only: how people balance sideways (impedance | foot_placement | hip_and_foot, walker.py)
    robot_attached: true               # PAM belt on the walker (false: condition A)
    pogo_attached: false               # POGO braces on the legs (conditions E, F)
    footswitch_glitch_rate_hz: 0.05    # spurious toggles and missed strikes [1/s]
    length_noise_sd_m: 5.0e-5          # potentiometer noise (12-bit ADC over the stroke)
    pressure_noise_sd_pa: 300.0        # transducer noise (12-bit ADC over 0-700 kPa absolute)
    length_adc_bits: 12
    pressure_adc_bits: 12
    pressure_sensor_full_scale_pa: 700000.0
    # Wall time the controller (step with closed valves) or the safety node (vent, armed) may
    # be silent in lockstep before it counts as dead. Long enough that a slow (not dead) node
    # on a loaded machine never makes a lockstep run depend on the wall clock: with one of the
    # two cores kept busy, live nodes were measured silent for 1.4 s (0.5 s vented a protocol).
    # What it costs when a node does die: measured below (ARCHITECTURE.md "Time").
    lockstep_timeout_s: 3.0            # the controller silent: step with the valves closed
    lockstep_heartbeat_timeout_s: 3.0  # no safety heartbeat for the next step: vent (armed)
    deadman_timeout_s: 0.02            # plant clock: vent when the safety heartbeat is older (once armed)
    lockstep_heartbeat_lag_steps: 0    # lockstep, armed: step k waits for the safety heartbeat of step k - this
