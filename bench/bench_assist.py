"""Benchmark of assistance only as needed (issue "Assistance only as needed").

Lockstep, in process (the nodes' logic, graph.yaml's parameters; pam_pogo_control.assist_study):
teach 20 s with trainers, then synchronized PAM replay without them. Prints ``name: value unit``:

* ``assist.level_rise_ratio``: a fatiguing SCI walker (SCI2, config/scenarios/fatigue.yaml set
  after 20 s of replay: strength fades over 2 min to 40 %, holds 30 s, recovers over 1 min),
  adaptive assistance: its mean level over the hold (the end of the fatigue) over its mean
  level in the 20 s before the fatigue starts. Goal > 1.5.
* ``assist.pattern_error_ratio``: the walker's shape error (relative to the reference's
  half-range) over the hold with adaptive over fixed assistance. Goal < 0.7.
* ``assist.recovered_level_ratio``: the adaptive level at the end of the recovery over its
  level at the end of the hold (< 1: the robot hands the work back).
* ``assist.strong_walker_level``: adaptive level after 60 s of replay on an unimpaired walker
  (UNI1) as a fraction of its start. Goal < 0.3.
* ``assist.lag_sd_end_of_fatigue_{fixed,adaptive}_pct``: robot-walker lag SD over the hold.
* ``assist.trip_*``: SCI2, adaptive, two quick steps (cadence x1.5 for two cycles) 10 s after
  the replay settled: the level's peak in the 20 s after over its level before
  (``trip_level_peak_ratio``, no wind-up: about 1), the walker cycles until the lag is back
  (``trip_relock_s``) and the largest lag excursion.
* ``schedule.lag_sd_delta_pct``: robot-walker phase-lag SD with the shipped
  ``lateral_support_in_swing`` schedule minus with constant gains (SCI2, 60 s). Goal <= 1.
  With ``schedule.single_support_work_share_*``: the share of the robot's work (|work| per
  tenth of the cycle) in single support, where that schedule stiffens, for both runs, and
  ``schedule.lateral_*`` the same for the lateral axis alone (lateral force x velocity).

``--quick`` shortens every run (figures then only indicative).
"""
from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from pam_pogo_control.assist_study import PHASE_BINS, AssistRunOptions, run_assist
from pam_pogo_core.analysis.signals import circular_mean, circular_sd, wrap_phase

FATIGUE = {'start_s': 20.0, 'fade_s': 120.0, 'hold_s': 30.0, 'recover_s': 60.0}
TRIP_AT_S = 10.0


def _run(opts: AssistRunOptions):
    return run_assist(opts)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--quick', action='store_true')
    args = ap.parse_args()
    k = 0.25 if args.quick else 1.0
    fat = {key: v * k for key, v in FATIGUE.items()}
    total = fat['start_s'] + fat['fade_s'] + fat['hold_s'] + fat['recover_s']
    import tempfile
    from pathlib import Path
    tmp = tempfile.TemporaryDirectory(prefix='bench_assist_')
    scenario = str(Path(tmp.name) / 'fatigue.yaml')
    Path(scenario).write_text('fatigue:\n' + ''.join(f'  {key}: {v}\n' for key, v in fat.items())
                              + '  strength_ratio: 0.4\n', encoding='utf-8')
    trip = str(Path(tmp.name) / 'trip.yaml')
    Path(trip).write_text(f'trips:\n  - {{at_s: {TRIP_AT_S}, cycles: 2, cadence_factor: 1.5}}\n',
                          encoding='utf-8')
    runs = {
        'fixed': AssistRunOptions('subjects/SCI2.yaml', assist='fixed', scenario=scenario,
                                  replay_s=total),
        'adaptive': AssistRunOptions('subjects/SCI2.yaml', assist='adaptive',
                                     scenario=scenario, replay_s=total),
        'strong': AssistRunOptions('subjects/UNI1.yaml', assist='adaptive', settle_s=0.0,
                                   replay_s=60.0 * k),
        'constant': AssistRunOptions('subjects/SCI2.yaml', replay_s=60.0 * k),
        'schedule': AssistRunOptions('subjects/SCI2.yaml', replay_s=60.0 * k,
                                     gain_schedule='lateral_support_in_swing'),
        'trip': AssistRunOptions('subjects/SCI2.yaml', assist='adaptive', settle_s=20.0,
                                 replay_s=40.0, scenario=trip),
    }
    with ProcessPoolExecutor(max_workers=2) as pool:
        futures = {name: pool.submit(_run, o) for name, o in runs.items()}
        res = {name: f.result() for name, f in futures.items()}
    settle = runs['adaptive'].settle_s
    t_fat = settle + fat['start_s']
    t_hold = t_fat + fat['fade_s']
    t_rec = t_hold + fat['hold_s']
    t_end = t_rec + fat['recover_s']

    def mean_in(r, what, t0, t1):
        w = r.window(t0, t1)
        return float(np.mean(getattr(r, what)[w]))

    a, f = res['adaptive'], res['fixed']
    before = mean_in(a, 'mean_level', t_fat - 20.0 * k, t_fat)
    held = mean_in(a, 'mean_level', t_hold, t_rec)
    print(f'assist.level_before_fatigue: {before:.3f} x', flush=True)
    print(f'assist.level_end_of_fatigue: {held:.3f} x', flush=True)
    print(f'assist.level_rise_ratio: {held / before:.2f} x', flush=True)
    err_a = mean_in(a, 'pattern_error', t_hold, t_rec)
    err_f = mean_in(f, 'pattern_error', t_hold, t_rec)
    print(f'assist.pattern_error_adaptive: {err_a:.3f} rel', flush=True)
    print(f'assist.pattern_error_fixed: {err_f:.3f} rel', flush=True)
    print(f'assist.pattern_error_ratio: {err_a / err_f:.2f} x', flush=True)
    end = mean_in(a, 'mean_level', t_end - 10.0 * k, t_end + 1.0)
    print(f'assist.recovered_level_ratio: {end / held:.2f} x', flush=True)
    for name in ('fixed', 'adaptive'):
        r = res[name]
        w = (r.lag_t >= t_hold) & (r.lag_t < t_rec)
        print(f'assist.lag_sd_end_of_fatigue_{name}_pct: {100 * circular_sd(r.lag[w]):.2f} %',
              flush=True)
    # The trip: quick steps 10 s after the replay settled (20 s).
    tr = res['trip']
    t_trip = 20.0 + TRIP_AT_S
    pre = tr.mean_level[tr.window(t_trip - 8.0, t_trip)].mean()
    post = tr.mean_level[tr.window(t_trip, t_trip + 20.0)]
    print(f'assist.trip_level_peak_ratio: {post.max() / pre:.2f} x', flush=True)
    print(f'assist.trip_level_after_20s_ratio: {post[-1] / pre:.2f} x', flush=True)
    base = tr.lag[(tr.lag_t >= t_trip - 8.0) & (tr.lag_t < t_trip)]
    centre = circular_mean(base)
    after = (tr.lag_t >= t_trip)
    dev = np.abs(wrap_phase(tr.lag[after] - centre))
    ok = dev < max(0.02, 3 * circular_sd(base))
    # Relocked: the first walker cycle from which three in a row are back near the old lag.
    run = np.convolve(ok.astype(int), np.ones(3, dtype=int), 'valid')
    first = int(np.argmax(run == 3)) if np.any(run == 3) else -1
    relock = tr.lag_t[after][first] - t_trip if first >= 0 else float('nan')
    print(f'assist.trip_relock_s: {relock:.1f} s', flush=True)
    print(f'assist.trip_max_lag_deviation_pct: {100 * dev.max():.1f} %', flush=True)
    s = res['strong']
    last = float(s.mean_level[s.cycle_t <= 60.0 * k][-1])
    print(f'assist.strong_walker_level: {last / s.mean_level[0]:.3f} x', flush=True)
    c, sch = res['constant'], res['schedule']
    print(f'schedule.lag_sd_constant_pct: {100 * c.lag_sd:.2f} %', flush=True)
    print(f'schedule.lag_sd_delta_pct: {100 * (sch.lag_sd - c.lag_sd):.2f} %', flush=True)
    # Single support in the walker's own phase (origin: its lateral minimum), from the
    # subject's heel-strike phase and stance fraction: the bins with one foot loaded.
    from pam_pogo_core.walker import load_subject
    subj = load_subject('subjects/SCI2.yaml')
    centers = (np.arange(PHASE_BINS) + 0.5) / PHASE_BINS
    right = (centers - subj.right_heel_strike_phase) % 1.0 < subj.stance_fraction
    left = (centers - subj.right_heel_strike_phase - 0.5) % 1.0 < subj.stance_fraction
    single = right ^ left

    def share(w):
        w = np.abs(w)
        return float(w[single].sum() / w.sum()) if w.sum() > 0 else 0.0
    print(f'schedule.single_support_work_share_constant: {100 * share(c.phase_work_j):.1f} %',
          flush=True)
    print(f'schedule.single_support_work_share_schedule: {100 * share(sch.phase_work_j):.1f} %',
          flush=True)
    # The axis the schedule acts on: the lateral force times the lateral velocity.
    y = 1
    print('schedule.lateral_single_support_work_share_constant: '
          f'{100 * share(c.axis_phase_work_j[:, y]):.1f} %', flush=True)
    print('schedule.lateral_single_support_work_share_schedule: '
          f'{100 * share(sch.axis_phase_work_j[:, y]):.1f} %', flush=True)
    for name, r in (('constant', c), ('schedule', sch)):
        print(f'schedule.lateral_abs_work_per_cycle_{name}: '
              f'{np.abs(r.axis_phase_work_j[:, y]).sum():.3f} J', flush=True)
    print(f'schedule.work_per_cycle_constant: {c.phase_work_j.sum():.2f} J', flush=True)
    print(f'schedule.work_per_cycle_schedule: {sch.phase_work_j.sum():.2f} J', flush=True)
    tmp.cleanup()


if __name__ == '__main__':
    main()
