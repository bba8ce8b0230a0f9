# The full workcell graph for `pam-pogo up` (and the protocol runner): one process per node.
ros_domain_id: 42               # DDS domain of this workcell
discovery_range: LOCALHOST      # reachable from this host only; SUBNET opens it to the network
time_mode: lockstep             # lockstep (plant steps when the command arrives, /clock) or realtime
nodes:
  plant:
    package: pam_pogo_sim
    executable: plant
    params: [plant.yaml]
  kinematics:
    package: pam_pogo_control
    executable: kinematics
    params: [kinematics.yaml]
  controller:
    package: pam_pogo_control
    executable: controller
    params: [controller.yaml]
  replay:
    package: pam_pogo_control
    executable: replay
    params: [replay.yaml]
  safety:
    package: pam_pogo_safety
    executable: safety
    params: [safety.yaml]
  recorder:
    package: pam_pogo_control
    executable: recorder
    params: [recorder.yaml]
