# Potentiometer lengths and chamber pressures of every cylinder, sampled together at 500 Hz.
# This is the hardware contract: a hardware driver publishes exactly this message.
# Cylinder order (10): PAM left tripod 0..2, PAM right tripod 3..5,
#   POGO left hip 6, POGO left knee 7, POGO right hip 8, POGO right knee 9.
std_msgs/Header header        # stamp: sample time (sim time in lockstep); frame_id: "pam_base"
uint64 step                   # plant step index of this sample; the valve command it causes echoes it
float64[10] length_m          # cylinder length between its two joint centres [m]
float64[10] pressure_a_pa     # cap-side (extending) chamber pressure, absolute [Pa]
float64[10] pressure_b_pa     # rod-side (retracting) chamber pressure, absolute [Pa]
float64 supply_pressure_pa    # supply pressure, absolute [Pa]
bool vented                   # true while the relief valves hold every chamber open to atmosphere
uint32 missed_cycles          # cycles in a row, up to this sample, the plant stepped without their valve command
                              # (realtime: the command answering sample k is due before step k + 1; 0 in lockstep,
                              # where the plant waits for it)
