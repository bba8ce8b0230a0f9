# pam-pogo sweep: the foot-placement walker (walker.lateral_balance foot_placement, "Simulated
# walker and subjects") that senses its rhythm in the hips (the default since stop 63), with
# eq. (2) and with the heel's timing (`--estimator anchored` as shipped), on the 50 drawn people
# of entrainment.yaml (same seed and draw). Does a sway that needs no strength turn (D)'s power
# flow for the weakest? docs/ARCHITECTURE.md, "Who turns (D)'s power flow". Format:
# pam_pogo_control/sweep.py. About 50 min on two cores (100 cells; stop 64: 10 people vented in
# (D) for pelvis over-speed, in both settings).
out: sweeps/foot_placement_estimators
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
  protocol.estimator: [state, anchored]
protocol:
  quick: true
  order_seed: 3
keep_bags: false
