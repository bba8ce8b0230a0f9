"""Passive soft-tissue torques of the swing leg, eqs. (1)-(8) of Wang et al. (2005).

``tau_st = tau_m(q) + tau_sd(q, qdot)`` per joint: the dynamometer polynomial of eqs. (1)-(6) and
the C2-smooth spring-damper of eqs. (7)-(8) that puts a firm limit on the joint beyond its
bounds. Everything is vectorised over the five swing joints (q6..q10) and returns the analytical
first and second derivatives the integrator and the gradient need (the second derivatives
enter the linearly implicit step of :mod:`pam_pogo_core.planner.problem`).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pam_pogo_core.config import load_yaml, require
from pam_pogo_core.errors import ConfigError

#: Swing-joint keys of ``model.yaml``'s ``passive`` section, in q6..q10 order.
PASSIVE_KEYS = ('q6_hip_abduction_adduction', 'q7_hip_external_internal_rotation',
                'q8_hip_extension_flexion', 'q9_knee_flexion_extension',
                'q10_ankle_plantar_dorsal_flexion')


@dataclass(frozen=True)
class PassiveParams:
    """Polynomial coefficients (ascending powers), bounds and the limit spring-damper."""

    coefficients: np.ndarray    # (n_joints, max_order + 1), zero padded
    lower_rad: np.ndarray       # (n_joints,)
    upper_rad: np.ndarray       # (n_joints,)
    stiffness: float = 1.0e4    # eq. (7) [N m / rad]
    damping: float = 5.0e2      # eq. (7) [N m s / rad]
    ramp_rad: float = 0.1       # eq. (8): beta goes 0 -> 1 over this distance past a bound


@dataclass(frozen=True)
class PassiveEval:
    """Passive torque and its analytical partial derivatives, each (n_joints,)."""

    tau: np.ndarray
    d_q: np.ndarray      # d tau / d q           (stiffness K)
    d_v: np.ndarray      # d tau / d qdot        (damping D)
    d_qq: np.ndarray     # d^2 tau / d q^2
    d_qv: np.ndarray     # d^2 tau / d q d qdot  (d_vv is identically 0)


def load_passive_params(path: Path | str = 'planner/model.yaml') -> PassiveParams:
    """Read eqs. (1)-(8) constants from ``model.yaml``.

    Raises:
        ConfigError: a missing or invalid value, naming the joint.
    """
    data = load_yaml(path)
    passive = require(data, 'passive', str(path))
    limit = data.get('limit', {})
    rows, lo, hi = [], [], []
    for key in PASSIVE_KEYS:
        joint = require(passive, key, 'passive')
        c = np.asarray(require(joint, 'coefficients', f'passive.{key}'), dtype=float)
        b = np.asarray(require(joint, 'bounds_deg', f'passive.{key}'), dtype=float)
        if c.ndim != 1 or c.size == 0 or not np.all(np.isfinite(c)):
            raise ConfigError(f'passive.{key}.coefficients: need a finite list')
        if b.shape != (2,) or not b[0] < b[1]:
            raise ConfigError(f'passive.{key}.bounds_deg: need [lower, upper] with lower < upper')
        rows.append(c)
        lo.append(np.deg2rad(b[0]))
        hi.append(np.deg2rad(b[1]))
    order = max(r.size for r in rows)
    coeffs = np.zeros((len(rows), order))
    for i, r in enumerate(rows):
        coeffs[i, :r.size] = r
    values = {}
    for key, default in (('stiffness_n_m_per_rad', 1.0e4), ('damping_n_m_s_per_rad', 5.0e2),
                         ('ramp_rad', 0.1)):
        v = float(limit.get(key, default))
        if not np.isfinite(v) or v <= 0:
            raise ConfigError(f'limit.{key} must be positive, got {v}')
        values[key] = v
    return PassiveParams(coeffs, np.array(lo), np.array(hi), values['stiffness_n_m_per_rad'],
                         values['damping_n_m_s_per_rad'], values['ramp_rad'])


def polynomial_torque(q: np.ndarray, coefficients: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eqs. (1)-(6): tau_m = sum_k c_k q^k per joint, with d/dq and d2/dq2.

    Args:
        q: joint angles (n,) [rad].
        coefficients: (n, K) ascending powers.

    Returns:
        (tau_m, dtau_m/dq, d2tau_m/dq2), each (n,).
    """
    q = np.asarray(q, dtype=float)
    k = np.arange(coefficients.shape[1])
    powers = q[:, None] ** k                         # q^0 .. q^(K-1)
    tau = np.sum(coefficients * powers, axis=1)
    d1 = np.sum(coefficients[:, 1:] * k[1:] * powers[:, :-1], axis=1)
    d2 = np.sum(coefficients[:, 2:] * (k[2:] * (k[2:] - 1)) * powers[:, :-2], axis=1)
    return tau, d1, d2


def limit_ramp(distance: np.ndarray, width: float = 0.1
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq. (8): beta(d) for the distance ``d >= 0`` past a bound, with d/dd and d2/dd2.

    ``beta = 6e5 d^5 - 1.5e5 d^4 + 1e4 d^3`` for ``width = 0.1`` is the quintic smoothstep
    ``s(x) = 6x^5 - 15x^4 + 10x^3`` of ``x = d / width``; it is 0 with zero first and second
    derivatives at the bound and 1 with zero derivatives at ``width``, hence C2.
    """
    x = np.clip(np.asarray(distance, dtype=float) / width, 0.0, 1.0)
    inside = (x > 0.0) & (x < 1.0)
    beta = x * x * x * (10.0 + x * (-15.0 + 6.0 * x))
    d1 = np.where(inside, 30.0 * x * x * (1.0 - x) ** 2 / width, 0.0)
    d2 = np.where(inside, 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x) / width ** 2, 0.0)
    return beta, d1, d2


def limit_torque(q: np.ndarray, qd: np.ndarray, params: PassiveParams) -> PassiveEval:
    """Eq. (7): tau_sd = -beta (k (q - bound) + c qdot) beyond a bound, zero inside.

    The bound is the upper one for ``q >= upper`` and the lower one for ``q <= lower``; ``beta``
    depends on the distance past it (eq. (8) with the lower-bound branch mirrored).
    """
    q = np.asarray(q, dtype=float)
    qd = np.asarray(qd, dtype=float)
    over = q - params.upper_rad
    under = params.lower_rad - q
    upper_side = over >= 0.0
    dist = np.where(upper_side, over, np.maximum(under, 0.0))
    sign = np.where(upper_side, 1.0, -1.0)           # d dist / d q
    beta, b1, b2 = limit_ramp(dist, params.ramp_rad)
    excess = q - np.where(upper_side, params.upper_rad, params.lower_rad)
    k, c = params.stiffness, params.damping
    spring = k * excess + c * qd
    b1q = b1 * sign                                   # d beta / d q
    b2q = b2                                          # sign**2 == 1
    tau = -beta * spring
    d_q = -b1q * spring - k * beta
    d_v = -c * beta
    d_qq = -b2q * spring - 2.0 * k * b1q
    d_qv = -c * b1q
    return PassiveEval(tau, d_q, d_v, d_qq, d_qv)


def passive_torque(q: np.ndarray, qd: np.ndarray, params: PassiveParams) -> PassiveEval:
    """tau_st = tau_m + tau_sd (eqs. (1)-(8)) with its analytical derivatives."""
    tm, tm1, tm2 = polynomial_torque(q, params.coefficients)
    sd = limit_torque(q, qd, params)
    return PassiveEval(tm + sd.tau, tm1 + sd.d_q, sd.d_v, tm2 + sd.d_qq, sd.d_qv)


class PassiveTorque:
    """Fast evaluation of :func:`passive_torque` for the integrator's inner loop.

    Same values as :func:`passive_torque` (the tests hold them equal), with the derivative
    polynomials precomputed and the limit branch skipped while every joint is inside its bounds
    (where eq. (7) is exactly zero). Returns one (5, n) array: rows tau, d/dq, d/dqdot,
    d2/dq2, d2/dq dqdot.
    """

    def __init__(self, params: PassiveParams) -> None:
        self.params = params
        c = params.coefficients
        k = np.arange(c.shape[1])
        self._k = k
        self._c0 = c
        self._c1 = np.zeros_like(c)
        self._c2 = np.zeros_like(c)
        self._c1[:, :-1] = c[:, 1:] * k[1:]
        self._c2[:, :-2] = c[:, 2:] * k[2:] * (k[2:] - 1)
        self._lower = params.lower_rad
        self._upper = params.upper_rad

    def __call__(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        powers = q[:, None] ** self._k
        out = np.zeros((5, q.size))
        out[0] = (self._c0 * powers).sum(1)
        out[1] = (self._c1 * powers).sum(1)
        out[3] = (self._c2 * powers).sum(1)
        if not ((q < self._upper) & (q > self._lower)).all():
            sd = limit_torque(q, qd, self.params)
            out[0] += sd.tau
            out[1] += sd.d_q
            out[2] = sd.d_v
            out[3] += sd.d_qq
            out[4] = sd.d_qv
        return out
