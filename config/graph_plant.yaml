# Only the simulated plant, realtime, robot vented: the walker walks on its own.
ros_domain_id: 42
discovery_range: LOCALHOST
time_mode: realtime
nodes:
  plant:
    package: pam_pogo_sim
    executable: plant
    params: [plant.yaml]
