# pam-pogo sweep: the walker that feels its pelvis moved out of phase as a perturbation
# (walker model constant timing_mismatch_cycles 0.3; docs/ARCHITECTURE.md, "Unexpected
# forces"), with the hips sensed (the default since stop 63), on the 50 drawn people of
# entrainment.yaml (same seed and draw). Does a cue that tells a replay out of phase from one in
# phase make (D) beat and turn its power flow, and what does it do to (C)? Format:
# pam_pogo_control/sweep.py. About 20 min on two cores (50 cells).
out: sweeps/timing_mismatch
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
  subject.model.timing_mismatch_cycles: [0.3]
protocol:
  quick: true
  order_seed: 3
keep_bags: false
