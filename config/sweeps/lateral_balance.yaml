# pam-pogo sweep: the two lateral balance models of the simulated people (walker.py, "Lateral
# balance"; ARCHITECTURE "Simulated walker and subjects") on the same 50 drawn people: the
# impedance walker (the default) and the one who balances by foot placement and learns the
# device's stiffness. Format: pam_pogo_control/sweep.py. About an hour on two cores.
out: sweeps/lateral_balance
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
  plant.walker.lateral_balance: [impedance, foot_placement]
protocol:
  quick: true
  order_seed: 3
keep_bags: false
