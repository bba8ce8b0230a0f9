"""Kinematics of PAM and POGO from the cylinder potentiometers (paper section II.A).

PAM is two tripods of three cylinders whose axes meet at the two belt ball joints. The belt
(pelvis) has five actuated DOF, x, y, z, rotation theta and obliquity phi; tilt turns about the
line through the two ball joints and is invisible to the cylinders. Six lengths therefore sense
five DOF: the least-squares misfit of the six lengths to the best 5-DOF pose is the paper's
"redundant check on kinematics" (it measures how far the two solved ball joints are from the
configured belt width, and any other inconsistency of the readings).

The pelvis is modelled in Pinocchio as the chain PX, PY, PZ, RZ(theta), RX(phi), so the joint
configuration *is* the task pose of ``geometry.TASK_AXIS_NAMES`` 0..4 and the joint velocity is
the task velocity; two operational frames sit at the ball joints (``Geometry.apex_local_m``). Every
number comes from :func:`pam_pogo_core.geometry.load_geometry` (the plant's geometry), never a
second copy.

Solving, per sample (:meth:`PamPogoKinematics.solve`):

1. closed-form trilateration of each ball joint from its tripod's three lengths (an initial
   guess that is exact for consistent readings), and the pose through the two ball joints;
2. Gauss-Newton least squares on the six length residuals over the five DOF, with the rows
   ``d l_i / d q = u_i^T J_apex`` built from Pinocchio frame Jacobians (``u_i`` the unit
   cylinder axis, ``J_apex`` the translational Jacobian of its ball-joint frame); each step
   solves ``min |J dq - r|`` by QR. Convergence is quadratic, so stopping at a step below
   ``tolerance`` (1 um) leaves an error of order ``tolerance**2``;
3. POGO from its own cylinders: the hip angle through the hip cylinder's law of cosines
   (``geometry.hip_cylinder.length``, tabulated and inverted), the knee axis is the knee
   cylinder length itself. The cylinder-to-task Jacobian is block diagonal: the PAM block
   (6 x 5) from step 2, ``d l / d angle`` for the hips and 1 for the knees.

:class:`KinematicsEstimator` wraps the solver with what a 500 Hz stream needs: input checks
(non-finite or beyond-stroke readings are reported and the last good pose is held, never a NaN
propagated), filtered numerical derivatives (:class:`VelocityFilter`), net cylinder forces from
the chamber pressures and the task forces ``J^T f`` (virtual work).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from scipy.linalg.lapack import dgels

from pam_pogo_core.errors import ConfigError
from pam_pogo_core.geometry import (HIP_CYLINDERS, KNEE_CYLINDERS, N_CYL, N_PAM, N_PAM_CYL,
                                    N_TASK, Geometry)
from pam_pogo_core.pneumatics import net_force
from pam_pogo_core.timing import SAMPLE_PERIOD_S

#: Reasons a sample is rejected (``KinematicsEstimator.reason_counts`` keys).
REASONS = ('non_finite_length', 'non_finite_pressure', 'out_of_stroke', 'hip_out_of_reach',
           'not_converged')

_HIP = list(HIP_CYLINDERS)
_KNEE = list(KNEE_CYLINDERS)
_HIP_AXES = [5, 7]
_KNEE_AXES = [6, 8]


def build_pelvis_model(geom: Geometry) -> tuple[pin.Model, int, int]:
    """Pinocchio model of the PAM belt: chain PX, PY, PZ, RZ, RX with the two ball-joint frames.

    The chain order makes the joint configuration equal to the task pose
    (x, y, z, theta, phi) with the pelvis orientation ``Rz(theta) Rx(phi)`` of
    ``geometry.pelvis_rotation`` (tilt omitted: it moves neither ball joint).

    Returns:
        The model and the frame ids of the left and right ball joints.
    """
    model = pin.Model()
    model.name = 'pam_belt'
    parent = 0
    # The belt's mass is irrelevant for kinematics; a tiny inertia keeps Data well formed.
    inertia = pin.Inertia(1e-3, np.zeros(3), 1e-6 * np.eye(3))
    for name, joint in (('x', pin.JointModelPX()), ('y', pin.JointModelPY()),
                        ('z', pin.JointModelPZ()), ('rotation', pin.JointModelRZ()),
                        ('obliquity', pin.JointModelRX())):
        parent = model.addJoint(parent, joint, pin.SE3.Identity(), name)
        model.appendBodyToJoint(parent, inertia, pin.SE3.Identity())
    apex = geom.apex_local_m
    frames = []
    for side, row in (('left', 0), ('right', N_PAM_CYL // 2)):
        placement = pin.SE3(np.eye(3), np.array(apex[row], dtype=float))
        frames.append(model.addFrame(pin.Frame(f'{side}_ball_joint', parent, placement,
                                               pin.FrameType.OP_FRAME)))
    if not np.allclose(apex[:3], apex[0]) or not np.allclose(apex[3:], apex[3]):
        raise ConfigError('each PAM tripod must meet in one ball joint (apex_local_m per tripod)')
    return model, frames[0], frames[1]


@dataclass
class Solution:
    """One solved sample; arrays are owned by the solver and overwritten by the next solve."""

    position: np.ndarray = field(default_factory=lambda: np.zeros(N_TASK))
    length_jacobian: np.ndarray = field(default_factory=lambda: np.zeros((N_CYL, N_TASK)))
    ball_joints_m: np.ndarray = field(default_factory=lambda: np.zeros((2, 3)))
    residual_m: np.ndarray = field(default_factory=lambda: np.zeros(N_PAM_CYL))
    residual_rms_m: float = 0.0
    iterations: int = 0
    converged: bool = False


class PamPogoKinematics:
    """Stateless solver: ten cylinder lengths -> nine task positions and the length Jacobian.

    Args:
        geom: the device geometry (``geometry.load_geometry()``).
        max_iterations: Gauss-Newton iteration cap.
        tolerance: convergence when the largest pose update is below this [m or rad].
        max_step: a Gauss-Newton step larger than this means the readings fit no pose near
            the workspace (garbage): the solve is abandoned as not converged [m or rad].
    """

    def __init__(self, geom: Geometry, *, max_iterations: int = 10, tolerance: float = 1e-6,
                 max_step: float = 1.0) -> None:
        if max_iterations < 1 or tolerance <= 0 or max_step <= tolerance:
            raise ConfigError('kinematics: need max_iterations >= 1, tolerance > 0, '
                              'max_step > tolerance')
        self.geom = geom
        self.max_iterations = int(max_iterations)
        self.tolerance = float(tolerance)
        self.max_step = float(max_step)
        self.model, self._frame_l, self._frame_r = build_pelvis_model(geom)
        self.data = self.model.createData()
        self.base = np.array(geom.base_points_m, dtype=float)        # (6, 3)
        self._setup_trilateration()
        self._setup_hip_table(geom)
        self.solution = Solution()
        sol = self.solution
        # POGO Jacobian entries are fixed for the knee (the axis is the length itself).
        sol.length_jacobian[_KNEE, _KNEE_AXES] = 1.0
        self._rows = np.zeros((N_PAM_CYL, N_PAM))
        self._apex = np.zeros((N_PAM_CYL, 3))     # cylinder axes (ball joint - base), scratch
        self._base_l = self.base[:3]
        self._base_r = self.base[3:]
        self._q = np.zeros(N_PAM)

    # -- POGO hip --------------------------------------------------------------------------
    def _setup_hip_table(self, geom: Geometry, extension_rad: float = 0.3,
                         samples: int = 8001) -> None:
        """Tabulate the hip linkage (length and d length / d angle over the joint range).

        The table is built from ``geometry.hip_cylinder.length`` / ``dlength_dq`` (the plant's
        law of cosines, not a copy of it) over the flexion range widened by ``extension_rad``
        where the linkage stays monotonic; inverting it by interpolation costs ~2 us instead of
        ~30 us of scalar numpy calls per sample, with an error below 1e-7 rad.
        """
        cyl = geom.hip_cylinder
        lo, hi = geom.hip_flexion_range_rad
        for ext in (extension_rad, 0.5 * extension_rad, 0.0):
            q = np.linspace(lo - ext, hi + ext, samples)
            dl = cyl.dlength_dq(q)
            if np.all(dl > 1e-4) or np.all(dl < -1e-4):
                break
        else:  # pragma: no cover - load_geometry already checks monotonicity over the range
            raise ConfigError('pogo hip cylinder: length not monotonic over the flexion range')
        length = cyl.length(q)
        order = np.argsort(length)
        self._hip_len = np.ascontiguousarray(length[order])
        self._hip_q = np.ascontiguousarray(q[order])
        self._hip_dl = np.ascontiguousarray(dl[order])
        #: Readable hip cylinder lengths [m]: beyond them the linkage passes its dead point.
        self.hip_length_range_m = (float(self._hip_len[0]), float(self._hip_len[-1]))

    def hip_angle(self, length: np.ndarray) -> np.ndarray:
        """Hip flexion angle [rad] from hip cylinder length [m] (within ``hip_length_range_m``)."""
        return np.interp(length, self._hip_len, self._hip_q)

    # -- trilateration -------------------------------------------------------------------------
    def _setup_trilateration(self) -> None:
        """Precompute the per-tripod frames of the closed-form three-sphere intersection."""
        b = self.base.reshape(2, 3, 3)
        apex0 = self.geom.apex_local_m.reshape(2, 3, 3)[:, 0]        # neutral ball joints
        d_vec = b[:, 1] - b[:, 0]
        d = np.linalg.norm(d_vec, axis=1)
        ex = d_vec / d[:, None]
        w = b[:, 2] - b[:, 0]
        i = np.einsum('ij,ij->i', ex, w)
        ey_vec = w - i[:, None] * ex
        j = np.linalg.norm(ey_vec, axis=1)
        if np.any(d < 1e-6) or np.any(j < 1e-6):
            raise ConfigError('pam: the three base joints of a tripod must not be collinear')
        ey = ey_vec / j[:, None]
        ez = np.cross(ex, ey)
        # The ball joint lies on one side of the plane of the base joints; keep that branch.
        sign = np.sign(np.einsum('ij,ij->i', ez, apex0 - b[:, 0]))
        if np.any(sign == 0):
            raise ConfigError('pam: a ball joint lies in the plane of its tripod base joints')
        ez = sign[:, None] * ez
        self._tri = [(b[s, 0].tolist(), ex[s].tolist(), ey[s].tolist(), ez[s].tolist(),
                      float(d[s]), float(i[s]), float(j[s])) for s in range(2)]

    def trilaterate(self, pam_lengths: np.ndarray) -> np.ndarray:
        """Ball-joint positions (2, 3) from the six PAM lengths, closed form.

        Where the three spheres do not meet (inconsistent or corrupted readings) the point is
        projected onto the base plane side it belongs to (z term clipped to zero); the least
        squares step then finds the best fit.
        """
        out = np.empty((2, 3))
        self._trilaterate_into(pam_lengths.tolist(), out)
        return out

    def _trilaterate_into(self, lengths: list[float], out: np.ndarray) -> None:
        # Scalar float arithmetic: for two 3x3 problems it is several times faster than
        # a dozen numpy calls on (2, 3) arrays.
        for s, (b0, ex, ey, ez, d, i, j) in enumerate(self._tri):
            r0, r1, r2 = lengths[3 * s] ** 2, lengths[3 * s + 1] ** 2, lengths[3 * s + 2] ** 2
            x = (r0 - r1 + d * d) / (2.0 * d)
            y = (r0 - r2 + i * i + j * j) / (2.0 * j) - (i / j) * x
            z = math.sqrt(max(r0 - x * x - y * y, 0.0))
            for k in range(3):
                out[s, k] = b0[k] + x * ex[k] + y * ey[k] + z * ez[k]

    @staticmethod
    def pose_from_ball_joints(ball: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Pelvis pose (x, y, z, theta, phi) through the left and right ball joints.

        The belt axis (right to left ball joint) is ``Rz(theta) Rx(phi) e_y =
        (-sin theta cos phi, cos theta cos phi, sin phi)``.
        """
        (lx, ly, lz), (rx, ry, rz) = ball.tolist()
        ux, uy, uz = lx - rx, ly - ry, lz - rz
        out[0] = 0.5 * (lx + rx)
        out[1] = 0.5 * (ly + ry)
        out[2] = 0.5 * (lz + rz)
        out[3] = math.atan2(-ux, uy)
        out[4] = math.atan2(uz, math.hypot(ux, uy))
        return out

    # -- forward model -------------------------------------------------------------------------
    def _evaluate(self, q: np.ndarray, lengths: np.ndarray) -> np.ndarray:
        """Length residuals at pose ``q``; fills ``self._rows`` (d l / d q) and the apexes."""
        model, data = self.model, self.data
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        jl = pin.getFrameJacobian(model, data, self._frame_l, pin.LOCAL_WORLD_ALIGNED)
        jr = pin.getFrameJacobian(model, data, self._frame_r, pin.LOCAL_WORLD_ALIGNED)
        axis = self._apex
        np.subtract(data.oMf[self._frame_l].translation, self._base_l, out=axis[:3])
        np.subtract(data.oMf[self._frame_r].translation, self._base_r, out=axis[3:])
        length = np.sqrt(np.einsum('ij,ij->i', axis, axis))
        axis /= length[:, None]
        # Row i of the length Jacobian: d l_i / d q = u_i^T J_apex (translational rows).
        np.matmul(axis[:3], jl[:3], out=self._rows[:3])
        np.matmul(axis[3:], jr[:3], out=self._rows[3:])
        return length - lengths

    def pam_lengths(self, pose: np.ndarray) -> np.ndarray:
        """PAM cylinder lengths (6,) at a 5-DOF pose through the Pinocchio model."""
        return self._evaluate(np.asarray(pose, dtype=float)[:N_PAM].copy(), np.zeros(N_PAM_CYL))

    # -- solve ---------------------------------------------------------------------------------
    def solve(self, lengths: np.ndarray) -> Solution:
        """Solve the task position and Jacobian from ten finite cylinder lengths.

        Args:
            lengths: cylinder lengths (10,) [m] in ``geometry.CYLINDER_NAMES`` order; must be
                finite (:class:`KinematicsEstimator` checks that before calling).

        Returns:
            The solver's :class:`Solution` (reused and overwritten by the next call):
            ``position`` (9,), ``length_jacobian`` (10, 9) ``d length_i / d position_j``,
            the six PAM length residuals and their RMS (the redundancy check), and whether the
            Gauss-Newton iteration converged.
        """
        sol = self.solution
        pam = lengths[:N_PAM_CYL]
        ball = sol.ball_joints_m
        self._trilaterate_into(pam.tolist(), ball)
        q = self._q
        self.pose_from_ball_joints(ball, q)
        converged = False
        iterations = 0
        jac = self._rows
        for iterations in range(1, self.max_iterations + 1):
            r = self._evaluate(q, pam)
            # Least squares min |J dq - r| by Householder QR (LAPACK dgels): better conditioned
            # than the normal equations and a fraction of np.linalg.solve's call overhead.
            _, x, info = dgels(jac, r)
            if info != 0:
                break
            dq = x[:N_PAM]
            q -= dq
            step = max(abs(v) for v in dq.tolist())
            if not step < self.max_step:       # also catches NaN
                break
            if step < self.tolerance:
                converged = True
                break
        # Residual at the final pose to first order (the last step is below tolerance).
        if converged:
            r = r - jac @ dq
        sol.residual_m[:] = r
        sol.residual_rms_m = float(np.sqrt(np.mean(r * r)))
        sol.iterations = iterations
        sol.converged = converged and bool(np.isfinite(sol.residual_rms_m))
        pos = sol.position
        pos[:N_PAM] = q
        hip_len = lengths[_HIP]
        pos[_HIP_AXES] = np.interp(hip_len, self._hip_len, self._hip_q)
        pos[_KNEE_AXES] = lengths[_KNEE]
        jfull = sol.length_jacobian
        jfull[:N_PAM_CYL, :N_PAM] = jac
        jfull[_HIP, _HIP_AXES] = np.interp(hip_len, self._hip_len, self._hip_dl)
        ball[0] = self.data.oMf[self._frame_l].translation
        ball[1] = self.data.oMf[self._frame_r].translation
        return sol


class VelocityFilter:
    """Numerical derivative followed by a discrete Butterworth low-pass, per channel.

    The paper computes velocity "by taking a numerical derivative and filtering" (section II.A).
    The derivative is the backward difference over the actual sample gap; the filter is a
    first- or second-order Butterworth discretized with the bilinear transform (cutoff
    pre-warped), in transposed direct form II, vectorized over channels and allocation-free
    after construction.

    Args:
        channels: number of signals.
        period_s: nominal sample period [s].
        cutoff_hz: -3 dB cutoff [Hz], below the Nyquist frequency.
        order: 1 or 2.
    """

    def __init__(self, channels: int, period_s: float, cutoff_hz: float, order: int = 2) -> None:
        if period_s <= 0 or not np.isfinite(period_s):
            raise ConfigError(f'velocity filter: period_s must be positive, got {period_s}')
        if not 0 < cutoff_hz < 0.5 / period_s:
            raise ConfigError(f'velocity filter: cutoff_hz must be in (0, {0.5 / period_s}) Hz '
                              f'(Nyquist), got {cutoff_hz}')
        if order not in (1, 2):
            raise ConfigError(f'velocity filter: order must be 1 or 2, got {order}')
        self.period_s = float(period_s)
        self.cutoff_hz = float(cutoff_hz)
        self.order = int(order)
        k = np.tan(np.pi * cutoff_hz * period_s)
        if order == 1:
            self.b = np.array([k / (1 + k), k / (1 + k), 0.0])
            self.a = np.array([1.0, (k - 1) / (k + 1), 0.0])
        else:
            norm = 1.0 / (1.0 + np.sqrt(2.0) * k + k * k)
            b0 = k * k * norm
            self.b = np.array([b0, 2.0 * b0, b0])
            self.a = np.array([1.0, 2.0 * (k * k - 1.0) * norm,
                               (1.0 - np.sqrt(2.0) * k + k * k) * norm])
        self._prev = np.zeros(channels)
        self._z1 = np.zeros(channels)
        self._z2 = np.zeros(channels)
        self._raw = np.zeros(channels)
        self.output = np.zeros(channels)
        self.initialized = False

    def reset(self) -> None:
        """Forget the history: the next sample starts from zero velocity."""
        self.initialized = False
        self._z1[:] = 0.0
        self._z2[:] = 0.0
        self.output[:] = 0.0

    def update(self, x: np.ndarray, gap_steps: int = 1) -> np.ndarray:
        """Add sample ``x`` taken ``gap_steps`` periods after the previous one.

        Returns:
            The filtered derivative (``self.output``, overwritten by the next call).
        """
        if not self.initialized:
            self._prev[:] = x
            self.initialized = True
            return self.output
        raw = self._raw
        np.subtract(x, self._prev, out=raw)
        raw *= 1.0 / (gap_steps * self.period_s)
        self._prev[:] = x
        b0, b1, b2 = self.b
        a1, a2 = self.a[1], self.a[2]
        y = self.output
        # Transposed direct form II: y = b0 x + z1; z1 = b1 x - a1 y + z2; z2 = b2 x - a2 y.
        np.multiply(raw, b0, out=y)
        y += self._z1
        np.multiply(raw, b1, out=self._z1)
        self._z1 -= a1 * y
        self._z1 += self._z2
        np.multiply(raw, b2, out=self._z2)
        self._z2 -= a2 * y
        return y


@dataclass
class KinematicEstimate:
    """The published kinematic state of one sample (arrays reused between samples)."""

    step: int = 0
    valid: bool = False
    reason: str = ''
    position: np.ndarray = field(default_factory=lambda: np.zeros(N_TASK))
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(N_TASK))
    task_force: np.ndarray = field(default_factory=lambda: np.zeros(N_TASK))
    cylinder_length_m: np.ndarray = field(default_factory=lambda: np.zeros(N_CYL))
    cylinder_velocity_mps: np.ndarray = field(default_factory=lambda: np.zeros(N_CYL))
    cylinder_force_n: np.ndarray = field(default_factory=lambda: np.zeros(N_CYL))
    length_jacobian: np.ndarray = field(default_factory=lambda: np.zeros((N_CYL, N_TASK)))
    pressure_a_pa: np.ndarray = field(default_factory=lambda: np.zeros(N_CYL))
    pressure_b_pa: np.ndarray = field(default_factory=lambda: np.zeros(N_CYL))
    supply_pressure_pa: float = 0.0
    vented: bool = True
    redundancy_residual_m: float = 0.0
    redundancy_ok: bool = False
    has_good: bool = False


class KinematicsEstimator:
    """Per-sample kinematic state of a 500 Hz cylinder stream, robust to bad input.

    A sample is *valid* when every length and pressure is finite, every length lies within
    its cylinder's stroke widened by ``length_margin_m`` (a potentiometer cannot read beyond
    the stroke; such a reading is a sensor or wiring fault), the hip cylinders are within the
    reach of their linkage, and the solver converged. An invalid
    sample is counted by reason (``reason_counts``) and reported with ``valid=False`` while
    every output holds its last good value: no NaN leaves this class. The redundancy check
    (RMS misfit of the six PAM lengths within ``redundancy_bound_m``) is separate from
    validity: a converged but inconsistent solution is valid and fails the check.

    Args:
        geom: device geometry.
        period_s: plant sample period [s].
        velocity_cutoff_hz: low-pass cutoff of the velocity filters [Hz].
        filter_order: 1 or 2 (Butterworth).
        redundancy_bound_m: largest acceptable RMS misfit [m].
        length_margin_m: tolerance beyond the stroke ends [m].
        max_gap_steps: a gap of more samples than this (missed or invalid) restarts the
            velocity filters instead of differentiating across it.
        solver: solver options forwarded to :class:`PamPogoKinematics`.
    """

    def __init__(self, geom: Geometry, *, period_s: float = SAMPLE_PERIOD_S,
                 velocity_cutoff_hz: float = 20.0, filter_order: int = 2,
                 redundancy_bound_m: float = 1e-3, length_margin_m: float = 5e-3,
                 max_gap_steps: int = 10, **solver: float) -> None:
        if redundancy_bound_m <= 0 or length_margin_m < 0 or max_gap_steps < 1:
            raise ConfigError('kinematics: need redundancy_bound_m > 0, length_margin_m >= 0, '
                              'max_gap_steps >= 1')
        self.geom = geom
        self.solver = PamPogoKinematics(geom, **solver)
        self.redundancy_bound_m = float(redundancy_bound_m)
        self.max_gap_steps = int(max_gap_steps)
        self.set_length_margin(length_margin_m)
        self._hip_lo, self._hip_hi = self.solver.hip_length_range_m
        self._area_a = geom.area_a_m2
        self._area_b = geom.area_b_m2
        self._p_atm = geom.atmosphere_pa
        self.filter = VelocityFilter(N_TASK + N_CYL, period_s, velocity_cutoff_hz, filter_order)
        self._stacked = np.zeros(N_TASK + N_CYL)
        self.estimate = KinematicEstimate()
        self.reason_counts = dict.fromkeys(REASONS, 0)
        self._last_step: int | None = None
        self._last_good_step: int | None = None

    def set_length_margin(self, length_margin_m: float) -> None:
        """Tolerance beyond the stroke ends [m] (>= 0)."""
        if not length_margin_m >= 0:
            raise ConfigError(f'length_margin_m must be non-negative, got {length_margin_m}')
        self._lo = self.geom.min_length_m - length_margin_m
        self._hi = self.geom.max_length_m + length_margin_m

    def set_velocity_filter(self, cutoff_hz: float, order: int) -> None:
        """Replace the velocity filters (they restart from zero velocity)."""
        old = self.filter
        self.filter = VelocityFilter(old.output.size, old.period_s, cutoff_hz, order)

    def reset(self) -> None:
        """Forget history (plant reset): filters restart, nothing is held."""
        self.filter.reset()
        self.estimate = KinematicEstimate()
        self._last_step = None
        self._last_good_step = None

    def _reject(self, reason: str) -> KinematicEstimate:
        self.reason_counts[reason] += 1
        est = self.estimate
        est.valid = False
        est.reason = reason
        # Holding the last good pose: the redundancy check cannot pass on unusable data.
        est.redundancy_ok = False
        return est

    def update(self, step: int, length_m: np.ndarray, pressure_a_pa: np.ndarray,
               pressure_b_pa: np.ndarray, supply_pressure_pa: float = 0.0,
               vented: bool = False) -> KinematicEstimate:
        """Process the sample of plant step ``step``.

        A repeated step (the plant re-publishing a sample) returns the same estimate without
        touching the filters; a step going backwards (plant reset) restarts them. The chamber
        pressures are passed through (held with the pose when the sample is invalid), the
        supply pressure when finite, ``vented`` always.

        Returns:
            ``self.estimate`` (overwritten by the next call).
        """
        est = self.estimate
        if self._last_step is not None:
            if step == self._last_step:
                return est
            if step < self._last_step:
                self.reset()
                est = self.estimate
        self._last_step = step
        est.step = step
        est.vented = bool(vented)
        if math.isfinite(supply_pressure_pa):
            est.supply_pressure_pa = float(supply_pressure_pa)
        lengths = np.asarray(length_m, dtype=float)
        p_a = np.asarray(pressure_a_pa, dtype=float)
        p_b = np.asarray(pressure_b_pa, dtype=float)
        if lengths.shape != (N_CYL,) or not np.all(np.isfinite(lengths)):
            return self._reject('non_finite_length')
        if (p_a.shape != (N_CYL,) or p_b.shape != (N_CYL,)
                or not (np.all(np.isfinite(p_a)) and np.all(np.isfinite(p_b)))):
            return self._reject('non_finite_pressure')
        if np.any(lengths < self._lo) or np.any(lengths > self._hi):
            return self._reject('out_of_stroke')
        hip = lengths[_HIP]
        if np.any(hip < self._hip_lo) or np.any(hip > self._hip_hi):
            return self._reject('hip_out_of_reach')
        sol = self.solver.solve(lengths)
        if not sol.converged or not np.all(np.isfinite(sol.position)):
            return self._reject('not_converged')
        gap = 1 if self._last_good_step is None else step - self._last_good_step
        if gap > self.max_gap_steps:
            self.filter.reset()
        self._last_good_step = step
        est.valid = True
        est.reason = ''
        est.has_good = True
        est.position[:] = sol.position
        est.length_jacobian[:] = sol.length_jacobian
        est.cylinder_length_m[:] = lengths
        est.redundancy_residual_m = sol.residual_rms_m
        est.redundancy_ok = sol.residual_rms_m <= self.redundancy_bound_m
        stacked = self._stacked
        stacked[:N_TASK] = sol.position
        stacked[N_TASK:] = lengths
        vel = self.filter.update(stacked, gap)
        est.velocity[:] = vel[:N_TASK]
        est.cylinder_velocity_mps[:] = vel[N_TASK:]
        est.pressure_a_pa[:] = p_a
        est.pressure_b_pa[:] = p_b
        est.cylinder_force_n[:] = net_force(p_a, p_b, self._area_a, self._area_b, self._p_atm)
        # Virtual work: f . dl = f . J dq, so the generalized force on the task axes is J^T f.
        np.matmul(est.cylinder_force_n, est.length_jacobian, out=est.task_force)
        return est


def estimator_from_params(geom: Geometry, p: dict) -> KinematicsEstimator:
    """The kinematics node's estimator as its parameters (``p``, names as in
    config/kinematics.yaml) make it: one definition for the node and the in-process runner."""
    return KinematicsEstimator(
        geom, period_s=p['sample_period_s'], velocity_cutoff_hz=p['velocity_cutoff_hz'],
        filter_order=int(p['velocity_filter_order']),
        redundancy_bound_m=p['redundancy_bound_m'], length_margin_m=p['length_margin_m'],
        max_gap_steps=int(p['max_gap_steps']), max_iterations=int(p['max_iterations']),
        tolerance=p['tolerance'])
