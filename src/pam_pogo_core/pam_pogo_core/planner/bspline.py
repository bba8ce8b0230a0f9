"""Clamped uniform B-splines: the trajectory parametrisation of eq. (17), Wang et al. (2005).

Knots ``t_0 = ... = t_k = a``, uniform interior knots ``t_{k+1} .. t_m`` spaced
``dt = (b - a) / (m - k + 1)``, and ``t_{m+1} = ... = t_{m+k+1} = b`` for degree ``k`` (order
``k + 1``). The paper uses quintic splines (k = 5, order 6 in its B_{j,6} notation) on [0, t_f]
with ``m + 1 = 12`` control points, so ``dt = t_f / (m - 4)``. Control points p^0, p^1 and
p^{m-1}, p^m are fixed by the end conditions (eqs. (20)-(21)); the rest are the optimiser's.
"""
from __future__ import annotations

import numpy as np

from pam_pogo_core.errors import PlannerError


class UniformBSpline:
    """Basis functions of a clamped uniform B-spline and their time derivatives.

    Args:
        t_start: start of the domain [s].
        t_end: end of the domain [s].
        m: index of the last control point (``m + 1`` control points), ``m >= degree``.
        degree: polynomial degree (5 = quintic).

    Raises:
        PlannerError: an empty domain or too few control points.
    """

    def __init__(self, t_start: float, t_end: float, m: int = 11, degree: int = 5) -> None:
        if not np.isfinite(t_start) or not np.isfinite(t_end) or not t_end > t_start:
            raise PlannerError(f'B-spline domain [{t_start}, {t_end}] is empty')
        if degree < 1 or m < degree:
            raise PlannerError(f'B-spline needs m >= degree >= 1, got m={m}, degree={degree}')
        self.t_start = float(t_start)
        self.t_end = float(t_end)
        self.m = int(m)
        self.degree = int(degree)
        self.n_ctrl = self.m + 1
        n_spans = self.m - self.degree + 1
        self.knot_spacing = (self.t_end - self.t_start) / n_spans
        interior = self.t_start + self.knot_spacing * np.arange(1, n_spans)
        self.knots = np.concatenate([np.full(self.degree + 1, self.t_start), interior,
                                     np.full(self.degree + 1, self.t_end)])

    # -- basis -----------------------------------------------------------------------------
    def basis(self, t: np.ndarray | float, deriv: int = 0) -> np.ndarray:
        """Matrix (len(t), m + 1) of the basis functions' ``deriv``-th time derivatives.

        ``q(t) = basis(t) @ P`` for control points P of shape (m + 1, n_joints), eq. (17).
        Times outside the domain raise; the right end point belongs to the last span.
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        tol = 1e-12 * max(1.0, abs(self.t_end))
        if np.any(t < self.t_start - tol) or np.any(t > self.t_end + tol):
            raise PlannerError(f'B-spline evaluated outside [{self.t_start}, {self.t_end}]')
        if deriv < 0:
            raise PlannerError('derivative order must be >= 0')
        if deriv > self.degree:
            return np.zeros((t.size, self.n_ctrl))
        t = np.clip(t, self.t_start, self.t_end)
        kn = self.knots
        # Degree-0 indicator of each knot span; the closed right end goes to the last span.
        span = np.searchsorted(kn, t, side='right') - 1
        span = np.minimum(span, self.n_ctrl - 1)
        n_int = kn.size - 1
        table = np.zeros((t.size, n_int))
        table[np.arange(t.size), span] = 1.0
        p_stop = self.degree - deriv
        for p in range(1, p_stop + 1):     # Cox-de Boor up to degree k - deriv
            table = self._raise_degree(table, t, p)
        for p in range(p_stop + 1, self.degree + 1):   # derivative recursion for the rest
            table = self._differentiate(table, p)
        return table[:, :self.n_ctrl]

    def _raise_degree(self, low: np.ndarray, t: np.ndarray, p: int) -> np.ndarray:
        kn = self.knots
        n = kn.size - 1 - p
        left_den = kn[p:p + n] - kn[:n]
        right_den = kn[p + 1:p + 1 + n] - kn[1:1 + n]
        with np.errstate(divide='ignore', invalid='ignore'):
            a = np.where(left_den > 0, (t[:, None] - kn[:n]) / left_den, 0.0)
            b = np.where(right_den > 0, (kn[p + 1:p + 1 + n] - t[:, None]) / right_den, 0.0)
        return a * low[:, :n] + b * low[:, 1:n + 1]

    def _differentiate(self, low: np.ndarray, p: int) -> np.ndarray:
        """d/dt of degree-p functions from the (derivatives of the) degree-(p-1) ones."""
        kn = self.knots
        n = kn.size - 1 - p
        left_den = kn[p:p + n] - kn[:n]
        right_den = kn[p + 1:p + 1 + n] - kn[1:1 + n]
        with np.errstate(divide='ignore'):
            a = np.where(left_den > 0, p / left_den, 0.0)
            b = np.where(right_den > 0, p / right_den, 0.0)
        return a * low[:, :n] - b * low[:, 1:n + 1]

    # -- end conditions, eqs. (20)-(21) ------------------------------------------------------
    @property
    def free(self) -> slice:
        """Indices of the control points the optimiser varies (p^2 .. p^{m-2})."""
        return slice(2, self.m - 1)

    @property
    def n_free(self) -> int:
        return self.n_ctrl - 4

    def end_points(self, q0: np.ndarray, qd0: np.ndarray, qf: np.ndarray, qdf: np.ndarray
                   ) -> np.ndarray:
        """Control points (4, n) p^0, p^1, p^{m-1}, p^m meeting q, qdot at both ends.

        ``p^1 = q0 + qd0 dt / k`` and ``p^{m-1} = qf - qdf dt / k``: the clamped spline's end
        slope is ``k (p^1 - p^0) / dt`` (eqs. (20)-(21), k = 5).
        """
        q0, qd0, qf, qdf = (np.atleast_1d(np.asarray(x, dtype=float)) for x in (q0, qd0, qf, qdf))
        h = self.knot_spacing / self.degree
        return np.stack([q0, q0 + h * qd0, qf - h * qdf, qf])

    def assemble(self, free_points: np.ndarray, ends: np.ndarray) -> np.ndarray:
        """All control points (m + 1, n) from the free ones (m - 3, n) and :meth:`end_points`."""
        free_points = np.asarray(free_points, dtype=float).reshape(self.n_free, -1)
        return np.concatenate([ends[:2], free_points, ends[2:]])

    def fit(self, t: np.ndarray, y: np.ndarray, ends: np.ndarray | None = None) -> np.ndarray:
        """Least-squares control points (m + 1, n) for samples ``y`` (len(t), n) at ``t``.

        With ``ends`` (from :meth:`end_points`) the four end control points are kept and only
        the free ones are fitted, so the end conditions hold exactly.

        Raises:
            PlannerError: fewer samples than unknowns.
        """
        t = np.asarray(t, dtype=float)
        y = np.asarray(y, dtype=float).reshape(t.size, -1)
        b = self.basis(t)
        if ends is None:
            if t.size < self.n_ctrl:
                raise PlannerError(f'fit needs >= {self.n_ctrl} samples, got {t.size}')
            return np.linalg.lstsq(b, y, rcond=None)[0]
        if t.size < self.n_free:
            raise PlannerError(f'fit needs >= {self.n_free} samples, got {t.size}')
        fixed = b[:, [0, 1, self.m - 1, self.m]] @ ends
        free = np.linalg.lstsq(b[:, self.free], y - fixed, rcond=None)[0]
        return self.assemble(free, ends)
