"""Normative stance-hip trajectory and swing configurations from published gait data.

The paper (Wang et al. 2005, section 2.1) used its own motion capture, which is not published.
``config/planner/normative.yaml`` holds instead the OpenSim ``subject01_walk1`` treadmill trial
(joint angles at 60 Hz and force-plate gait events, sources there and in docs/PLANNER.md). This
module turns it into the paper's quantities:

* Each sample's pelvis and hip-centre positions follow from the OpenSim pelvis pose and its hip
  offsets. The recording's complete swing is the left leg's, so every sample is mirrored
  (z -> -z) onto the paper's right swing leg; the recording's right leg is the model's stance leg.
* The stance-hip translation is q1..q3. Its swivel q4 and lateral tilt q5 (Ry(q4) Rx(q5), Table
  3) are computed from the line through the two hip centres, as the paper computed them from
  the two ASIS markers (forward tilt constrained to zero).
* The swing hip angles q6..q8 reproduce the thigh's orientation in space relative to that
  tilt-free HAT (the pelvis tilt moves into hip flexion), the knee and ankle angles are copied;
  that is what the paper's least-squares fit of its model to the markers does.
* Every channel is smoothed by a least-squares quintic B-spline (the paper approximated the
  stance hip by B-splines too) so velocities and accelerations are available.
* The swing runs from the swing foot's toe-off to its heel strike; it is time-normalised to the
  planner's swing duration (0.5 s in the paper).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pam_pogo_core.config import load_yaml, require
from pam_pogo_core.errors import ConfigError, PlannerError
from pam_pogo_core.planner.bspline import UniformBSpline
from pam_pogo_core.planner.model import N_Q, SWING, HumanModel, hat_rotation

_COLUMNS = ('time', 'pelvis_tilt', 'pelvis_list', 'pelvis_rotation', 'pelvis_tx', 'pelvis_ty',
            'pelvis_tz', 'hip_flexion_r', 'hip_adduction_r', 'hip_rotation_r', 'knee_angle_r',
            'ankle_angle_r', 'hip_flexion_l', 'hip_adduction_l', 'hip_rotation_l',
            'knee_angle_l', 'ankle_angle_l')
_MIRROR = np.diag([1.0, 1.0, -1.0])
#: Knot spacing of the smoothing splines [s of data time]: passes gait (< 6 Hz) and rejects
#: sample-to-sample marker noise.
_SMOOTHING_KNOT_S = 0.05


def rot_x(a: np.ndarray) -> np.ndarray:
    c, s, z, o = np.cos(a), np.sin(a), np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1),
                     np.stack([z, s, c], -1)], -2)


def rot_y(a: np.ndarray) -> np.ndarray:
    c, s, z, o = np.cos(a), np.sin(a), np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1),
                     np.stack([-s, z, c], -1)], -2)


def rot_z(a: np.ndarray) -> np.ndarray:
    c, s, z, o = np.cos(a), np.sin(a), np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1),
                     np.stack([z, z, o], -1)], -2)


def euler_xyz(r: np.ndarray) -> np.ndarray:
    """Angles (..., 3) a, b, c with ``r = Rx(a) Ry(b) Rz(c)`` (the swing hip's q6, q7, q8)."""
    b = np.arcsin(np.clip(r[..., 0, 2], -1.0, 1.0))
    a = np.arctan2(-r[..., 1, 2], r[..., 2, 2])
    c = np.arctan2(-r[..., 0, 1], r[..., 0, 0])
    return np.stack([a, b, c], -1)


@dataclass(frozen=True)
class GaitEvents:
    """Times [s, recording clock] of the swing leg's toe-off and heel strike, and the other
    leg's toe-off (the end of the half cycle)."""

    toe_off_s: float
    heel_strike_s: float
    contralateral_toe_off_s: float


def convert_samples(rows: np.ndarray, hip_offset_m: np.ndarray) -> dict[str, np.ndarray]:
    """Turn OpenSim rows (degrees, metres; columns of normative.yaml) into paper quantities.

    Returns a dict of per-sample arrays: ``q`` (n, 10) model configuration (swing = the
    recording's left leg mirrored to the right), ``stance_leg`` (n, 5) the stance (mirrored
    right) leg's hip Euler angles relative to the HAT (XYZ), knee and ankle [rad], and
    ``pelvis_tilt`` (n,) [rad] (dropped by the model, kept for the record).
    """
    col = {name: rows[:, i] for i, name in enumerate(_COLUMNS)}
    deg = np.deg2rad
    r_pelvis = rot_z(deg(col['pelvis_tilt'])) @ rot_x(deg(col['pelvis_list'])) @ rot_y(
        deg(col['pelvis_rotation']))
    origin = np.stack([col['pelvis_tx'], col['pelvis_ty'], col['pelvis_tz']], -1)
    right_offset = np.asarray(hip_offset_m, dtype=float)
    left_offset = right_offset * np.array([1.0, 1.0, -1.0])
    right_hip = origin + r_pelvis @ right_offset
    left_hip = origin + r_pelvis @ left_offset
    femur_r = r_pelvis @ rot_z(deg(col['hip_flexion_r'])) @ rot_x(deg(col['hip_adduction_r'])) @ rot_y(
        deg(col['hip_rotation_r']))
    femur_l = r_pelvis @ rot_z(deg(col['hip_flexion_l'])) @ rot_x(-deg(col['hip_adduction_l'])) @ rot_y(
        -deg(col['hip_rotation_l']))
    # Mirror z -> -z: the left swing becomes the paper's right swing, right stance its left.
    stance_hip = right_hip @ _MIRROR
    swing_hip = left_hip @ _MIRROR
    swing_femur = _MIRROR @ femur_l @ _MIRROR
    stance_femur = _MIRROR @ femur_r @ _MIRROR
    axis = swing_hip - stance_hip
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    q5 = -np.arcsin(np.clip(axis[:, 1], -1.0, 1.0))
    q4 = np.arctan2(axis[:, 0], axis[:, 2])
    r_hat = hat_rotation(q4, q5)
    r_hat_t = np.swapaxes(r_hat, -1, -2)
    swing_hip_angles = euler_xyz(r_hat_t @ swing_femur)
    stance_hip_angles = euler_xyz(r_hat_t @ stance_femur)
    q = np.empty((rows.shape[0], N_Q))
    q[:, 0:3] = stance_hip
    q[:, 3] = q4
    q[:, 4] = q5
    q[:, 5:8] = swing_hip_angles
    q[:, 8] = deg(col['knee_angle_l'])
    q[:, 9] = deg(col['ankle_angle_l'])
    stance = np.column_stack([stance_hip_angles, deg(col['knee_angle_r']),
                              deg(col['ankle_angle_r'])])
    return {'q': q, 'stance_leg': stance, 'pelvis_tilt': deg(col['pelvis_tilt'])}


class NormativeGait:
    """Smoothed normative trajectories on the recording's clock.

    Args:
        path: the normative YAML (default ``config/planner/normative.yaml``).

    Raises:
        ConfigError: missing columns or events, non-uniform or too short data.
    """

    def __init__(self, path: Path | str = 'planner/normative.yaml') -> None:
        data = load_yaml(path)
        columns = tuple(require(data, 'columns', str(path)))
        if columns != _COLUMNS:
            raise ConfigError(f'{path}: columns must be {list(_COLUMNS)}')
        if data.get('swing_side_in_data', 'left') != 'left':
            raise ConfigError(f'{path}: only swing_side_in_data: left is supported')
        rows = np.asarray(require(data, 'rows', str(path)), dtype=float)
        if rows.ndim != 2 or rows.shape[1] != len(_COLUMNS) or rows.shape[0] < 20:
            raise ConfigError(f'{path}: rows must be >= 20 lists of {len(_COLUMNS)} numbers')
        if not np.all(np.isfinite(rows)) or np.any(np.diff(rows[:, 0]) <= 0):
            raise ConfigError(f'{path}: rows must be finite with increasing time')
        ev = require(data, 'events_s', str(path))
        self.events = GaitEvents(float(require(ev, 'left_toe_off', 'events_s')),
                                 float(require(ev, 'left_heel_strike', 'events_s')),
                                 float(require(ev, 'right_toe_off', 'events_s')))
        t = rows[:, 0]
        e = self.events
        if not (t[0] < e.toe_off_s < e.heel_strike_s < e.contralateral_toe_off_s < t[-1]):
            raise ConfigError(f'{path}: events must be ordered toe-off < heel strike < other '
                              f'toe-off, inside the data [{t[0]}, {t[-1]}] s')
        offset = np.asarray(require(require(data, 'opensim', str(path)),
                                    'hip_centre_in_pelvis_m', 'opensim'), dtype=float)
        if offset.shape != (3,):
            raise ConfigError('opensim.hip_centre_in_pelvis_m: need a 3-vector')
        self.source = dict(data.get('source', {}))
        self.samples_t = t
        self.samples = convert_samples(rows, offset)
        n_spans = max(4, int(round((t[-1] - t[0]) / _SMOOTHING_KNOT_S)))
        self._spline = UniformBSpline(t[0], t[-1], m=n_spans + 4, degree=5)
        self._q_ctrl = self._spline.fit(t, self.samples['q'])
        self._stance_ctrl = self._spline.fit(t, self.samples['stance_leg'])
        self.t_range = (float(t[0]), float(t[-1]))

    def q(self, t: np.ndarray | float, deriv: int = 0) -> np.ndarray:
        """Smoothed configuration (or its time derivative) (n, 10) at recording times ``t``."""
        return self._spline.basis(t, deriv) @ self._q_ctrl

    def stance_leg(self, t: np.ndarray | float) -> np.ndarray:
        """Stance-leg hip XYZ angles (relative to the HAT), knee, ankle (n, 5) at ``t``."""
        return self._spline.basis(t) @ self._stance_ctrl

    def ground_consistent_toe_off(self, model: HumanModel, *, search_s: float = 0.2,
                                  step_s: float = 0.001) -> float:
        """Swing start at which the model's toe is exactly as low as its heel at heel strike.

        The recorded angles on the paper's Table 1 legs (14 % longer than the recorded
        subject's) do not close the contact loop: at the force-plate toe-off the model's toe is
        already 5 cm above the ground its heel reaches at heel strike. The swing is therefore
        started at the last instant, within ``search_s`` before the recorded toe-off, at which
        the toe is as low as the heel at heel strike; the ground of eq. (13) (the toe at the
        start) is then the ground at heel strike too, and the recorded angles are kept as they
        are. (For this recording: 73 ms early, at 33 deg knee flexion, the textbook toe-off
        value, instead of the 56 deg recorded at the force-plate toe-off.)

        Raises:
            PlannerError: no such instant inside the search window and the data.
        """
        def toe_minus_heel(t: float) -> float:
            return float(model.points(self.q(t)[0], ('toe',))[0, 1] - heel_hs)

        heel_hs = model.points(self.q(self.events.heel_strike_s)[0], ('heel',))[0, 1]
        t_end = self.events.toe_off_s
        if toe_minus_heel(t_end) <= 0.0:
            return float(t_end)            # already consistent: the toe is not above the ground
        grid = np.arange(t_end, max(self.t_range[0], t_end - search_s) - 1e-12, -step_s)
        toe = np.array([model.points(qq, ('toe',))[0, 1] for qq in self.q(grid)]) - heel_hs
        below = np.flatnonzero(toe <= 0.0)
        if below.size == 0:
            raise PlannerError('no instant before toe-off at which the toe is as low as the heel '
                               'at heel strike; use swing_start: force_plate')
        lo, hi = float(grid[below[0]]), float(grid[below[0] - 1])   # toe(lo) <= 0 < toe(hi)
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            if toe_minus_heel(mid) <= 0.0:
                lo = mid
            else:
                hi = mid
        return 0.5 * (lo + hi)

    def swing_reference(self, t_f: float, *, model: HumanModel | None = None,
                        swing_start: str = 'ground_consistent', contact_closure: bool = True,
                        initial_swing_velocity: str = 'foot_at_rest') -> SwingReference:
        """The swing (toe-off to heel strike) time-normalised to ``t_f`` seconds.

        Args:
            t_f: planner swing duration [s].
            model: the human model; needed for all but the raw force-plate reference.
            swing_start: ``'ground_consistent'`` (:meth:`ground_consistent_toe_off`) or
                ``'force_plate'`` (the recorded toe-off).
            contact_closure: adjust the sagittal swing angles so the model's toe at toe-off
                and heel at heel strike touch the same ground (see :class:`SwingReference`).
            initial_swing_velocity: the swing joints' velocities at toe-off, see
                :class:`SwingReference`.

        Raises:
            PlannerError: ``contact_closure`` or ``foot_at_rest`` without a model, a closure
                that fails, or an unknown ``initial_swing_velocity``.
        """
        if swing_start == 'force_plate':
            t0 = self.events.toe_off_s
        elif swing_start == 'ground_consistent':
            if model is None:
                raise PlannerError("swing_start='ground_consistent' needs the human model")
            t0 = self.ground_consistent_toe_off(model)
        else:
            raise PlannerError(f"unknown swing_start {swing_start!r}; use 'ground_consistent' "
                               "or 'force_plate'")
        return SwingReference(self, t_f, t0, model=model, contact_closure=contact_closure,
                              initial_swing_velocity=initial_swing_velocity)


INITIAL_SWING_VELOCITIES = ('foot_at_rest', 'zero', 'normative')
#: Pinocchio indices of the sagittal swing joints the contact closure adjusts (q8, q9, q10).
_SAGITTAL = (7, 8, 9)


def smoothstep(s: np.ndarray, deriv: int) -> np.ndarray:
    """Quintic 0 -> 1 blend on s in [0, 1] with zero 1st/2nd derivatives at both ends."""
    s = np.clip(s, 0.0, 1.0)
    if deriv == 0:
        return s ** 3 * (10.0 - 15.0 * s + 6.0 * s * s)
    if deriv == 1:
        return 30.0 * s * s * (1.0 - s) ** 2
    if deriv == 2:
        return 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s)
    raise PlannerError('smoothstep derivative order must be 0..2')


def close_contacts(model: HumanModel, q0: np.ndarray, qf: np.ndarray, *, iterations: int = 20
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Smallest change of q8..q10 at both ends so toe(q0) and heel(qf) are at one height.

    Minimises ``|d0|^2 + |df|^2`` over the sagittal swing angles subject to
    ``y_toe(q0 + d0) = y_heel(qf + df)`` (Gauss-Newton projections on the linearised
    constraint). Returns the adjusted (q0, qf).

    Raises:
        PlannerError: the iteration does not close the loop to 0.1 mm.
    """
    cols = list(_SAGITTAL)
    a, b = np.asarray(q0, dtype=float).copy(), np.asarray(qf, dtype=float).copy()
    d = np.zeros(2 * len(cols))
    base_a, base_b = a[cols].copy(), b[cols].copy()
    gap = np.inf
    for _ in range(iterations):
        a[cols] = base_a + d[:3]
        b[cols] = base_b + d[3:]
        pa, ja = model.points_and_jacobians(a, ('toe',))
        pb, jb = model.points_and_jacobians(b, ('heel',))
        gap = pa[0, 1] - pb[0, 1]
        g = np.concatenate([ja[0, 1, cols], -jb[0, 1, cols]])
        d = g * (g @ d - gap) / (g @ g)
        if abs(gap) < 1e-9:
            break
    a[cols] = base_a + d[:3]
    b[cols] = base_b + d[3:]
    pa = model.points(a, ('toe',))
    pb = model.points(b, ('heel',))
    if abs(pa[0, 1] - pb[0, 1]) > 1e-4:
        raise PlannerError(f'contact closure failed: toe/heel gap {gap:.4f} m')
    return a, b


class SwingReference:
    """Normative quantities on the planner's clock, t in [0, t_f].

    ``q(t)``: normative configuration (the stance-hip inputs q1..q5 and the unimpaired swing
    q6..q10 the results are compared with). The initial state (eq. (11)) is the toe-off
    configuration; the stance hip keeps its recorded velocity and the swing joints start with
    (``initial_swing_velocity``):

    * ``'foot_at_rest'`` (default): the smallest joint velocities that hold the toe still (the
      paper, section 2.2: swing starts "with the foot's horizontal and vertical velocity equal
      to zero"). With the joints at rest instead, the recorded pelvic rotation rates at toe-off
      would whip the foot sideways at almost 1 m/s.
    * ``'zero'``: joints at rest ("zero initial joint velocities", also section 2.2).
    * ``'normative'``: the recorded joint velocities.

    The final state (eq. (12)) is the heel-strike configuration and velocity.

    Contact closure (``contact_closure``): if the toe at the start and the heel at heel strike
    are not at one height (a force-plate start puts the heel 5 cm below the toe on the paper's
    longer legs), the ground of eq. (13) (the toe at the start) cannot be met at the end. As
    the paper fitted its model to the markers by least squares, the sagittal swing angles
    (q8..q10) are changed by the smallest amounts that put both contacts on one ground
    (:func:`close_contacts`), and the change is blended over the swing with a quintic
    smoothstep so velocities and accelerations at both ends are the recorded ones.
    """

    def __init__(self, gait: NormativeGait, t_f: float, t_start_s: float, *,
                 model: HumanModel | None = None, contact_closure: bool = True,
                 initial_swing_velocity: str = 'foot_at_rest') -> None:
        if not np.isfinite(t_f) or t_f <= 0:
            raise PlannerError(f'swing duration must be positive, got {t_f}')
        if not gait.t_range[0] <= t_start_s < gait.events.heel_strike_s:
            raise PlannerError(f'swing start {t_start_s} s outside the data before heel strike')
        if initial_swing_velocity not in INITIAL_SWING_VELOCITIES:
            raise PlannerError(f'initial_swing_velocity must be one of '
                               f'{INITIAL_SWING_VELOCITIES}, got {initial_swing_velocity!r}')
        if model is None and (contact_closure or initial_swing_velocity == 'foot_at_rest'):
            raise PlannerError('contact_closure and foot_at_rest need the human model')
        self.initial_swing_velocity = initial_swing_velocity
        self.gait = gait
        self.t_f = float(t_f)
        self.t_data0 = float(t_start_s)
        self.t_data1 = gait.events.heel_strike_s
        self.scale = (self.t_data1 - self.t_data0) / self.t_f     # d t_data / d t
        self.correction0 = np.zeros(N_Q)
        self.correction_f = np.zeros(N_Q)
        if contact_closure:
            raw0, rawf = self._raw(0.0)[0], self._raw(self.t_f)[0]
            q0, qf = close_contacts(model, raw0, rawf)  # type: ignore[arg-type]
            self.correction0 = q0 - raw0
            self.correction_f = qf - rawf
        self.q0 = self.q(0.0)[0]
        self.qd0 = self.q(0.0, 1)[0]
        swing = list(SWING)
        if initial_swing_velocity == 'zero':
            self.qd0[swing] = 0.0
        elif initial_swing_velocity == 'foot_at_rest':
            _, jac = model.points_and_jacobians(self.q0, ('toe',))  # type: ignore[union-attr]
            rest = [i for i in range(N_Q) if i not in swing]
            toe_v = jac[0][:, rest] @ self.qd0[rest]
            self.qd0[swing] = -np.linalg.pinv(jac[0][:, swing]) @ toe_v
        self.qf = self.q(self.t_f)[0]
        self.qdf = self.q(self.t_f, 1)[0]

    def data_time(self, t: np.ndarray | float) -> np.ndarray:
        """Recording time of planner time ``t``."""
        return self.t_data0 + np.asarray(t, dtype=float) * self.scale

    def _raw(self, t: np.ndarray | float, deriv: int = 0) -> np.ndarray:
        return self.gait.q(self.data_time(t), deriv) * self.scale ** deriv

    def q(self, t: np.ndarray | float, deriv: int = 0) -> np.ndarray:
        """Normative configuration derivative (n, 10) at planner times ``t`` (chain rule)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        out = self._raw(t, deriv)
        blend = smoothstep(t / self.t_f, deriv) / self.t_f ** deriv
        out += self.correction0 * (deriv == 0) + np.outer(
            blend, self.correction_f - self.correction0)
        return out

    def stance_leg(self, t: np.ndarray | float) -> np.ndarray:
        """Stance-leg angles (n, 5) at planner times ``t`` (for drawing)."""
        return self.gait.stance_leg(self.data_time(t))
