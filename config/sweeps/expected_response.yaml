# pam-pogo sweep: the person's expectation of their own body's response with the segments'
# inertial coupling (walker model constant expected_response_coupled 1, an option since stop
# 65) against each axis alone (0, the default), with the hips sensed, on the 50 drawn
# people of entrainment.yaml (same seed and draw; docs/ARCHITECTURE.md, "The expectation of
# one's own body"). Format: pam_pogo_control/sweep.py. About 40 min on two cores (100 cells).
out: sweeps/expected_response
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
  subject.model.expected_response_coupled: [0.0, 1.0]
protocol:
  quick: true
  order_seed: 3
keep_bags: false
