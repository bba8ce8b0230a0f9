# Geometry and pneumatic hardware of PAM and POGO. The single source shared by the plant
# (MuJoCo model), the kinematics solver and the controller: nothing else holds a copy.
# Frames (REP 103): pam_base is fixed to the treadmill frame, x forward, y left, z up, with its
# origin at the midpoint of the two belt ball joints in the neutral standing pose. The pelvis
# frame has the same origin on the belt; its orientation is Rz(rotation) Rx(obliquity) Ry(tilt).
# Tilt rotates about the line through the two ball joints, so the cylinders cannot sense it.
pam:
  belt_width_m: 0.40              # distance between the two belt ball joints (width-adjustable belt)
  # Universal-joint centres of the three cylinders of the LEFT tripod on the pillar, in pam_base [m].
  # The right tripod is the mirror image (y -> -y). Chosen so that at the neutral pose every
  # cylinder sits at mid-stroke (0.60 m) and the tripod spans forward, lateral and vertical forces.
  left_base_points_m:
    - [-0.545, 0.200, 0.255]      # upper rear cylinder
    - [-0.515, 0.380, -0.255]     # lower rear cylinder
    - [-0.240, 0.750, 0.000]      # lateral cylinder
  cylinder:
    bore_m: 0.03175               # 1.25 in bore
    rod_m: 0.0127                 # 0.5 in rod
    stroke_m: 0.30
    min_length_m: 0.45            # joint-to-joint length fully retracted
    dead_volume_m3: 1.5e-5        # per chamber: ports, hoses, end caps
    friction_n: 6.0               # Coulomb seal friction
    viscous_n_s_per_m: 40.0       # viscous seal friction
    moving_mass_kg: 0.6           # rod, piston and linkage, lumped on the belt
  hard_stops:
    rotation_rad: 0.6981          # +-40 deg (adjustable hard-stop pendulum)
    obliquity_rad: 0.2618         # +-15 deg
pogo:
  # Left leg, in the pelvis frame; the right leg mirrors it (y -> -y). Hip: passive abduction
  # hinge (x axis) then actuated flexion hinge (flexion positive forward). Knee: flexion positive.
  hip_joint_m: [0.10, 0.09, -0.08]
  thigh_length_m: 0.45
  shank_length_m: 0.45
  hip_abduction_range_rad: [-0.25, 0.25]
  hip_flexion_range_rad: [-0.45, 0.75]
  knee_flexion_range_rad: [0.0, 1.30]
  # Cylinder mounts as (forward, down-negative z) offsets in the sagittal plane of the leg [m].
  hip_cylinder_parent_m: [0.10, 0.12]    # on the orthosis frame that swings with abduction, from the hip joint
  hip_cylinder_child_m: [0.05, -0.25]    # on the thigh, from the hip joint
  knee_cylinder_parent_m: [-0.06, -0.10] # on the thigh, from the hip joint
  knee_cylinder_child_m: [-0.05, -0.15]  # on the shank, from the knee joint
  cylinder:
    bore_m: 0.0254                # 1 in bore
    rod_m: 0.0079                 # 5/16 in rod
    stroke_m: 0.26
    min_length_m: 0.27
    dead_volume_m3: 8.0e-6
    friction_n: 3.0
    viscous_n_s_per_m: 20.0
pneumatics:
  supply_pressure_gauge_pa: 300000.0   # 300 kPa (44 psi), the paper's supply
  atmosphere_pa: 101325.0
  temperature_k: 293.15
  gamma: 1.4                      # ratio of specific heats of air (adiabatic chambers)
  gas_constant_j_per_kg_k: 287.05
  discharge_coefficient: 0.8
  valve_orifice_area_m2: 1.0e-5   # full-open servovalve orifice (about 3.6 mm diameter)
  vent_orifice_area_m2: 1.5e-4    # relief (dump) valve, about 14 mm effective: a full chamber reaches
                                  # atmosphere within 5 steps (10 ms) at any piston position
  valve_time_constant_s: 0.002    # spool first-order lag
