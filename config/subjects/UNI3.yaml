# Simulated subject UNI3 of Aoyagi et al. 2007. Identity data from Table II (sex, age, BW, BWS, treadmill speed);
# gait-model values (impairment, cadence, variability, reaction, pattern) are chosen to match the
# paper's descriptions (Fig. 3: each person has a unique pattern; sections I, IV, V), not measured.
# Units SI (m, rad, N, s). Pattern: q(t) = offset + sum amplitude cos(2 pi n t + phase_rad), t in
# cycles: for the pelvis t = phi (0 at the lateral minimum), for the legs t = the leg's own cycle
# (0 at its heel strike; right at right_heel_strike_phase, left half a cycle later).
id: UNI3
sex: F
age: 27
body_weight_n: 553.0
bws_fraction: 0.50
treadmill_speed_mps: 0.89
asia: "n/a"
lower_limb_motor_score: null   # unimpaired
impairment: 0.00           # 0 unimpaired .. 1 no voluntary strength; unimpaired
natural_cadence_hz: 0.93   # stride frequency at this treadmill speed and BWS
cadence_variability: 0.020  # SD of the stride frequency from cycle to cycle [fraction]
amplitude_variability: 0.05  # SD of each axis amplitude from cycle to cycle [fraction]
reaction_gain: 0.07          # cadence gain per unit perceived perturbation (quicker, shorter steps)
phase_coupling_hz: 0.12      # pull of the body's actual phase on the walker's own (entrainment)
right_heel_strike_phase: 0.74  # lateral minimum follows right heel strike by 26 % (Fig. 6)
stance_fraction: 0.60
pattern:
  x:         {offset: 0.0, harmonics: [{n: 2, amplitude: 0.0160, phase_rad: 0.800}]}
  y:         {offset: 0.0, harmonics: [{n: 1, amplitude: 0.0280, phase_rad: 3.142}, {n: 2, amplitude: 0.0000, phase_rad: 0.200}, {n: 3, amplitude: 0.0034, phase_rad: 3.042}]}
  z:         {offset: 0.0, harmonics: [{n: 2, amplitude: 0.0130, phase_rad: -0.690}]}
  rotation:  {offset: 0.0, harmonics: [{n: 1, amplitude: 0.1222, phase_rad: 1.541}, {n: 3, amplitude: 0.0098, phase_rad: -0.200}]}
  obliquity: {offset: 0.0, harmonics: [{n: 1, amplitude: 0.0611, phase_rad: 2.787}, {n: 2, amplitude: 0.0122, phase_rad: 0.800}]}
  tilt:      {offset: 0.0, harmonics: [{n: 2, amplitude: 0.0244, phase_rad: -0.500}]}
  hip:       {offset: 0.2015, harmonics: [{n: 1, amplitude: 0.3065, phase_rad: 0.370}, {n: 2, amplitude: 0.0554, phase_rad: 2.513}, {n: 3, amplitude: 0.0096, phase_rad: 0.515}]}
  knee:      {offset: 0.3971, harmonics: [{n: 1, amplitude: 0.3205, phase_rad: 1.804}, {n: 2, amplitude: 0.2048, phase_rad: -2.577}, {n: 3, amplitude: 0.0384, phase_rad: -2.096}, {n: 4, amplitude: 0.0189, phase_rad: 0.817}]}
  abduction: {offset: 0.0, harmonics: [{n: 1, amplitude: 0.0300, phase_rad: -1.260}]}
