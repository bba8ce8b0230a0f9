"""The pelvis a robot achieved, fed back into the planner's passive-leg rollout.

A plan is replayed by PAM as a reference cycle (``export.py``); what PAM achieves differs from
it by the tracking error of a compliant pneumatic robot with a person attached. This module
takes that error, sample by sample, as recorded in a session bag (the measured pelvis pose of
``/pam/kinematic_state`` against ``/pam/reference`` at the replay phase of
``/pam/gait_phase``), and turns it into the deviation of the planner's prescribed joints
q1..q5 over the swing, so that :meth:`~pam_pogo_core.planner.problem.SwingProblem.rollout`
answers the question: does the paralyzed leg still swing to heel strike when the pelvis moves
as the robot moved it?

Frames (as ``export.py``): task axes x, y, z, rotation, obliquity in REP 103 (x forward, y left,
z up); the planner's paper frame x forward, y up, z right; rotation = q4, obliquity = q5; the
exported pelvis position is the midpoint of the hips, ``q1..q3 + R(q4, q5) e_z l_hip / 2``.
The deviation of the stance hip follows from that of the midpoint and of the rotations. The
samples' deviations are fitted by a quintic B-spline on the swing (the planner's own basis,
every control point free), which gives the velocities and accelerations the rollout needs
without differentiating noisy samples.
"""
from __future__ import annotations

import numpy as np

from pam_pogo_core.errors import PlannerError
from pam_pogo_core.planner.bspline import UniformBSpline
from pam_pogo_core.planner.model import hat_rotation
from pam_pogo_core.planner.problem import Rollout, SwingProblem


def swing_times(phase: np.ndarray, period_s: float, heel_strike_phase: float, t_f: float
                ) -> np.ndarray:
    """Swing time [s] (0 at toe-off) of replay phases in [0, 1); NaN outside the swing."""
    start = (heel_strike_phase - t_f / period_s) % 1.0
    tau = ((np.asarray(phase, dtype=float) - start) % 1.0) * period_s
    return np.where(tau <= t_f, tau, np.nan)


def pelvis_deviation(problem: SwingProblem, planned: Rollout, t: np.ndarray,
                     task_error: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Deviation (q, qdot, qddot) of q1..q5 on the problem's step grid, each (N+1, 5).

    Args:
        problem: the case the plan was solved for.
        planned: the planned rollout.
        t: (n,) swing times of the samples [s], in [0, t_f] (several cycles may be pooled:
            the fit is then their mean).
        task_error: (n, 5) achieved minus reference pelvis pose (x, y, z [m], rotation,
            obliquity [rad], REP 103) at those samples.

    Raises:
        PlannerError: too few samples, times outside the swing or non-finite values.
    """
    t = np.asarray(t, dtype=float)
    err = np.asarray(task_error, dtype=float)
    t_f = problem.reference.t_f
    spline = UniformBSpline(0.0, t_f, problem.numerics.control_points_m, 5)
    if err.shape != (t.size, 5) or not (np.all(np.isfinite(err)) and np.all(np.isfinite(t))):
        raise PlannerError(f'need finite times (n,) and pelvis errors (n, 5), got {t.shape} '
                           f'and {err.shape}')
    if np.any(t < 0) or np.any(t > t_f + 1e-9):
        raise PlannerError(f'sample times must lie in the swing [0, {t_f}] s')
    if np.unique(np.round(t / problem.dt)).size < spline.n_ctrl:
        raise PlannerError(f'need samples at >= {spline.n_ctrl} distinct instants of the swing, '
                           f'got {t.size}')
    q_plan = np.stack([np.interp(t, planned.t, planned.q[:, j]) for j in range(5)], axis=1)
    dq = np.empty_like(err)
    dq[:, 3] = err[:, 3]
    dq[:, 4] = err[:, 4]
    half = 0.5 * problem.model.params.l_hip_m
    r_plan = hat_rotation(q_plan[:, 3], q_plan[:, 4])[:, :, 2]
    r_ach = hat_rotation(q_plan[:, 3] + dq[:, 3], q_plan[:, 4] + dq[:, 4])[:, :, 2]
    centre = np.stack([err[:, 0], err[:, 2], -err[:, 1]], axis=1)    # REP -> paper axes
    dq[:, :3] = centre - (r_ach - r_plan) * half
    ctrl = spline.fit(t, dq)
    return tuple(spline.basis(problem.t, d) @ ctrl for d in range(3))  # type: ignore[return-value]


def achieved_rollout(problem: SwingProblem, theta: np.ndarray, planned: Rollout, t: np.ndarray,
                     task_error: np.ndarray) -> Rollout:
    """The passive leg's swing under the achieved pelvis (:func:`pelvis_deviation`)."""
    return problem.rollout(theta, deviation=pelvis_deviation(problem, planned, t, task_error))
