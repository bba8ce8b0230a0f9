# 10-DOF human model of Wang, Bobrow & Reinkensmeyer 2005 (J. Biomech. Eng. 127:672), section 2.1.
# Frames are the paper's (Fig. 2): x forward, y UP, z lateral toward the swing (right) side.
# The stance (left) hip is the model's root: it translates (q1-q3, prescribed from normative data)
# and rotates about y (q4, swivel) then x (q5, lateral tilt), both driven by the robot. The head,
# arms, trunk and pelvis (HAT) are one rigid body. The swing (right) hip is a ball joint of three
# hinges about x (q6, ab/adduction), y (q7, ext/internal rotation) and z (q8, ext/flexion); the
# knee (q9) and ankle (q10) are hinges about z (Table 3).
gravity_m_s2: 9.81
# Table 1, link lengths [m] of the paper's subject (1.95 m, 75 kg).
lengths_m:
  hip: 0.146          # between the two hip joint centres
  upper_leg: 0.470    # hip to knee
  lower_leg: 0.489    # knee to ankle
  foot: 0.079         # ankle to sole, standing
  toe: 0.175          # ankle to toes, horizontal
  heel: 0.069         # ankle to heel, horizontal
# Table 2, segment masses [kg], principal inertias about the centre of mass [kg m^2] (diagonal of
# the table's matrices, segment axes = the frames above) and centres of mass [m] in the segment's
# joint frame (HAT: from the stance hip; legs: from the proximal joint). Regression estimates of
# the paper's ref. [18] (Zatsiorsky & Seluyanov 1985). The HAT lateral offset is 0 as printed.
segments:
  hat:
    mass_kg: 46.0704
    inertia_kg_m2: [3.2288, 0.7783, 2.7573]
    com_m: [-0.0009, 0.3600, 0.0]
  upper_leg:
    mass_kg: 9.5368
    inertia_kg_m2: [0.1574, 0.0353, 0.1535]
    com_m: [-0.0240, -0.1700, 0.0070]
  lower_leg:
    mass_kg: 3.5586
    inertia_kg_m2: [0.0638, 0.0055, 0.0624]
    com_m: [-0.0050, -0.2073, 0.0190]
  foot:
    mass_kg: 1.4373
    inertia_kg_m2: [0.0028, 0.0088, 0.0070]
    com_m: [0.0440, -0.0394, 0.0090]
# The HAT option of the paper's discussion (section 4: a "sacral-pelvic" joint and a pelvic
# segment 80-90 % lighter than the HAT), used by a case with `hat: lumbar`: the pelvis alone is
# de Leva's (1996, J. Biomech. 29:1223) lower trunk, omphalion to the hip joint centres, 11.17 %
# of body mass (75 kg: 8.38 kg, 82 % lighter than the HAT), its length 145.7 mm scaled to this
# subject's 1.95 m stature (x 1.95/1.741: 0.163 m), centre of mass 38.85 % of the length above
# the hips, radii of gyration 61.5 / 58.7 / 55.1 % of the length (x / y / z). The lumbar joint
# sits at the segment's top on the midline, a little above L5/S1 so that the mass partition
# stays de Leva's. The upper trunk is the rest of Table 2's HAT (model.py, split_hat).
# trunk: how the person's lumbar muscles move the trunk as the pelvis tilts (model.py):
# still (its centre of mass keeps its lateral place; the paper's argument) or upright.
lumbar:
  trunk: still
  joint_m: [0.0, 0.163, 0.073]
  pelvis:
    mass_kg: 8.38
    inertia_kg_m2: [0.0842, 0.0767, 0.0676]
    com_m: [-0.0009, 0.063, 0.073]
# Passive soft-tissue torques of the swing leg, eqs. (1)-(6): tau_m = sum_k c_k q^k [N m], q in
# rad, coefficients in ascending powers; joint bounds (the parentheses of eqs. (1)-(5)) [deg].
passive:
  q6_hip_abduction_adduction:
    coefficients: [-0.0542, -0.8266, -6.0205, -29.0271]          # eq. (2)
    bounds_deg: [-50.0, 30.0]
  q7_hip_external_internal_rotation:
    coefficients: [-0.6837, -0.7621, 0.9772, -2.2620]            # eq. (1)
    bounds_deg: [-60.0, 60.0]
  q8_hip_extension_flexion:
    coefficients: [1.0863, 1.5721, 6.3488, -23.0405]             # eq. (3)
    bounds_deg: [-35.0, 70.0]
  q9_knee_flexion_extension:
    coefficients: [-24.9343, -53.1584, -37.5211, -9.8685]        # eq. (4)
    bounds_deg: [-140.0, 0.0]
  q10_ankle_plantar_dorsal_flexion:
    coefficients: [0.1305, -3.9956, 1.5596, -4.7881, 2.4229, 6.2372, -5.6802, -19.5304]  # eqs. (5)-(6)
    bounds_deg: [-52.0, 46.0]
# The C2-smooth limit spring-damper of eqs. (7)-(8): beyond a bound, tau_sd = -beta (k d + c qdot)
# with d the distance past the bound and beta a quintic ramp from 0 to 1 over ramp_rad.
limit:
  stiffness_n_m_per_rad: 1.0e4
  damping_n_m_s_per_rad: 5.0e2
  ramp_rad: 0.1
