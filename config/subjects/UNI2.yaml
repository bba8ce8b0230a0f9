# Simulated subject UNI2 of Aoyagi et al. 2007. Identity data from Table II (sex, age, BW, BWS, treadmill speed);
# gait-model values (impairment, cadence, variability, reaction, pattern) are chosen to match the
# paper's descriptions (Fig. 3: each person has a unique pattern; sections I, IV, V), not measured.
# Units SI (m, rad, N, s). Pattern: q(t) = offset + sum amplitude cos(2 pi n t + phase_rad), t in
# cycles: for the pelvis t = phi (0 at the lateral minimum), for the legs t = the leg's own cycle
# (0 at its heel strike; right at right_heel_strike_phase, left half a cycle later).
id: UNI2
sex: F
age: 30
body_weight_n: 652.0
bws_fraction: 0.50
treadmill_speed_mps: 0.89
asia: "n/a"
lower_limb_motor_score: null   # unimpaired
impairment: 0.00           # 0 unimpaired .. 1 no voluntary strength; unimpaired
natural_cadence_hz: 0.90   # stride frequency at this treadmill speed and BWS
cadence_variability: 0.018  # SD of the stride frequency from cycle to cycle [fraction]
amplitude_variability: 0.04  # SD of each axis amplitude from cycle to cycle [fraction]
reaction_gain: 0.08          # cadence gain per unit perceived perturbation (quicker, shorter steps)
phase_coupling_hz: 0.12      # pull of the body's actual phase on the walker's own (entrainment)
right_heel_strike_phase: 0.76  # lateral minimum follows right heel strike by 24 % (Fig. 6)
stance_fraction: 0.60
pattern:
  x:         {offset: 0.0, harmonics: [{n: 2, amplitude: 0.0120, phase_rad: 1.050}]}
  y:         {offset: 0.0, harmonics: [{n: 1, amplitude: 0.0340, phase_rad: 3.142}, {n: 2, amplitude: 0.0007, phase_rad: 0.700}, {n: 3, amplitude: 0.0020, phase_rad: 3.292}]}
  z:         {offset: 0.0, harmonics: [{n: 2, amplitude: 0.0140, phase_rad: -0.540}]}
  rotation:  {offset: 0.0, harmonics: [{n: 1, amplitude: 0.0873, phase_rad: 1.616}, {n: 3, amplitude: 0.0070, phase_rad: 0.300}]}
  obliquity: {offset: 0.0, harmonics: [{n: 1, amplitude: 0.0785, phase_rad: 2.887}, {n: 2, amplitude: 0.0157, phase_rad: 1.300}]}
  tilt:      {offset: 0.0, harmonics: [{n: 2, amplitude: 0.0288, phase_rad: 0.000}]}
  hip:       {offset: 0.1956, harmonics: [{n: 1, amplitude: 0.2773, phase_rad: 0.370}, {n: 2, amplitude: 0.0502, phase_rad: 2.513}, {n: 3, amplitude: 0.0086, phase_rad: 0.515}]}
  knee:      {offset: 0.3798, harmonics: [{n: 1, amplitude: 0.3045, phase_rad: 1.804}, {n: 2, amplitude: 0.1946, phase_rad: -2.577}, {n: 3, amplitude: 0.0365, phase_rad: -2.096}, {n: 4, amplitude: 0.0180, phase_rad: 0.817}]}
  abduction: {offset: 0.0, harmonics: [{n: 1, amplitude: 0.0300, phase_rad: -1.110}]}
