"""Benchmark of teach-and-replay with phase synchronization (issue 4).

Prints one line per figure, ``name: value unit``:

* ``phase.estimate_median_us`` / ``phase.estimate_p99_us``: eq. (2) over a 1000 x 18 reference,
  in-process (the replay node's hot path). Target: well under 100 us median.
* ``replay.step_median_us``: one full replay step (estimate, timer, reference output).
* ``teach.compute_ms``: mean trajectory of a 30 s teach (runs inside a service call).
* With the workcell graph built (plant, kinematics, controller, replay), per subject in
  ``config/subjects/`` over a minute of synchronized replay in lockstep, against the walker's
  true phase (ground truth, evaluation only): ``phase.error_bias_pct.<subject>`` (mean wrapped
  error of T_est) and ``phase.error_sd_pct.<subject>`` [% of the cycle], and the robot-walker
  phase-lag SD across cycles ``sync.lag_sd_pct.<subject>``. Then, on one subject, sync off vs
  on, a +-15% cadence step and footswitch glitches (see test/test_sync_graph.py for the
  definitions). ``--quick`` shortens the graph runs; ``--subjects A,B`` picks subjects;
  ``--no-graph`` skips them.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from graph_tests import graph_test_module
from pam_pogo_core import phase

ROOT = Path(__file__).resolve().parents[1]


def _synthetic_reference(samples: int = 1000) -> phase.MeanTrajectory:
    T = np.arange(samples) / samples
    a = 2 * np.pi * T[:, None]
    k = np.arange(1, 10)[None, :]
    pos = 0.02 * np.cos(a * (1 + k % 2) + 0.3 * k) + 0.001 * k
    return phase.MeanTrajectory.from_positions(pos, 1.1, has_pogo=True)


def bench_estimate() -> None:
    mean = _synthetic_reference(1000)
    est = phase.PhaseEstimator(mean)
    rng = np.random.default_rng(0)
    states = mean.state[rng.integers(0, mean.samples, 4000)] + 1e-3 * rng.standard_normal((4000, 18))
    pos = np.ascontiguousarray(states[:, :9])
    vel = np.ascontiguousarray(states[:, 9:])
    for i in range(200):                           # warm caches
        est.estimate(pos[i], vel[i])
    times = np.empty(pos.shape[0])
    clock = time.perf_counter
    for i in range(pos.shape[0]):
        t0 = clock()
        est.estimate(pos[i], vel[i])
        times[i] = clock() - t0
    print(f'phase.estimate_median_us: {np.median(times) * 1e6:.1f} us', flush=True)
    print(f'phase.estimate_p99_us: {np.percentile(times, 99) * 1e6:.1f} us', flush=True)

    eng = phase.ReplayEngine(mean)
    out_p, out_v = np.empty(9), np.empty(9)
    for i in range(pos.shape[0]):
        t0 = clock()
        eng.step(i * 0.002, pos[i], vel[i], replaying=True, sync=True)
        eng.reference(out_p, out_v)
        times[i] = clock() - t0
    print(f'replay.step_median_us: {np.median(times) * 1e6:.1f} us', flush=True)


def bench_teach() -> None:
    t = np.arange(15000) * 0.002
    ref = _synthetic_reference(1000)
    phi = (t / 1.1) % 1.0
    idx = (phi * ref.samples).astype(int)
    rng = np.random.default_rng(1)
    pos = ref.position[idx] + 3e-4 * rng.standard_normal((t.size, 9))
    vel = ref.velocity[idx]
    t0 = time.perf_counter()
    phase.compute_mean_trajectory(t, pos, vel, has_pogo=True)
    print(f'teach.compute_ms: {(time.perf_counter() - t0) * 1e3:.0f} ms', flush=True)


def bench_graph(subjects: list[str] | None, quick: bool) -> None:
    sg = graph_test_module('test_sync_graph', 'graph benchmarks')
    if sg is not None:
        sg.run_benchmarks(subjects=subjects, quick=quick)


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--quick', action='store_true', help='short graph runs')
    ap.add_argument('--subjects', default=None,
                    help='comma-separated subjects (default: all; "" for the scenario only)')
    ap.add_argument('--no-graph', action='store_true', help='in-process figures only')
    args = ap.parse_args(argv)
    bench_estimate()
    bench_teach()
    if not args.no_graph:
        subjects = None if args.subjects is None else [s for s in args.subjects.split(',') if s]
        bench_graph(subjects, args.quick)
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
