# pam-pogo sweep: the anchored estimator as `--estimator anchored` runs it (the replay node's
# anchor_lead and anchor_trail 0: the heel's timing alone; docs/ARCHITECTURE.md, "The anchor
# window") on the walker that senses its rhythm in the hips (the default since stop 63), on the
# 50 drawn people of entrainment.yaml (same seed and draw). Does the heel's timing hold the weakest
# walkers in (C) now that the replay at the pelvis no longer carries them, and what does it cost
# (C)'s power? Format: pam_pogo_control/sweep.py. About 30 min on two cores (50 cells).
out: sweeps/anchored
seed: 23
population:
  table_ii: []
  draw: 50
  templates: [SCI1, SCI2, SCI3, SCI4, SCI5, UNI1, UNI2, UNI3]
  distributions:
    impairment: {uniform: [0.0, 0.9]}                # unimpaired .. weaker than SCI1
    phase_coupling_hz: {uniform: [0.1, 0.75]}        # the eight subject files: 0.1-0.75
    natural_cadence_hz: {normal: [0.86, 0.05], min: 0.75, max: 1.0}
    bws_fraction: {uniform: [0.2, 0.65]}             # Table II: 0.2-0.65
grid:
  protocol.estimator: [anchored]
protocol:
  quick: true
  order_seed: 3
keep_bags: false
