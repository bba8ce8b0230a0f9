"""Benchmark of the offline motion planner (Wang et al. 2005): the five cases end to end.

Prints one line per figure, ``name: value unit``: wall and CPU time per case, rollouts (cost +
exact Jacobian evaluations), the mean final and mean absolute error of q6..q10 against the
normative swing (Table 5), the peak stance-hip torques, and the time of one rollout with its
sensitivities. Target: case 3 in under 60 s on one core (the paper: about 3.5 h).
"""
from __future__ import annotations

import time

import numpy as np

from pam_pogo_core.planner.cli import Planner, run_case


def main() -> None:
    planner = Planner.load()
    problem = planner.problems[3]
    theta = problem.initial_guess()
    problem.residuals_and_jacobian(theta)
    reps = 5
    t0 = time.perf_counter()
    for _ in range(reps):
        problem.residuals_and_jacobian(theta)
    print(f'planner.rollout_with_jacobian_ms: {1000 * (time.perf_counter() - t0) / reps:.1f} ms')
    for case in sorted(planner.problems):
        wall0, cpu0 = time.perf_counter(), time.process_time()
        result, summary = run_case(planner, case, progress=None)
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
        print(f'planner.case{case}_s: {wall:.2f} s')
        print(f'planner.case{case}_cpu_s: {cpu:.2f} s')
        print(f'planner.case{case}_evals: {result.evaluations} rollouts')
        print(f'planner.case{case}_cost: {result.rollout.terms.total:.4g} 1')
        print(f'planner.case{case}_final_error_mean: '
              f'{np.mean(summary["final_error_deg"]):.2f} deg')
        print(f'planner.case{case}_trajectory_error_mean: '
              f'{np.mean(summary["mean_error_deg"]):.2f} deg')
        print(f'planner.case{case}_tau4_peak: '
              f'{max(abs(summary["tau4_max"]), abs(summary["tau4_min"])):.1f} N m')
        print(f'planner.case{case}_tau5_peak: '
              f'{max(abs(summary["tau5_max"]), abs(summary["tau5_min"])):.1f} N m')
        lo, hi = summary['q4_range_deg']
        print(f'planner.case{case}_q4_abs_max: {max(abs(lo), abs(hi)):.1f} deg')
        print(f'planner.case{case}_ground_penetration_max: '
              f'{1000 * summary["max_ground_penetration_m"]:.1f} mm')
        if summary['floor_contact_s'] is not None:
            print(f'planner.case{case}_floor_contact: {1000 * summary["floor_contact_s"]:.0f} ms')


if __name__ == '__main__':
    main()
