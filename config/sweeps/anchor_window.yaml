# pam-pogo sweep: the anchored estimator on the 50 drawn people of lateral_balance.yaml (same
# seed and draw; ARCHITECTURE "Phase estimators", "The anchor window"): a stride is eq. (2)'s
# where its heel strike and the one before find eq. (2)'s estimate up to 0.1 of a cycle ahead of
# the walker's own heel timing and not behind it (trail 0, the default), or up to 0.1 either way
# (a symmetric window); any other stride is kept within the window about the heel. eq. (2)
# itself, the default, is lateral_balance.yaml's impedance setting. Format:
# pam_pogo_control/sweep.py. About 40 min per setting on two cores.
out: sweeps/anchor_window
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
  replay.anchor_lead: [0.1]
  replay.anchor_trail: [0.0, 0.1]
protocol:
  quick: true
  order_seed: 3
keep_bags: false
