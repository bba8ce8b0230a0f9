"""Geometry of PAM and POGO: the one description the plant, kinematics and controller share.

Index conventions used across the whole workcell:

* Cylinders (10): PAM left tripod 0..2, PAM right tripod 3..5, POGO left hip 6, left knee 7,
  right hip 8, right knee 9.
* Task axes (9): x, y, z [m], rotation theta, obliquity phi [rad] (PAM, the pelvis pose),
  left hip angle [rad], left knee cylinder length [m], right hip angle [rad], right knee cylinder
  length [m] (POGO). Velocities of the same axes make the 18-D state of eq. (2).

The pelvis frame has its origin at the midpoint of the two belt ball joints and orientation
``Rz(theta) @ Rx(phi) @ Ry(tilt)``; the ball joints lie on its y axis, so tilt is not observable
from the cylinder lengths (as on the real device).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pam_pogo_core.config import load_yaml, require
from pam_pogo_core.errors import ConfigError

N_CYL = 10
N_PAM_CYL = 6
N_TASK = 9
N_PAM = 5
PAM_AXES = slice(0, 5)
POGO_AXES = slice(5, 9)
TASK_AXIS_NAMES = ('x', 'y', 'z', 'rotation', 'obliquity',
                   'left_hip', 'left_knee', 'right_hip', 'right_knee')
TASK_AXIS_UNITS = ('m', 'm', 'm', 'rad', 'rad', 'rad', 'm', 'rad', 'm')
# The task axes the paper's measures name (REP 103: y left, the gait cycle's lateral axis).
LATERAL_AXIS = TASK_AXIS_NAMES.index('y')
ROTATION_AXIS = TASK_AXIS_NAMES.index('rotation')
OBLIQUITY_AXIS = TASK_AXIS_NAMES.index('obliquity')
CYLINDER_NAMES = ('pam_l1', 'pam_l2', 'pam_l3', 'pam_r1', 'pam_r2', 'pam_r3',
                  'pogo_left_hip', 'pogo_left_knee', 'pogo_right_hip', 'pogo_right_knee')
HIP_CYLINDERS = (6, 8)
KNEE_CYLINDERS = (7, 9)


@dataclass(frozen=True)
class CylinderSpec:
    """A double-acting pneumatic cylinder."""

    bore_m: float
    rod_m: float
    stroke_m: float
    min_length_m: float
    dead_volume_m3: float
    friction_n: float
    viscous_n_s_per_m: float

    @property
    def area_a_m2(self) -> float:
        """Cap-side piston area."""
        return float(np.pi * 0.25 * self.bore_m ** 2)

    @property
    def area_b_m2(self) -> float:
        """Rod-side (annular) piston area."""
        return float(np.pi * 0.25 * (self.bore_m ** 2 - self.rod_m ** 2))

    @property
    def max_length_m(self) -> float:
        return self.min_length_m + self.stroke_m


@dataclass(frozen=True)
class PlanarCylinder:
    """A cylinder across a hinge, acting in the plane normal to the hinge axis.

    ``parent`` is the mount in the parent link, ``child`` the mount in the child link, both as
    (forward, up) offsets from the hinge centre with the joint at zero. ``sign`` is +1 when a
    positive joint angle rotates the child counter-clockwise in the (forward, up) plane (hip
    flexion), -1 when clockwise (knee flexion).
    """

    parent: tuple[float, float]
    child: tuple[float, float]
    sign: float
    q_range: tuple[float, float]

    def _terms(self) -> tuple[float, float, float, float]:
        p = np.asarray(self.parent)
        c = np.asarray(self.child)
        rp, rc = float(np.hypot(*p)), float(np.hypot(*c))
        ap, ac = float(np.arctan2(p[1], p[0])), float(np.arctan2(c[1], c[0]))
        return rp, rc, ap, ac

    def length(self, q: np.ndarray | float) -> np.ndarray:
        """Cylinder length [m] at joint angle ``q`` [rad] (law of cosines)."""
        rp, rc, ap, ac = self._terms()
        delta = ac + self.sign * np.asarray(q, dtype=float) - ap
        return np.sqrt(rp * rp + rc * rc - 2.0 * rp * rc * np.cos(delta))

    def dlength_dq(self, q: np.ndarray | float) -> np.ndarray:
        """Derivative of :meth:`length` with respect to the joint angle [m/rad]."""
        rp, rc, ap, ac = self._terms()
        delta = ac + self.sign * np.asarray(q, dtype=float) - ap
        return self.sign * rp * rc * np.sin(delta) / self.length(q)

    def angle(self, length: np.ndarray | float) -> np.ndarray:
        """Joint angle [rad] from the cylinder length [m]; lengths beyond reach are clipped."""
        rp, rc, ap, ac = self._terms()
        cos_d = (rp * rp + rc * rc - np.asarray(length, dtype=float) ** 2) / (2.0 * rp * rc)
        d = np.arccos(np.clip(cos_d, -1.0, 1.0))
        mid = 0.5 * (self.q_range[0] + self.q_range[1])
        branch = np.sign(np.sin(ac + self.sign * mid - ap))
        q = self.sign * (ap - ac + branch * d)
        return (q + np.pi) % (2.0 * np.pi) - np.pi

    def check_monotonic(self, name: str) -> None:
        """Raise ConfigError if the length is not monotonic over the joint range."""
        q = np.linspace(self.q_range[0], self.q_range[1], 200)
        dl = self.dlength_dq(q)
        if not (np.all(dl > 1e-4) or np.all(dl < -1e-4)):
            raise ConfigError(f'{name}: cylinder length is not monotonic over the joint range; '
                              'move its mounts so the angle can be sensed from the length')


@dataclass(frozen=True)
class Geometry:
    """Everything geometric and pneumatic about the device, loaded from ``geometry.yaml``."""

    belt_width_m: float
    base_points_m: np.ndarray        # (6, 3) PAM cylinder base joints in pam_base
    apex_local_m: np.ndarray         # (6, 3) belt ball joint each PAM cylinder meets, pelvis frame
    pam_cylinder: CylinderSpec
    rotation_limit_rad: float
    obliquity_limit_rad: float
    hip_joint_local_m: np.ndarray    # (2, 3) left, right hip joint centres, pelvis frame
    thigh_length_m: float
    shank_length_m: float
    hip_abduction_range_rad: tuple[float, float]
    hip_flexion_range_rad: tuple[float, float]
    knee_flexion_range_rad: tuple[float, float]
    hip_cylinder: PlanarCylinder
    knee_cylinder: PlanarCylinder
    hip_parent_m: tuple[float, float]   # hip cylinder mount on the orthosis, from the hip joint
    hip_child_m: tuple[float, float]    # on the thigh, from the hip joint
    knee_parent_m: tuple[float, float]  # on the thigh, from the hip joint
    knee_child_m: tuple[float, float]   # on the shank, from the knee joint
    pogo_cylinder: CylinderSpec
    pneumatics: dict

    # -- per-cylinder arrays (index order of the module docstring) --
    def cylinder_spec(self, i: int) -> CylinderSpec:
        return self.pam_cylinder if i < N_PAM_CYL else self.pogo_cylinder

    @property
    def area_a_m2(self) -> np.ndarray:
        return np.array([self.cylinder_spec(i).area_a_m2 for i in range(N_CYL)])

    @property
    def area_b_m2(self) -> np.ndarray:
        return np.array([self.cylinder_spec(i).area_b_m2 for i in range(N_CYL)])

    @property
    def min_length_m(self) -> np.ndarray:
        return np.array([self.cylinder_spec(i).min_length_m for i in range(N_CYL)])

    @property
    def max_length_m(self) -> np.ndarray:
        return np.array([self.cylinder_spec(i).max_length_m for i in range(N_CYL)])

    @property
    def dead_volume_m3(self) -> np.ndarray:
        return np.array([self.cylinder_spec(i).dead_volume_m3 for i in range(N_CYL)])

    @property
    def supply_pressure_pa(self) -> float:
        """Absolute supply pressure."""
        p = self.pneumatics
        return float(p['supply_pressure_gauge_pa'] + p['atmosphere_pa'])

    @property
    def atmosphere_pa(self) -> float:
        return float(self.pneumatics['atmosphere_pa'])


def _vec(data: dict, key: str, where: str, shape: tuple[int, ...]) -> np.ndarray:
    arr = np.asarray(require(data, key, where), dtype=float)
    if arr.shape != shape or not np.all(np.isfinite(arr)):
        raise ConfigError(f'{where}.{key}: expected finite values of shape {shape}, got {arr.shape}')
    return arr


def _cyl(data: dict, where: str) -> CylinderSpec:
    spec = CylinderSpec(**{k: float(require(data, k, where)) for k in (
        'bore_m', 'rod_m', 'stroke_m', 'min_length_m', 'dead_volume_m3', 'friction_n',
        'viscous_n_s_per_m')})
    if not 0 < spec.rod_m < spec.bore_m or spec.stroke_m <= 0 or spec.min_length_m <= 0:
        raise ConfigError(f'{where}: need 0 < rod < bore, stroke > 0, min_length > 0')
    return spec


def _range(data: dict, key: str, where: str) -> tuple[float, float]:
    lo, hi = _vec(data, key, where, (2,))
    if not lo < hi:
        raise ConfigError(f'{where}.{key}: lower bound must be below upper bound')
    return float(lo), float(hi)


def load_geometry(path: Path | str = 'geometry.yaml') -> Geometry:
    """Load and validate the device geometry.

    Raises:
        ConfigError: a missing or invalid value, naming it.
    """
    data = load_yaml(path)
    pam = require(data, 'pam', str(path))
    pogo = require(data, 'pogo', str(path))
    pneu = dict(require(data, 'pneumatics', str(path)))
    for k in ('supply_pressure_gauge_pa', 'atmosphere_pa', 'temperature_k', 'gamma',
              'gas_constant_j_per_kg_k', 'discharge_coefficient', 'valve_orifice_area_m2',
              'vent_orifice_area_m2', 'valve_time_constant_s'):
        v = float(require(pneu, k, 'pneumatics'))
        if not np.isfinite(v) or v <= 0:
            raise ConfigError(f'pneumatics.{k} must be positive, got {v}')
        pneu[k] = v
    width = float(require(pam, 'belt_width_m', 'pam'))
    if width <= 0:
        raise ConfigError('pam.belt_width_m must be positive')
    left = _vec(pam, 'left_base_points_m', 'pam', (3, 3))
    mirror = np.array([1.0, -1.0, 1.0])
    base = np.vstack([left, left * mirror])
    apex = np.zeros((6, 3))
    apex[:3, 1] = 0.5 * width
    apex[3:, 1] = -0.5 * width
    stops = require(pam, 'hard_stops', 'pam')
    hip = _vec(pogo, 'hip_joint_m', 'pogo', (3,))
    thigh = float(require(pogo, 'thigh_length_m', 'pogo'))
    shank = float(require(pogo, 'shank_length_m', 'pogo'))
    hip_parent = tuple(_vec(pogo, 'hip_cylinder_parent_m', 'pogo', (2,)))
    hip_child = tuple(_vec(pogo, 'hip_cylinder_child_m', 'pogo', (2,)))
    knee_parent = tuple(_vec(pogo, 'knee_cylinder_parent_m', 'pogo', (2,)))
    knee_child = tuple(_vec(pogo, 'knee_cylinder_child_m', 'pogo', (2,)))
    flex = _range(pogo, 'hip_flexion_range_rad', 'pogo')
    knee = _range(pogo, 'knee_flexion_range_rad', 'pogo')
    hip_cyl = PlanarCylinder(hip_parent, hip_child, +1.0, flex)
    # The knee cylinder's thigh mount is given from the hip; the hinge is the knee joint.
    knee_cyl = PlanarCylinder((knee_parent[0], knee_parent[1] + thigh), knee_child, -1.0, knee)
    geom = Geometry(
        belt_width_m=width, base_points_m=base, apex_local_m=apex,
        pam_cylinder=_cyl(require(pam, 'cylinder', 'pam'), 'pam.cylinder'),
        rotation_limit_rad=float(require(stops, 'rotation_rad', 'pam.hard_stops')),
        obliquity_limit_rad=float(require(stops, 'obliquity_rad', 'pam.hard_stops')),
        hip_joint_local_m=np.vstack([hip, hip * mirror]),
        thigh_length_m=thigh, shank_length_m=shank,
        hip_abduction_range_rad=_range(pogo, 'hip_abduction_range_rad', 'pogo'),
        hip_flexion_range_rad=flex, knee_flexion_range_rad=knee,
        hip_cylinder=hip_cyl, knee_cylinder=knee_cyl,
        hip_parent_m=hip_parent, hip_child_m=hip_child,
        knee_parent_m=knee_parent, knee_child_m=knee_child,
        pogo_cylinder=_cyl(require(pogo, 'cylinder', 'pogo'), 'pogo.cylinder'),
        pneumatics=pneu,
    )
    hip_cyl.check_monotonic('pogo hip cylinder')
    knee_cyl.check_monotonic('pogo knee cylinder')
    neutral = pam_lengths(geom, np.zeros(5))
    lo, hi = geom.pam_cylinder.min_length_m, geom.pam_cylinder.max_length_m
    if np.any(neutral <= lo) or np.any(neutral >= hi):
        raise ConfigError(f'pam: neutral-pose cylinder lengths {np.round(neutral, 3)} outside the '
                          f'stroke [{lo}, {hi}] m')
    return geom


def pelvis_rotation(theta: float, phi: float, tilt: float = 0.0) -> np.ndarray:
    """Rotation matrix of the pelvis frame: Rz(theta) @ Rx(phi) @ Ry(tilt)."""
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(phi), np.sin(phi)
    cy, sy = np.cos(tilt), np.sin(tilt)
    rz = np.array([[ct, -st, 0.0], [st, ct, 0.0], [0.0, 0.0, 1.0]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cp, -sp], [0.0, sp, cp]])
    ry = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
    return rz @ rx @ ry


def apex_points(geom: Geometry, pose: np.ndarray, tilt: float = 0.0) -> np.ndarray:
    """World positions (6, 3) of the ball joint each PAM cylinder meets, for a 5-DOF pose."""
    pose = np.asarray(pose, dtype=float)
    rot = pelvis_rotation(pose[3], pose[4], tilt)
    return pose[:3] + geom.apex_local_m @ rot.T


def pam_lengths(geom: Geometry, pose: np.ndarray, tilt: float = 0.0) -> np.ndarray:
    """Lengths (6,) of the PAM cylinders for pelvis pose (x, y, z, theta, phi)."""
    return np.linalg.norm(apex_points(geom, pose, tilt) - geom.base_points_m, axis=1)


def pam_length_jacobian(geom: Geometry, pose: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    """d lengths / d pose (6, 5) of the PAM cylinders at a 5-DOF pose (central differences)."""
    pose = np.asarray(pose, dtype=float)
    jac = np.empty((N_PAM_CYL, 5))
    for j in range(5):
        dp = np.zeros(5)
        dp[j] = eps
        jac[:, j] = (pam_lengths(geom, pose + dp) - pam_lengths(geom, pose - dp)) / (2 * eps)
    return jac


def pam_capability(geom: Geometry, target: np.ndarray, *, pose: np.ndarray | None = None,
                   rows: np.ndarray | None = None, supply_gauge_pa: float | None = None
                   ) -> float:
    """Largest multiple t of ``target`` that PAM can produce at ``pose`` (section II.A.1).

    The linear program: maximise t subject to ``rows J^T f = t target`` and
    ``-p_s A_b <= f_i <= p_s A_a`` for every cylinder (gauge supply on one side, atmosphere on
    the other), with J the length Jacobian of the six PAM cylinders, so ``J^T f`` is the
    generalized force on the five PAM axes (N along x, y, z; N m about rotation and
    obliquity). ``rows`` (m, 5) picks what is asked of it (default the identity: a whole
    wrench; :func:`pam_pogo_core.planner.device.stance_hip_capability` asks for moments about
    the stance hip and leaves the net force free). ``t >= 1``: PAM can produce ``target``.

    Raises:
        ValueError: a zero or non-finite target, or rows of the wrong shape.
        RuntimeError: the LP solver failed.
    """
    from scipy.optimize import linprog

    w = np.asarray(target, dtype=float)
    rows = np.eye(5) if rows is None else np.asarray(rows, dtype=float)
    if rows.ndim != 2 or rows.shape[1] != 5 or w.shape != (rows.shape[0],):
        raise ValueError(f'need rows (m, 5) and a target (m,), got {rows.shape} and {w.shape}')
    if not np.all(np.isfinite(w)) or not np.any(w):
        raise ValueError(f'target must be finite and non-zero, got {target!r}')
    pose = np.zeros(5) if pose is None else np.asarray(pose, dtype=float)
    ps = (geom.supply_pressure_pa - geom.atmosphere_pa) if supply_gauge_pa is None \
        else float(supply_gauge_pa)
    a_eq = np.hstack([rows @ pam_length_jacobian(geom, pose).T, -w[:, None]])
    cost = np.zeros(N_PAM_CYL + 1)
    cost[-1] = -1.0
    spec = geom.pam_cylinder
    bounds = [(-ps * spec.area_b_m2, ps * spec.area_a_m2)] * N_PAM_CYL + [(0.0, None)]
    res = linprog(cost, A_eq=a_eq, b_eq=np.zeros(w.size), bounds=bounds, method='highs')
    if not res.success:
        raise RuntimeError(f'force capability LP failed: {res.message}')
    return float(res.x[-1])


def cylinder_lengths(geom: Geometry, task: np.ndarray) -> np.ndarray:
    """Lengths (10,) of every cylinder for a 9-D task position (inverse kinematics)."""
    task = np.asarray(task, dtype=float)
    out = np.empty(N_CYL)
    out[:N_PAM_CYL] = pam_lengths(geom, task[PAM_AXES])
    out[list(HIP_CYLINDERS)] = geom.hip_cylinder.length(task[[5, 7]])
    out[list(KNEE_CYLINDERS)] = task[[6, 8]]
    return out
