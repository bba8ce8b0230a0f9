"""Benchmark of the safety node (issue 5).

Prints one line per figure, ``name: value unit``:

* ``safety.core_cycle_median_us`` / ``safety.core_cycle_p99_us`` (wall) and
  ``safety.core_cycle_cpu_mean_us`` (thread CPU): every in-loop monitor for one 500 Hz cycle
  (cylinder states, kinematic state, controller status, gait phase, watchdogs) in process.
  Target: far below the 2 ms cycle.
* ``safety.node_fault_to_vent_median_ms`` / ``_p95_ms``: wall time from publishing a sample with
  a NaN (a zero-window in-loop monitor) to receiving the vent command, through DDS, with the
  safety node in its own process. Target: within one 2 ms cycle plus transport.
* ``safety.node_fault_to_vent_sim_ms``: sim-time latency of the same (stamp of the vent minus
  stamp of the faulty sample). Target: 0 (same sample).
* With ``--soak-minutes M`` (and the plant, kinematics, controller and replay nodes built): M
  minutes of sim time of normal synchronized replay in the lockstep graph with the real safety
  node armed: ``safety.soak_sim_min``, ``safety.soak_false_trips`` (target 0) and the peak
  fraction of each threshold used (``safety.soak_peak.<monitor>``), i.e. the margin to a trip.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from graph_tests import graph_test_module
from pam_pogo_core.geometry import load_geometry
from pam_pogo_core.safety import SafetyConfig, SafetySupervisor

ROOT = Path(__file__).resolve().parents[1]
DT = 0.002


def bench_core(cycles: int = 20000) -> None:
    sup = SafetySupervisor(SafetyConfig.from_mapping({}, load_geometry()))
    rng = np.random.default_rng(0)
    length = np.r_[np.full(6, 0.60), np.full(4, 0.40)] + 1e-4 * rng.standard_normal(10)
    p = np.full(10, 2.0e5)
    pos, vel, err = np.zeros(9), np.zeros(9), np.zeros(10)
    phase = (0.3, 0.3, 0.0, 1.0)
    times = np.empty(cycles)
    cpu = np.empty(cycles)
    clock, thread = time.perf_counter, time.thread_time
    wall = 0.0
    for k in range(cycles):
        t = k * DT
        wall += DT
        c0 = thread()
        t0 = clock()
        sup.on_cylinder_states(t, length, p, p, 401325.0, k <= 10, wall)
        sup.on_kinematic_state(t, pos, vel, 1e-4, True, wall)
        sup.on_controller_status(t, True, err, wall)
        sup.on_gait_phase(t, phase, wall)
        sup.check_watchdogs(t)
        times[k] = clock() - t0
        cpu[k] = thread() - c0
        if k == 10:
            ok, msg = sup.try_reset(t, wall)
            assert ok, msg
            sup.plant_reset_done(True, '', t)
    assert sup.latched is None, sup.latched
    print(f'safety.core_cycle_median_us: {np.median(times[100:]) * 1e6:.1f} us', flush=True)
    print(f'safety.core_cycle_p99_us: {np.percentile(times[100:], 99) * 1e6:.1f} us '
          '(wall: includes preemption on a loaded machine)', flush=True)
    # Thread CPU time excludes the time the process was not scheduled; its clock ticks coarsely,
    # so the mean is the honest figure.
    print(f'safety.core_cycle_cpu_mean_us: {np.mean(cpu[100:]) * 1e6:.1f} us', flush=True)


def bench_node(trials: int = 30) -> None:
    sys.path.insert(0, str(ROOT / 'test'))
    from pam_pogo_msgs.msg import SafetyStatus
    from rostest_helpers import TestClient
    from test_safety_node import StandIn, quiet_domain

    from pam_pogo_common.launcher import load_graph
    domain = quiet_domain(1 + (os.getpid() * 7 + 3) % 100)   # conftest's allocation
    with tempfile.TemporaryDirectory() as logs:
        graph = load_graph('graph.yaml', domain_id=domain, only=['safety'], log_dir=logs)
        graph.start()
        try:
            with TestClient('bench_safety', domain_id=domain) as client:
                s = StandIn(client)
                s.bring_up(graph)
                s.step(5)
                wall, sim = [], []
                for _ in range(trials):
                    s.arm()
                    n = len(s.vents)
                    s.length[3] = math.nan
                    t_sent = time.monotonic()
                    s.step(1)
                    s.wait_until(lambda: len(s.vents) > n, 'vent')
                    t_vent, vent = s.vents[-1]
                    wall.append(t_vent - t_sent)
                    sim.append(vent.header.stamp.sec + vent.header.stamp.nanosec * 1e-9
                               - (s.k - 1) * DT)
                    s.wait_until(lambda: s.status.state == SafetyStatus.STATE_VENTED, 'VENTED')
                    s.length[3] = 0.60
                    s.step(110)                      # the 0.2 s reset hold-off
            print(f'safety.node_fault_to_vent_median_ms: {np.median(wall) * 1e3:.2f} ms',
                  flush=True)
            print(f'safety.node_fault_to_vent_p95_ms: {np.percentile(wall, 95) * 1e3:.2f} ms',
                  flush=True)
            print(f'safety.node_fault_to_vent_sim_ms: {max(sim) * 1e3:.1f} ms', flush=True)
        finally:
            graph.stop(timeout=5.0)


def bench_soak(minutes: float, plant_lockstep_timeout_s: float | None) -> None:
    tf = graph_test_module('test_safety_faults', 'soak')
    if tf is not None:
        tf.run_soak(minutes, plant_lockstep_timeout_s=plant_lockstep_timeout_s)


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--soak-minutes', type=float, default=0.0,
                    help='minutes of sim time of normal replay with the real safety node '
                         '(the no-false-trip evidence; 10 for the issue target)')
    ap.add_argument('--plant-lockstep-timeout', type=float, default=None,
                    help="override the plant's lockstep_timeout_s for the soak [s]")
    ap.add_argument('--no-node', action='store_true', help='in-process figures only')
    args = ap.parse_args(argv)
    bench_core()
    if not args.no_node:
        bench_node()
    if args.soak_minutes > 0:
        bench_soak(args.soak_minutes, args.plant_lockstep_timeout)
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
