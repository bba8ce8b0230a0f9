# Simulated surface EMG (pam_pogo_core/emg.py): the twelve channels of Aoyagi et al. 2007,
# section III (soleus SL, medial gastrocnemius MG, tibialis anterior TA, medial hamstrings MH,
# vastus lateralis VL, rectus femoris RF, both legs, 1 kHz). Population constants, not fitted to
# any subject or finding.
sample_rate_hz: 1000.0
# Timing: each muscle's on-periods in normal walking, as fractions of the cycle from the same
# leg's heel strike (Winter 1991, "The biomechanics and motor control of human gait", and
# Perry 1992, "Gait analysis", EMG timing charts): periodic Gaussian windows [centre, SD].
timing:
  SL: [[0.40, 0.10]]                       # mid to late stance, 10-50 %
  MG: [[0.42, 0.09]]                       # late stance, 15-50 %
  TA: [[0.03, 0.04], [0.72, 0.12]]         # heel strike (eccentric), swing (foot clearance)
  MH: [[0.93, 0.06], [0.03, 0.04]]         # late swing (decelerating the shank), early stance
  VL: [[0.07, 0.06], [0.97, 0.02]]         # loading response, terminal swing
  RF: [[0.07, 0.05], [0.58, 0.05]]         # loading response, around toe-off
# Which joint torque each muscle produces (agonist) and how much of it: [joint, sign, share];
# sign +1: the muscle makes the positive torque (hip flexion, knee flexion, ankle plantar-
# flexion; the walker's and MuJoCo's conventions). The opposite torque activates it too, by
# the antagonist co-contraction fraction below.
torques:
  SL: [[ankle, 1, 1.0]]
  MG: [[ankle, 1, 0.7], [knee, 1, 0.3]]
  TA: [[ankle, -1, 1.0]]
  MH: [[hip, -1, 0.6], [knee, 1, 0.4]]
  VL: [[knee, -1, 1.0]]
  RF: [[knee, -1, 0.5], [hip, 1, 0.5]]
cocontraction: 0.15
# Torque at which a muscle group is fully active [N m per N of body weight], [positive torque,
# negative torque] (an unimpaired adult's maximal voluntary torques, about 70 N m at hip and
# knee, 110 N m plantarflexion and 35 N m dorsiflexion for 700 N: dorsiflexors are the weak
# group).
full_activation_torque_m: {hip: [0.10, 0.10], knee: [0.08, 0.08], ankle: [0.16, 0.05]}
# The walker model has no ankle: the person's ankle torque is the normative ankle moment of
# walking carried by the unloaded weight, (1 - BWS) * weight * lever * P(phase), times the
# person's strength; P: periodic Gaussian bumps [centre, SD, height], plantarflexion positive
# (Winter 1991: push-off peak near 45-50 % of the cycle; dorsiflexor moments at heel strike
# and, holding the foot up, in swing).
ankle_moment_lever_m: 0.14
ankle_moment_profile: [[0.46, 0.08, 1.0], [0.03, 0.03, -0.15], [0.72, 0.12, -0.15]]
# The signal: band-limited noise modulated by the activation (the usual surface-EMG model),
# plus electrode noise and mains hum, volts at the electrode.
full_activation_rms_v: 0.001           # 1 mV RMS at full activation
band_hz: [20.0, 450.0]                 # surface EMG band (2nd-order Butterworth band-pass)
electrode_noise_rms_v: 5.0e-6
mains_hz: 50.0
mains_rms_v: 1.0e-5
