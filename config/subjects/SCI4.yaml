# Simulated subject SCI4 of Aoyagi et al. 2007. Identity data from Table II (sex, age, BW, BWS, treadmill speed), Table III (ASIA, motor score);
# gait-model values (impairment, cadence, variability, reaction, pattern) are chosen to match the
# paper's descriptions (Fig. 3: each person has a unique pattern; sections I, IV, V), not measured.
# Units SI (m, rad, N, s). Pattern: q(t) = offset + sum amplitude cos(2 pi n t + phase_rad), t in
# cycles: for the pelvis t = phi (0 at the lateral minimum), for the legs t = the leg's own cycle
# (0 at its heel strike; right at right_heel_strike_phase, left half a cycle later).
id: SCI4
sex: F
age: 51
body_weight_n: 561.0
bws_fraction: 0.20
treadmill_speed_mps: 0.80
asia: "D"
lower_limb_motor_score: [21, 22]   # Table III, lower-limb motor score R/L (of 25 each)
impairment: 0.30           # 0 unimpaired .. 1 no voluntary strength; ASIA D: about 1 - LEMS/50 (LEMS n/a for SCI3: total motor score 77/100, age 54), rounded up because trainers assisted in backdrive
natural_cadence_hz: 0.84   # stride frequency at this treadmill speed and BWS
cadence_variability: 0.030  # SD of the stride frequency from cycle to cycle [fraction]
amplitude_variability: 0.08  # SD of each axis amplitude from cycle to cycle [fraction]
reaction_gain: 0.07          # cadence gain per unit perceived perturbation (quicker, shorter steps)
phase_coupling_hz: 0.20      # pull of the body's actual phase on the walker's own (entrainment)
right_heel_strike_phase: 0.77  # lateral minimum follows right heel strike by 23 % (Fig. 6)
stance_fraction: 0.60
pattern:
  x:         {offset: 0.0, harmonics: [{n: 2, amplitude: 0.0130, phase_rad: 0.600}]}
  y:         {offset: 0.0, harmonics: [{n: 1, amplitude: 0.0320, phase_rad: 3.142}, {n: 2, amplitude: 0.0003, phase_rad: -0.200}, {n: 3, amplitude: 0.0022, phase_rad: 2.842}]}
  z:         {offset: 0.0, harmonics: [{n: 2, amplitude: 0.0180, phase_rad: -0.810}]}
  rotation:  {offset: 0.0, harmonics: [{n: 1, amplitude: 0.0785, phase_rad: 1.481}, {n: 3, amplitude: 0.0063, phase_rad: -0.600}]}
  obliquity: {offset: 0.0, harmonics: [{n: 1, amplitude: 0.0611, phase_rad: 2.707}, {n: 2, amplitude: 0.0122, phase_rad: 0.400}]}
  tilt:      {offset: 0.0, harmonics: [{n: 2, amplitude: 0.0209, phase_rad: -0.900}]}
  hip:       {offset: 0.1897, harmonics: [{n: 1, amplitude: 0.2481, phase_rad: 0.370}, {n: 2, amplitude: 0.0449, phase_rad: 2.513}, {n: 3, amplitude: 0.0077, phase_rad: 0.515}]}
  knee:      {offset: 0.3454, harmonics: [{n: 1, amplitude: 0.2725, phase_rad: 1.804}, {n: 2, amplitude: 0.1741, phase_rad: -2.577}, {n: 3, amplitude: 0.0327, phase_rad: -2.096}, {n: 4, amplitude: 0.0161, phase_rad: 0.817}]}
  abduction: {offset: 0.0, harmonics: [{n: 1, amplitude: 0.0300, phase_rad: -1.380}]}
