# A trip (pam_pogo_core.walker_events; node parameter walker.scenario_file): 30 s in, the person
# stumbles and takes a few quick steps (paper section V): two gait cycles at 1.5 times their
# cadence, then back to their own rhythm. A sudden change of the person's rhythm for the
# controller's synchronization to cope with.
# Times in seconds from the moment the scenario is set on the plant.
trips:
  - at_s: 30.0
    cycles: 2
    cadence_factor: 1.5
