# pam-pogo sweep: the replay gain K of eqs. (4)-(6) on the Table II people and 100 drawn ones.
# Format: pam_pogo_control/sweep.py. Results (resumable) in `out`.
out: sweeps/k_sweep
seed: 7
population:
  table_ii: all
  draw: 100
  templates: [SCI1, SCI2, SCI3, SCI4, SCI5, UNI1, UNI2, UNI3]
  distributions:
    impairment: {uniform: [0.0, 0.8]}              # unimpaired .. weak (SCI2 0.35, SCI1 0.9)
    phase_coupling_hz: {uniform: [0.05, 0.5]}      # entrainment to the body's actual phase (Table II people: 0.1-0.75)
    natural_cadence_hz: {normal: [0.85, 0.08], min: 0.6, max: 1.1}
grid:
  replay.feedback_gain: [0.5, 1.0, 2.5, 5.0, 10.0]  # the paper's K = 2.5
protocol:
  quick: true
  order_seed: 3
keep_bags: false
