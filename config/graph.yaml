# The full workcell graph for `pam-pogo up` (and the protocol runner): one process per node.
ros_domain_id: 42               # DDS domain of this workcell
discovery_range: LOCALHOST      # reachable from this host only; SUBNET opens it to the network
time_mode: lockstep             # lockstep (plant steps when the command arrives, /clock) or realtime
# realtime_priority: SCHED_FIFO priority of a node process in realtime mode only (never in
# lockstep, which runs flat out); 0 or absent: the normal scheduler. The loop's nodes preempt
# everything else (recorder, clients); safety above the loop, so it vents even if the loop
# overruns. Needs root/CAP_SYS_NICE/an rtprio limit, else the node warns and runs normally.
# Nodes are brought up (configure, then activate) in the order listed: each node's required
# inputs come from nodes above it, and the controller, which closes the loop, comes last, so the
# lockstep loop starts with every other node active and in step (pam_pogo_common.manager).
# They stop in the reverse order, one at a time, after those marked stop_first.
nodes:
  plant:
    package: pam_pogo_sim
    executable: plant
    params: [plant.yaml]
    realtime_priority: 50
  kinematics:
    package: pam_pogo_control
    executable: kinematics
    params: [kinematics.yaml]
    realtime_priority: 50
  replay:
    package: pam_pogo_control
    executable: replay
    params: [replay.yaml]
    realtime_priority: 48
  safety:
    package: pam_pogo_safety
    executable: safety
    params: [safety.yaml]
    realtime_priority: 60
  recorder:
    package: pam_pogo_control
    executable: recorder
    params: [recorder.yaml]
    stop_first: true            # its bag closes while the loop still runs as recorded
  controller:
    package: pam_pogo_control
    executable: controller
    params: [controller.yaml]
    realtime_priority: 50
