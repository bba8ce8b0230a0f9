"""Optimiser for the planner's parameter problem (Wang et al. 2005, section 2.3).

The paper used a gradient-based optimiser with analytical gradients. Every term of eq. (18) is
a weighted sum of squares, so the default here is a projected Levenberg-Marquardt (damped
Gauss-Newton) on the residuals and their exact Jacobian from
:class:`~pam_pogo_core.planner.problem.SwingProblem`; scipy's L-BFGS-B on the cost and its
exact gradient is the alternative. Case 4's bound (eq. (25)) is a simple bound on q4's control
points: a clamped B-spline stays inside the convex hull of its control points, so bounded
control points bound q4(t) everywhere. Progress is reported one line per iteration.
"""
from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize

from pam_pogo_core.errors import PlannerError
from pam_pogo_core.planner.problem import CostTerms, Rollout, SwingProblem

#: Cost returned for an iterate whose rollout diverges, so the line search backs off.
_DIVERGED_COST = 1.0e12


@dataclass
class PlanResult:
    """Outcome of one case."""

    case: int
    theta: np.ndarray
    rollout: Rollout
    initial_terms: CostTerms
    evaluations: int
    iterations: int
    wall_s: float
    converged: bool
    message: str
    history: list[float] = field(default_factory=list)


METHODS = ('gauss-newton', 'l-bfgs-b')


def solve(problem: SwingProblem, *, max_iter: int = 100, method: str = 'gauss-newton',
          theta0: np.ndarray | None = None, progress: Callable[[str], None] | None = print,
          tol: float = 1e-4) -> PlanResult:
    """Minimise eq. (18) for ``problem`` (or just simulate it for a case without optimisation).

    Args:
        problem: the case's cost and gradient.
        max_iter: iteration limit (Gauss-Newton: rollouts; L-BFGS-B: iterations).
        method: ``'gauss-newton'`` (projected Levenberg-Marquardt on the residual form of eq.
            (18), with the bounds) or ``'l-bfgs-b'`` (scipy ``minimize`` on the cost and its
            gradient). Both use the same exact sensitivities; Gauss-Newton needs far fewer
            rollouts because every term of eq. (18) is a sum of squares.
        theta0: starting parameters; default: the normative fit (the paper's start).
        progress: called with one line per iteration; None for silence.
        tol: relative tolerance on the cost decrease and on the step.

    Raises:
        PlannerError: a bad ``max_iter`` or ``method``.
    """
    if max_iter < 1:
        raise PlannerError(f'max_iter must be >= 1, got {max_iter}')
    if method not in METHODS:
        raise PlannerError(f'unknown method {method!r}; choose one of {METHODS}')
    start = time.perf_counter()
    x0 = problem.initial_guess() if theta0 is None else np.asarray(theta0, dtype=float)
    if x0.shape != (problem.n_params,):
        raise PlannerError(f'theta0 must have {problem.n_params} values, got {x0.shape}')
    bounds = problem.bounds()
    lo = np.array([-np.inf if b[0] is None else b[0] for b in bounds])
    hi = np.array([np.inf if b[1] is None else b[1] for b in bounds])
    x0 = np.clip(x0, lo, hi)
    evals0 = problem.evaluations
    initial = problem.rollout(x0).terms
    history = [initial.total]
    say = progress or (lambda _line: None)
    say(f'case {problem.case.number}: {problem.case.name}')
    say(f'  start: cost {initial.total:.6g} (effort {initial.effort:.4g}, ground '
        f'{initial.ground:.4g}, legs {initial.legs:.4g}, final {initial.final:.4g}), '
        f'{problem.n_params} parameters')
    if not problem.case.optimize:
        roll = problem.rollout(x0)
        return PlanResult(problem.case.number, x0, roll, initial, problem.evaluations - evals0,
                          0, time.perf_counter() - start, True, 'no optimisation', history)

    def report(f: float) -> None:
        history.append(f)
        say(f'  iter {len(history) - 1:4d}  cost {f:.6g}  rollouts '
            f'{problem.evaluations - evals0}  {time.perf_counter() - start:.1f} s')

    if method == 'gauss-newton':
        x, nit, ok, msg = _gauss_newton(problem, x0, lo, hi, max_iter, tol, report)
    else:
        x, nit, ok, msg = _lbfgsb(problem, x0, bounds, max_iter, tol, report)
    roll = problem.rollout(x)
    wall = time.perf_counter() - start
    say(f'  done ({method}): {msg} after {nit} iterations, '
        f'{problem.evaluations - evals0} rollouts, {wall:.1f} s; cost {roll.terms.total:.6g}')
    return PlanResult(problem.case.number, x, roll, initial, problem.evaluations - evals0,
                      nit, wall, ok, msg, history)


def _gauss_newton(problem: SwingProblem, x0: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                  max_rollouts: int, tol: float, report: Callable[[float], None]
                  ) -> tuple[np.ndarray, int, bool, str]:
    """Projected Levenberg-Marquardt on ``1/2 |r|^2`` with simple bounds.

    Marquardt scaling (``diag(J^T J)``) makes the step invariant to the units of the control
    points; the damping follows Nielsen's rule. Variables on a bound whose gradient points out
    of the box are held there (active set). The normal equations are n x n (n <= 56), so a step
    costs microseconds next to the rollout that gives r and J.
    """
    def evaluate(theta: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        try:
            r, jac = problem.residuals_and_jacobian(theta)
        except PlannerError:
            return np.inf, np.zeros(0), np.zeros((0, theta.size))
        return 0.5 * float(r @ r), r, jac

    x = x0.copy()
    f, r, jac = evaluate(x)
    if not np.isfinite(f):
        raise PlannerError('the starting point cannot be simulated')
    rollouts, iterations = 1, 0
    lam, nu = None, 2.0
    eps = 1e-12
    while rollouts < max_rollouts:
        g = jac.T @ r
        h = jac.T @ jac
        d = np.maximum(np.diag(h), eps * max(1.0, float(np.diag(h).max())))
        if lam is None:
            lam = 1e-3
        held = ((x <= lo + 1e-12) & (g > 0)) | ((x >= hi - 1e-12) & (g < 0))
        free = ~held
        gnorm = float(np.max(np.abs(g[free]) / np.sqrt(d[free]))) if free.any() else 0.0
        if gnorm < tol * max(1.0, np.sqrt(2.0 * f)):
            return x, iterations, True, 'gradient tolerance reached'
        accepted = False
        while rollouts < max_rollouts:
            step = np.zeros_like(x)
            hf = h[np.ix_(free, free)] + lam * np.diag(d[free])
            step[free] = np.linalg.solve(hf, -g[free])
            x_new = np.clip(x + step, lo, hi)
            step = x_new - x
            f_new, r_new, jac_new = evaluate(x_new)
            rollouts += 1
            predicted = -(g @ step + 0.5 * step @ h @ step)
            if np.isfinite(f_new) and f_new < f:
                rho = (f - f_new) / predicted if predicted > 0 else 0.0
                lam *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
                nu = 2.0
                accepted = True
                break
            lam *= nu
            nu *= 2.0
            if lam > 1e12:
                return x, iterations, True, 'no further decrease (damping limit)'
        if not accepted:
            break
        iterations += 1
        small_step = np.all(np.abs(step) <= tol * (np.abs(x) + tol))
        small_decrease = (f - f_new) <= tol * f
        x, f, r, jac = x_new, f_new, r_new, jac_new
        report(f)
        if small_decrease or small_step:
            return x, iterations, True, 'relative cost decrease below tolerance'
    return x, iterations, False, f'rollout limit ({max_rollouts}) reached'


def _lbfgsb(problem: SwingProblem, x0: np.ndarray, bounds: list, max_iter: int, tol: float,
            report: Callable[[float], None]) -> tuple[np.ndarray, int, bool, str]:
    def fun(theta: np.ndarray) -> tuple[float, np.ndarray]:
        try:
            return problem.cost_and_gradient(theta)
        except PlannerError:
            return _DIVERGED_COST, np.zeros_like(theta)

    def callback(intermediate_result: object) -> None:
        report(float(getattr(intermediate_result, 'fun', np.nan)))

    res = minimize(fun, x0, jac=True, method='L-BFGS-B', bounds=bounds, callback=callback,
                   options={'maxiter': int(max_iter), 'maxfun': 20 * int(max_iter),
                            'gtol': tol, 'ftol': tol, 'maxcor': 20})
    return np.asarray(res.x), int(res.nit), bool(res.success), str(res.message)


SWING_JOINT_LABELS = ('q6 swing hip ab/adduction', 'q7 swing hip ext/internal rotation',
                      'q8 swing hip extension/flexion', 'q9 swing knee extension/flexion',
                      'q10 swing ankle plantar/dorsal flexion')


def table5(rollout: Rollout, reference_q: np.ndarray, reference_qf: np.ndarray) -> dict:
    """The quantities of the paper's Table 5 for one rollout.

    Args:
        rollout: the simulated swing.
        reference_q: normative configurations (N+1, 10) on the rollout's time grid.
        reference_qf: the normative final configuration (10,).

    Returns:
        ``tau4_max``/``tau4_min``/``tau5_max``/``tau5_min`` [N m] (stance-hip torques over the
        swing), ``final_error_deg`` and ``mean_error_deg`` (5,) for q6..q10 (absolute error at
        t_f and its time average), plus the swivel range and the ground-contact facts.
    """
    tau = rollout.tau
    err = np.abs(rollout.q[:, 5:] - reference_q[:, 5:])
    return {
        'tau4_max': float(tau[:, 3].max()), 'tau4_min': float(tau[:, 3].min()),
        'tau5_max': float(tau[:, 4].max()), 'tau5_min': float(tau[:, 4].min()),
        'final_error_deg': np.rad2deg(np.abs(rollout.q[-1, 5:] - reference_qf[5:])),
        'mean_error_deg': np.rad2deg(err.mean(axis=0)),
        'q4_range_deg': (float(np.rad2deg(rollout.q[:, 3].min())),
                         float(np.rad2deg(rollout.q[:, 3].max()))),
        'first_ground_contact_s': rollout.first_ground_contact_s,
        'max_ground_penetration_m': float(rollout.max_penetration_m),
        # With the floor (ground: contact): how long it carried the foot, and how hard.
        'floor_contact_s': (None if rollout.ground_force_n is None else
                            float(np.count_nonzero(rollout.ground_force_n[:-1])
                                  * (rollout.t[1] - rollout.t[0]))),
        'floor_force_max_n': (None if rollout.ground_force_n is None else
                              float(rollout.ground_force_n.max())),
    }
