"""The ground under the swing foot: a compliant, frictionless floor that pushes, never pulls.

The paper's planner only penalises the swing foot below the ground (eq. (13)), so in every case
the passive foot sinks into it in the first instants of swing, before the pelvis has lifted the
leg: at toe-off the toe is on the floor with no upward velocity (section 2.2) and gravity pulls
the flaccid leg down. A real floor carries the foot until the leg is lifted off it. With
``ground: contact`` a case's rollout has that floor: at the heel and the toe a vertical force

    F = k s(d) - c r(d) ydot,   F >= 0

with d = y_g - y the depth below the ground, s the spring (quadratic over the first
``transition_m``, then linear, C1) and r a smoothstep ramp of the damping over the same depth;
k and c are the treadmill belt's and the shoe sole's compliance (config/planner/cases.yaml,
``numerics.ground_contact``). Friction is left out (the foot slides on the belt).

The generalized force ``tau_c = J_y^T F`` enters the passive dynamics explicitly (the
semi-implicit step is stable for ``sqrt(k / m_foot) dt`` well under 2: ``SwingProblem`` refuses
a step too long for the floor) and is subtracted from
the inverse dynamics, so the robot's torques are what it needs with the floor's help. Its exact
derivatives need the Hessian of the point's height, ``d J_y / d q``, which is formed from
Pinocchio's analytical Jacobians at ``q +- h e_j`` (central differences of an exact Jacobian,
error about 1e-10 of the derivative): only at steps in contact.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pam_pogo_core.blend import smoothstep
from pam_pogo_core.planner.model import N_Q, HumanModel

CONTACT_POINTS = ('heel', 'toe')
_H = 1e-6


@dataclass(frozen=True)
class GroundContact:
    """The floor's compliance (``numerics.ground_contact``)."""

    stiffness_n_m: float = 1.0e5
    damping_n_s_m: float = 300.0
    transition_m: float = 0.001


class GroundContactForce:
    """The floor's generalized force on the model and its derivatives (module docstring)."""

    def __init__(self, model: HumanModel, params: GroundContact, y_ground: float) -> None:
        self.model = model
        self.p = params
        self.y_ground = float(y_ground)
        self.last_force_n = 0.0

    def __call__(self, q: np.ndarray, v: np.ndarray, derivatives: bool
                 ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None] | None:
        """(tau_c (10,), d tau_c / d q, d tau_c / d v) at (q, v); None off the ground."""
        pos, jac = self.model.points_and_jacobians(q, CONTACT_POINTS)
        depth = self.y_ground - pos[:, 1]
        self.last_force_n = 0.0
        if not np.any(depth > 0):
            return None
        k, c, delta = self.p.stiffness_n_m, self.p.damping_n_s_m, self.p.transition_m
        tau = np.zeros(N_Q)
        dq = np.zeros((N_Q, N_Q)) if derivatives else None
        dv = np.zeros((N_Q, N_Q)) if derivatives else None
        hess = None
        for i in np.flatnonzero(depth > 0):
            d = depth[i]
            j_y = jac[i, 1]
            yd = float(j_y @ v)
            x = d / delta
            if x < 1.0:
                spring, d_spring = 0.5 * k * d * x, k * x
                ramp, d_ramp = smoothstep(x)
                d_ramp /= delta
            else:
                spring, d_spring = k * (d - 0.5 * delta), k
                ramp, d_ramp = 1.0, 0.0
            force = spring - c * ramp * yd
            if force <= 0.0:
                continue             # the floor does not pull the foot back down
            self.last_force_n += force
            tau += j_y * force
            if derivatives:
                if hess is None:
                    hess = self._height_hessians(q)
                h = hess[i]
                d_force_dq = -(d_spring - c * d_ramp * yd) * j_y - c * ramp * (h @ v)
                dq += np.outer(j_y, d_force_dq) + h * force
                dv += np.outer(j_y, -c * ramp * j_y)
        if not self.last_force_n:
            return None
        return tau, dq, dv

    def _height_hessians(self, q: np.ndarray) -> np.ndarray:
        """d^2 y / d q^2 (2, 10, 10) of the contact points, from exact Jacobians at q +- h."""
        out = np.empty((len(CONTACT_POINTS), N_Q, N_Q))
        for j in range(N_Q):
            e = np.zeros(N_Q)
            e[j] = _H
            jp = self.model.points_and_jacobians(q + e, CONTACT_POINTS)[1][:, 1]
            jm = self.model.points_and_jacobians(q - e, CONTACT_POINTS)[1][:, 1]
            out[:, :, j] = (jp - jm) / (2.0 * _H)
        return 0.5 * (out + np.swapaxes(out, 1, 2))
