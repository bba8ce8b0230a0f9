# pam-pogo sweep: the replay gain K of eqs. (4)-(6) (the paper's 2.5) on the stance-hip walker
# (walker.lateral_balance hip_and_foot, anchored estimator as in hip_and_foot.yaml), four Table II
# people. A diagnostic, not a setting to ship: where does (C) hold the pelvis-to-heel lag against
# (D)'s peak band of the amplitude gain (Fig. 7), and does a walker held in that band sway beyond
# the reference (the paper's "sort of resonance")? docs/ARCHITECTURE.md, "Where the resonance
# is". Format: pam_pogo_control/sweep.py. About 20 min on two cores.
out: sweeps/hip_and_foot_k
seed: 1
population:
  table_ii: [SCI2, SCI5, SCI3, UNI2]
grid:
  plant.walker.lateral_balance: [hip_and_foot]
  protocol.estimator: [anchored]
  replay.anchor_lead: [0.1]
  replay.anchor_trail: [0.0]
  replay.feedback_gain: [2.5, 1.0, 0.5]
protocol:
  quick: true
  order_seed: 3
keep_bags: false
