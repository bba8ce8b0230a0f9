# Simulated subject SCI1 of Aoyagi et al. 2007. Identity data from Table II (sex, age, BW, BWS, treadmill speed), Table III (ASIA, motor score);
# gait-model values (impairment, cadence, variability, reaction, pattern) are chosen to match the
# paper's descriptions (Fig. 3: each person has a unique pattern; sections I, IV, V), not measured.
# Units SI (m, rad, N, s). Pattern: q(t) = offset + sum amplitude cos(2 pi n t + phase_rad), t in
# cycles: for the pelvis t = phi (0 at the lateral minimum), for the legs t = the leg's own cycle
# (0 at its heel strike; right at right_heel_strike_phase, left half a cycle later).
id: SCI1
sex: M
age: 23
body_weight_n: 604.0
bws_fraction: 0.65
treadmill_speed_mps: 0.89
asia: "C"
lower_limb_motor_score: [0, 3]   # Table III, lower-limb motor score R/L (of 25 each)
impairment: 0.90           # 0 unimpaired .. 1 no voluntary strength; ASIA C, LEMS 3/50: very weak; trainers needed to make the taught pattern consistent
natural_cadence_hz: 0.80   # stride frequency at this treadmill speed and BWS
cadence_variability: 0.050  # SD of the stride frequency from cycle to cycle [fraction]
amplitude_variability: 0.12  # SD of each axis amplitude from cycle to cycle [fraction]
reaction_gain: 0.05          # cadence gain per unit perceived perturbation (quicker, shorter steps)
phase_coupling_hz: 0.75      # pull of the body's actual phase on the walker's own (entrainment)
right_heel_strike_phase: 0.70  # lateral minimum follows right heel strike by 30 % (Fig. 6)
stance_fraction: 0.60
pattern:
  x:         {offset: 0.0, harmonics: [{n: 2, amplitude: 0.0100, phase_rad: 1.150}]}
  y:         {offset: 0.0, harmonics: [{n: 1, amplitude: 0.0220, phase_rad: 3.142}, {n: 2, amplitude: 0.0018, phase_rad: 0.900}, {n: 3, amplitude: 0.0011, phase_rad: 3.392}]}
  z:         {offset: 0.0, harmonics: [{n: 2, amplitude: 0.0080, phase_rad: -0.480}]}
  rotation:  {offset: 0.0, harmonics: [{n: 1, amplitude: 0.0698, phase_rad: 1.646}, {n: 3, amplitude: 0.0056, phase_rad: 0.500}]}
  obliquity: {offset: 0.0, harmonics: [{n: 1, amplitude: 0.0436, phase_rad: 2.927}, {n: 2, amplitude: 0.0087, phase_rad: 1.500}]}
  tilt:      {offset: 0.0, harmonics: [{n: 2, amplitude: 0.0305, phase_rad: 0.200}]}
  hip:       {offset: 0.1838, harmonics: [{n: 1, amplitude: 0.2189, phase_rad: 0.370}, {n: 2, amplitude: 0.0396, phase_rad: 2.513}, {n: 3, amplitude: 0.0068, phase_rad: 0.515}]}
  knee:      {offset: 0.2937, harmonics: [{n: 1, amplitude: 0.2244, phase_rad: 1.804}, {n: 2, amplitude: 0.1434, phase_rad: -2.577}, {n: 3, amplitude: 0.0269, phase_rad: -2.096}, {n: 4, amplitude: 0.0132, phase_rad: 0.817}]}
  abduction: {offset: 0.0, harmonics: [{n: 1, amplitude: 0.0300, phase_rad: -1.050}]}
