# Fatigue over a long session (pam_pogo_core.walker_events; node parameter walker.scenario_file):
# after 20 s of walking the person's strength (1 - impairment) fades over two minutes to 40 % of
# what their subject file says, stays there for 30 s (the weakest point, when the device has to
# make up most of the pattern), then comes back over a minute, as after a rest.
# Times in seconds from the moment the scenario is set on the plant.
fatigue:
  start_s: 20.0
  fade_s: 120.0
  hold_s: 30.0
  recover_s: 60.0
  strength_ratio: 0.4
