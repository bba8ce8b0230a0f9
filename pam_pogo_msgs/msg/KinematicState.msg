# Task-space state of PAM and POGO solved from the cylinder lengths, with forces from pressures.
# Task axis order (9): 0 x forward [m], 1 y lateral, left positive [m], 2 z up [m],
#   3 pelvic rotation theta [rad], 4 obliquity phi [rad], 5 left hip angle [rad],
#   6 left knee cylinder length [m], 7 right hip angle [rad], 8 right knee cylinder length [m].
# Pelvic tilt is passive and not observable from the cylinders (as in the paper); it is not here.
std_msgs/Header header        # stamp: stamp of the CylinderStates it was solved from
uint64 step                   # CylinderStates.step it was solved from
float64[9] position           # task position [m or rad]
float64[9] velocity           # filtered numerical derivative of position [m/s or rad/s]
float64[9] task_force         # generalized force of the measured cylinder forces, J^T f [N or N*m]
float64[10] cylinder_length_m       # measured lengths [m]
float64[10] cylinder_velocity_mps   # filtered numerical derivative of the lengths [m/s]
float64[10] cylinder_force_n        # net piston force from chamber pressures, positive extends [N]
float64[90] length_jacobian   # d length_i / d position_j, 10 x 9 row-major [m/m or m/rad]
float64 redundancy_residual_m # RMS misfit of the six PAM lengths to the best 5-DOF pose [m]
bool redundancy_ok            # residual within the configured bound
bool valid                    # solver converged on finite input; when false position holds the last good value
# The chamber state of the same CylinderStates sample, forwarded so the force controller needs this
# one message per step (held at the last good values, like position, when valid is false):
float64[10] pressure_a_pa     # cap-side chamber pressures, absolute [Pa]
float64[10] pressure_b_pa     # rod-side chamber pressures, absolute [Pa]
float64 supply_pressure_pa    # supply pressure, absolute [Pa]
bool vented                   # CylinderStates.vented of that sample (relief valves open)
