# Simulated subject SCI3 of Aoyagi et al. 2007. Identity data from Table II (sex, age, BW, BWS, treadmill speed), Table III (ASIA, motor score);
# gait-model values (impairment, cadence, variability, reaction, pattern) are chosen to match the
# paper's descriptions (Fig. 3: each person has a unique pattern; sections I, IV, V), not measured.
# Units SI (m, rad, N, s). Pattern: q(t) = offset + sum amplitude cos(2 pi n t + phase_rad), t in
# cycles: for the pelvis t = phi (0 at the lateral minimum), for the legs t = the leg's own cycle
# (0 at its heel strike; right at right_heel_strike_phase, left half a cycle later).
id: SCI3
sex: F
age: 54
body_weight_n: 460.0
bws_fraction: 0.29
treadmill_speed_mps: 0.89
asia: "D"
lower_limb_motor_score: null   # Table III: n/a
impairment: 0.40           # 0 unimpaired .. 1 no voluntary strength; ASIA D: about 1 - LEMS/50 (LEMS n/a for SCI3: total motor score 77/100, age 54), rounded up because trainers assisted in backdrive
natural_cadence_hz: 0.88   # stride frequency at this treadmill speed and BWS
cadence_variability: 0.040  # SD of the stride frequency from cycle to cycle [fraction]
amplitude_variability: 0.09  # SD of each axis amplitude from cycle to cycle [fraction]
reaction_gain: 0.09          # cadence gain per unit perceived perturbation (quicker, shorter steps)
phase_coupling_hz: 0.25      # pull of the body's actual phase on the walker's own (entrainment)
right_heel_strike_phase: 0.73  # lateral minimum follows right heel strike by 27 % (Fig. 6)
stance_fraction: 0.60
pattern:
  x:         {offset: 0.0, harmonics: [{n: 2, amplitude: 0.0110, phase_rad: 1.200}]}
  y:         {offset: 0.0, harmonics: [{n: 1, amplitude: 0.0260, phase_rad: 3.142}, {n: 2, amplitude: 0.0008, phase_rad: 1.000}, {n: 3, amplitude: 0.0039, phase_rad: 3.442}]}
  z:         {offset: 0.0, harmonics: [{n: 2, amplitude: 0.0170, phase_rad: -0.450}]}
  rotation:  {offset: 0.0, harmonics: [{n: 1, amplitude: 0.0960, phase_rad: 1.661}, {n: 3, amplitude: 0.0077, phase_rad: 0.600}]}
  obliquity: {offset: 0.0, harmonics: [{n: 1, amplitude: 0.0524, phase_rad: 2.947}, {n: 2, amplitude: 0.0105, phase_rad: 1.600}]}
  tilt:      {offset: 0.0, harmonics: [{n: 2, amplitude: 0.0314, phase_rad: 0.300}]}
  hip:       {offset: 0.1897, harmonics: [{n: 1, amplitude: 0.2481, phase_rad: 0.370}, {n: 2, amplitude: 0.0449, phase_rad: 2.513}, {n: 3, amplitude: 0.0077, phase_rad: 0.515}]}
  knee:      {offset: 0.3281, harmonics: [{n: 1, amplitude: 0.2564, phase_rad: 1.804}, {n: 2, amplitude: 0.1638, phase_rad: -2.577}, {n: 3, amplitude: 0.0307, phase_rad: -2.096}, {n: 4, amplitude: 0.0151, phase_rad: 0.817}]}
  abduction: {offset: 0.0, harmonics: [{n: 1, amplitude: 0.0300, phase_rad: -1.020}]}
