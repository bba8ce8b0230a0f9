# Simulated subject SCI5 of Aoyagi et al. 2007. Identity data from Table II (sex, age, BW, BWS, treadmill speed), Table III (ASIA, motor score);
# gait-model values (impairment, cadence, variability, reaction, pattern) are chosen to match the
# paper's descriptions (Fig. 3: each person has a unique pattern; sections I, IV, V), not measured.
# Units SI (m, rad, N, s). Pattern: q(t) = offset + sum amplitude cos(2 pi n t + phase_rad), t in
# cycles: for the pelvis t = phi (0 at the lateral minimum), for the legs t = the leg's own cycle
# (0 at its heel strike; right at right_heel_strike_phase, left half a cycle later).
id: SCI5
sex: M
age: 61
body_weight_n: 784.0
bws_fraction: 0.23
treadmill_speed_mps: 0.89
asia: "D"
lower_limb_motor_score: [24, 19]   # Table III, lower-limb motor score R/L (of 25 each)
impairment: 0.30           # 0 unimpaired .. 1 no voluntary strength; ASIA D: about 1 - LEMS/50 (LEMS n/a for SCI3: total motor score 77/100, age 54), rounded up because trainers assisted in backdrive
natural_cadence_hz: 0.86   # stride frequency at this treadmill speed and BWS
cadence_variability: 0.035  # SD of the stride frequency from cycle to cycle [fraction]
amplitude_variability: 0.08  # SD of each axis amplitude from cycle to cycle [fraction]
reaction_gain: 0.06          # cadence gain per unit perceived perturbation (quicker, shorter steps)
phase_coupling_hz: 0.20      # pull of the body's actual phase on the walker's own (entrainment)
right_heel_strike_phase: 0.75  # lateral minimum follows right heel strike by 25 % (Fig. 6)
stance_fraction: 0.60
pattern:
  x:         {offset: 0.0, harmonics: [{n: 2, amplitude: 0.0120, phase_rad: 1.000}]}
  y:         {offset: 0.0, harmonics: [{n: 1, amplitude: 0.0300, phase_rad: 3.142}, {n: 2, amplitude: 0.0018, phase_rad: 0.600}, {n: 3, amplitude: 0.0030, phase_rad: 3.242}]}
  z:         {offset: 0.0, harmonics: [{n: 2, amplitude: 0.0150, phase_rad: -0.570}]}
  rotation:  {offset: 0.0, harmonics: [{n: 1, amplitude: 0.1396, phase_rad: 1.601}, {n: 3, amplitude: 0.0112, phase_rad: 0.200}]}
  obliquity: {offset: 0.0, harmonics: [{n: 1, amplitude: 0.0873, phase_rad: 2.867}, {n: 2, amplitude: 0.0175, phase_rad: 1.200}]}
  tilt:      {offset: 0.0, harmonics: [{n: 2, amplitude: 0.0279, phase_rad: -0.100}]}
  hip:       {offset: 0.1926, harmonics: [{n: 1, amplitude: 0.2627, phase_rad: 0.370}, {n: 2, amplitude: 0.0475, phase_rad: 2.513}, {n: 3, amplitude: 0.0082, phase_rad: 0.515}]}
  knee:      {offset: 0.3281, harmonics: [{n: 1, amplitude: 0.2564, phase_rad: 1.804}, {n: 2, amplitude: 0.1638, phase_rad: -2.577}, {n: 3, amplitude: 0.0307, phase_rad: -2.096}, {n: 4, amplitude: 0.0151, phase_rad: 0.817}]}
  abduction: {offset: 0.0, harmonics: [{n: 1, amplitude: 0.0300, phase_rad: -1.140}]}
