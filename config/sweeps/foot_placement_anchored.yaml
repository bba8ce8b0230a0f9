# pam-pogo sweep: the two documented options together on the 50 drawn people of
# lateral_balance.yaml (same seed and draw): the walker who balances by foot placement and learns
# the device ("Simulated walker and subjects") and the anchored estimator with its one-sided
# window of 0.1 ("Phase estimators"). Does the estimator that holds the weakest walkers still
# hold them when the body's lateral motion is an inverted pendulum's, and does the pendulum keep
# its beats and resonance under it? Format: pam_pogo_control/sweep.py. About 40 min on two cores.
out: sweeps/foot_placement_anchored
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
  plant.walker.lateral_balance: [foot_placement]
  protocol.estimator: [anchored]
  replay.anchor_lead: [0.1]
  replay.anchor_trail: [0.0]
protocol:
  quick: true
  order_seed: 3
keep_bags: false
