"""The 10-DOF human model of Wang, Bobrow & Reinkensmeyer (2005), built in Pinocchio.

Frames are the paper's (Fig. 2): x forward, y up, z lateral toward the swing (right) leg; gravity
acts along -y. Joint order is the paper's q1..q10 (Table 3), Pinocchio index = paper index - 1:

====  =========================================  =====================  ==========
 q     joint                                      axis (screw, Table 3)  driven by
====  =========================================  =====================  ==========
 q1    stance hip translation                     S_tx                   prescribed
 q2    stance hip translation                     S_ty                   prescribed
 q3    stance hip translation                     S_tz                   prescribed
 q4    stance hip swivel (ext/internal rotation)  S_ry                   robot
 q5    stance hip lateral tilt (ab/adduction)     S_rx                   robot
 q6    swing hip ab/adduction (+ adduction)       S_rx                   passive/actuated
 q7    swing hip rotation (+ internal)            S_ry                   passive/actuated
 q8    swing hip flexion (+ flexion)              S_rz                   passive/actuated
 q9    swing knee (- flexion)                     S_rz                   passive/actuated
 q10   swing ankle (+ dorsiflexion)               S_rz                   passive/actuated
====  =========================================  =====================  ==========

The head, arms, trunk and pelvis (HAT) form one body carried by q5; the swing hip sits at
``(0, 0, l_hip)`` in that body. Lengths are Table 1, inertial properties Table 2
(``config/planner/model.yaml``).

The HAT option of the paper's discussion (``hat='lumbar'``): the HAT is split at a lumbar
(sacral-pelvic) joint into the pelvis, carried by q5 as before, and the upper trunk, carried by
two hinges at the lumbar joint, lateral bending about x then flexion/extension about z
(Pinocchio joints 11 and 12, children of q5). The person's trunk muscles set the lumbar angles
from the pelvis's lateral tilt q5 (flexion stays 0; the trunk swivels with the pelvis, there is
no axial lumbar joint), in one of two ways (``lumbar.trunk``):

* ``still`` (default): the upper trunk's centre of mass keeps its lateral position as the pelvis
  tilts, to first order: the lumbar joint, ``y_j`` above the stance hip, moves sideways by
  ``y_j q5``; the trunk tilts by ``-y_j q5 / h_c`` about its own centre of mass ``h_c`` above the
  joint, so lateral bending = ``-(1 + y_j / h_c) q5``. This is the paper's argument (section 4):
  the rigid HAT's torques come from its mass centre moving "in a circle about the rotation
  axis", which the lumbar and mid-thoracic freedom of a real trunk avoids.
* ``upright``: the trunk keeps its orientation, lateral bending = ``-q5``; its centre of mass
  still rides sideways with the lumbar joint.

The lumbar angles are thus linear in the paper's ten coordinates,
``q_full = G q`` (:attr:`HumanModel.coupling`), and the robot's stance-hip torques are the rows
q4, q5 of the full inverse dynamics: the lumbar torque is the person's, internal to the subtree
that q5 carries. The split keeps Table 2's HAT exactly (the two bodies' mass, centre of mass and
inertia sum to it), so with the lumbar joint locked the model is the paper's.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from pam_pogo_core.config import load_yaml, require
from pam_pogo_core.errors import ConfigError

N_Q = 10
#: Pinocchio indices of the prescribed stance-hip translations q1..q3.
TRANSLATION = (0, 1, 2)
#: Pinocchio indices of the robot-driven stance-hip rotations q4, q5.
STANCE_ROTATION = (3, 4)
#: Pinocchio indices of the swing-leg joints q6..q10.
SWING = (5, 6, 7, 8, 9)
JOINT_NAMES = ('q1_stance_hip_x', 'q2_stance_hip_y', 'q3_stance_hip_z',
               'q4_stance_hip_swivel', 'q5_stance_hip_lateral_tilt',
               'q6_swing_hip_adduction', 'q7_swing_hip_internal_rotation',
               'q8_swing_hip_flexion', 'q9_swing_knee', 'q10_swing_ankle')
#: Points of the model the planner and the plots use, as named frames.
POINT_NAMES = ('stance_hip', 'swing_hip', 'knee', 'ankle', 'heel', 'toe', 'hat_top')
_HAT_TOP_M = 0.60   # drawing only: a point on the trunk above the pelvis centre


@dataclass(frozen=True)
class Segment:
    """Inertial properties of one body (Table 2)."""

    mass_kg: float
    inertia_kg_m2: tuple[float, float, float]   # principal, about the centre of mass
    com_m: tuple[float, float, float]           # in the segment's joint frame


@dataclass(frozen=True)
class HumanModelParams:
    """Table 1 lengths, Table 2 segments and gravity."""

    l_hip_m: float
    l_upper_leg_m: float
    l_lower_leg_m: float
    l_foot_m: float
    l_toe_m: float
    l_heel_m: float
    hat: Segment
    upper_leg: Segment
    lower_leg: Segment
    foot: Segment
    gravity_m_s2: float = 9.81
    lumbar: LumbarParams | None = None


@dataclass(frozen=True)
class LumbarParams:
    """The lumbar-joint option: where L5/S1 is and what the pelvis alone weighs.

    ``joint_m`` and ``pelvis.com_m`` are in the HAT frame from the stance hip; the upper trunk
    is Table 2's HAT minus the pelvis (:func:`split_hat`).
    """

    joint_m: tuple[float, float, float]
    pelvis: Segment
    trunk: str = 'still'    # 'still' or 'upright' (module docstring)


def _positive(value: object, where: str) -> float:
    v = float(value)  # type: ignore[arg-type]
    if not np.isfinite(v) or v <= 0:
        raise ConfigError(f'{where} must be a positive number, got {value!r}')
    return v


def _segment(data: dict, where: str) -> Segment:
    inertia = np.asarray(require(data, 'inertia_kg_m2', where), dtype=float)
    com = np.asarray(require(data, 'com_m', where), dtype=float)
    if inertia.shape != (3,) or np.any(inertia <= 0) or not np.all(np.isfinite(inertia)):
        raise ConfigError(f'{where}.inertia_kg_m2: need three positive principal inertias')
    if com.shape != (3,) or not np.all(np.isfinite(com)):
        raise ConfigError(f'{where}.com_m: need a finite 3-vector')
    return Segment(_positive(require(data, 'mass_kg', where), f'{where}.mass_kg'),
                   tuple(inertia), tuple(com))  # type: ignore[arg-type]


def _vector(data: dict, key: str, where: str) -> tuple[float, float, float]:
    v = np.asarray(require(data, key, where), dtype=float)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ConfigError(f'{where}.{key}: need a finite 3-vector')
    return tuple(v)  # type: ignore[return-value]


def _lumbar(data: dict | None) -> LumbarParams | None:
    if data is None:
        return None
    trunk = str(data.get('trunk', 'still'))
    if trunk not in TRUNKS:
        raise ConfigError(f'lumbar.trunk must be one of {TRUNKS}, got {trunk!r}')
    return LumbarParams(joint_m=_vector(data, 'joint_m', 'lumbar'),
                        pelvis=_segment(require(data, 'pelvis', 'lumbar'), 'lumbar.pelvis'),
                        trunk=trunk)


def load_model_params(path: Path | str = 'planner/model.yaml') -> HumanModelParams:
    """Load Table 1/2 values from YAML.

    Raises:
        ConfigError: a missing or invalid value, naming it.
    """
    data = load_yaml(path)
    lengths = require(data, 'lengths_m', str(path))
    segs = require(data, 'segments', str(path))
    ln = {k: _positive(require(lengths, k, 'lengths_m'), f'lengths_m.{k}')
          for k in ('hip', 'upper_leg', 'lower_leg', 'foot', 'toe', 'heel')}
    return HumanModelParams(
        l_hip_m=ln['hip'], l_upper_leg_m=ln['upper_leg'], l_lower_leg_m=ln['lower_leg'],
        l_foot_m=ln['foot'], l_toe_m=ln['toe'], l_heel_m=ln['heel'],
        hat=_segment(require(segs, 'hat', 'segments'), 'segments.hat'),
        upper_leg=_segment(require(segs, 'upper_leg', 'segments'), 'segments.upper_leg'),
        lower_leg=_segment(require(segs, 'lower_leg', 'segments'), 'segments.lower_leg'),
        foot=_segment(require(segs, 'foot', 'segments'), 'segments.foot'),
        gravity_m_s2=_positive(data.get('gravity_m_s2', 9.81), 'gravity_m_s2'),
        lumbar=_lumbar(data.get('lumbar')),
    )


def _parallel_axis(mass: float, d: np.ndarray) -> np.ndarray:
    return mass * (float(d @ d) * np.eye(3) - np.outer(d, d))


def split_hat(params: HumanModelParams) -> tuple[pin.Inertia, pin.Inertia]:
    """Pelvis and upper-trunk inertias of the lumbar option, each about its own joint.

    The pelvis is given (``lumbar.pelvis``, in the stance-hip frame); the upper trunk is what
    remains of Table 2's HAT (mass, first and second moments), expressed about L5/S1.

    Raises:
        ConfigError: no ``lumbar`` section, or a pelvis that leaves the trunk no positive mass
            or a non-positive-definite inertia.
    """
    lum = params.lumbar
    if lum is None:
        raise ConfigError('model.yaml has no lumbar section (needed for hat: lumbar)')
    hat, pel = params.hat, lum.pelvis
    m_t = hat.mass_kg - pel.mass_kg
    if m_t <= 0:
        raise ConfigError(f'lumbar.pelvis.mass_kg {pel.mass_kg} leaves the upper trunk no mass '
                          f'(HAT {hat.mass_kg} kg)')
    c_h, c_p = np.asarray(hat.com_m), np.asarray(pel.com_m)
    c_t = (hat.mass_kg * c_h - pel.mass_kg * c_p) / m_t
    i_t = (np.diag(hat.inertia_kg_m2) + _parallel_axis(hat.mass_kg, c_h - c_t)
           - np.diag(pel.inertia_kg_m2) - _parallel_axis(pel.mass_kg, c_p - c_t))
    if np.linalg.eigvalsh(i_t).min() <= 0:
        raise ConfigError('lumbar.pelvis inertia leaves the upper trunk a non-positive-definite '
                          'inertia: the pelvis cannot hold that much of the HAT')
    joint = np.asarray(lum.joint_m)
    return (pin.Inertia(pel.mass_kg, c_p, np.diag(pel.inertia_kg_m2)),
            pin.Inertia(m_t, c_t - joint, i_t))


def _inertia(seg: Segment) -> pin.Inertia:
    return pin.Inertia(seg.mass_kg, np.asarray(seg.com_m), np.diag(seg.inertia_kg_m2))


HATS = ('rigid', 'lumbar')
TRUNKS = ('still', 'upright')
#: Pinocchio q indices of the lumbar option's lateral bending and flexion joints.
LUMBAR = (10, 11)


def build_pinocchio_model(params: HumanModelParams, hat: str = 'rigid') -> pin.Model:
    """Build the Table 3 chain: three prismatic and seven revolute joints, paper frames.

    With ``hat='lumbar'`` the HAT body is the pelvis and two lumbar hinges carrying the upper
    trunk follow as joints 11 and 12 (see the module docstring).
    """
    if hat not in HATS:
        raise ConfigError(f'hat must be one of {HATS}, got {hat!r}')
    model = pin.Model()
    model.name = 'wang2005_human'
    model.gravity = pin.Motion(np.array([0.0, -params.gravity_m_s2, 0.0, 0.0, 0.0, 0.0]))
    here = pin.SE3.Identity()
    kinds = (pin.JointModelPX(), pin.JointModelPY(), pin.JointModelPZ(),
             pin.JointModelRY(), pin.JointModelRX(),
             pin.JointModelRX(), pin.JointModelRY(), pin.JointModelRZ(),
             pin.JointModelRZ(), pin.JointModelRZ())
    offsets = {5: (0.0, 0.0, params.l_hip_m), 8: (0.0, -params.l_upper_leg_m, 0.0),
               9: (0.0, -params.l_lower_leg_m, 0.0)}
    bodies = {4: _inertia(params.hat), 7: _inertia(params.upper_leg),
              8: _inertia(params.lower_leg), 9: _inertia(params.foot)}
    if hat == 'lumbar':
        bodies[4], trunk = split_hat(params)
    parent = 0
    for i, (kind, name) in enumerate(zip(kinds, JOINT_NAMES)):
        placement = pin.SE3(np.eye(3), np.array(offsets.get(i, (0.0, 0.0, 0.0))))
        parent = model.addJoint(parent, kind, placement, name)
        if i in bodies:
            model.appendBodyToJoint(parent, bodies[i], here)
    hat_joint, hat_top = 5, np.array((0.0, _HAT_TOP_M, 0.5 * params.l_hip_m))
    if hat == 'lumbar':
        joint = np.array(params.lumbar.joint_m)  # type: ignore[union-attr]
        bend = model.addJoint(5, pin.JointModelRX(), pin.SE3(np.eye(3), joint),
                              'q11_lumbar_lateral_bending')
        hat_joint = model.addJoint(bend, pin.JointModelRZ(), pin.SE3.Identity(),
                                   'q12_lumbar_flexion')
        model.appendBodyToJoint(hat_joint, trunk, here)
        hat_top = hat_top - joint
    points = {
        'stance_hip': (5, (0.0, 0.0, 0.0)),
        'swing_hip': (8, (0.0, 0.0, 0.0)),
        'knee': (9, (0.0, 0.0, 0.0)),
        'ankle': (10, (0.0, 0.0, 0.0)),
        'heel': (10, (-params.l_heel_m, -params.l_foot_m, 0.0)),
        'toe': (10, (params.l_toe_m, -params.l_foot_m, 0.0)),
        'hat_top': (hat_joint, hat_top),
    }
    for name, (joint, offset) in points.items():
        model.addFrame(pin.Frame(name, joint, pin.SE3(np.eye(3), np.array(offset)),
                                 pin.FrameType.OP_FRAME))
    return model


def lumbar_bend_ratio(params: HumanModelParams) -> float:
    """Lumbar lateral bending per radian of pelvic tilt q5 (its negative; module docstring)."""
    lum = params.lumbar
    if lum is None:
        raise ConfigError('model.yaml has no lumbar section (needed for hat: lumbar)')
    if lum.trunk == 'upright':
        return 1.0
    h_c = float(split_hat(params)[1].lever[1])
    if h_c <= 0:
        raise ConfigError('lumbar: the upper trunk\'s centre of mass must lie above the joint')
    return 1.0 + lum.joint_m[1] / h_c


class HumanModel:
    """The Pinocchio model with its data and named points (a thin, reusable wrapper).

    Everything takes and returns the paper's ten coordinates; with the lumbar HAT the two
    lumbar joints follow them through :attr:`coupling` (``q_full = coupling @ q``) and the
    dynamics below return the rows of q1..q10 with derivatives taken along the coupling.
    """

    def __init__(self, params: HumanModelParams | None = None, hat: str = 'rigid') -> None:
        self.params = params if params is not None else load_model_params()
        self.hat = hat
        self.model = build_pinocchio_model(self.params, hat)
        self.data = self.model.createData()
        self.frame_ids = {n: self.model.getFrameId(n) for n in POINT_NAMES}
        self.coupling = np.zeros((self.model.nq, N_Q))
        self.coupling[:N_Q] = np.eye(N_Q)
        if hat == 'lumbar':
            self.coupling[LUMBAR[0], STANCE_ROTATION[1]] = -lumbar_bend_ratio(self.params)
        self._coupled = hat != 'rigid'

    def full(self, q: np.ndarray) -> np.ndarray:
        """The Pinocchio configuration (or velocity, acceleration) for paper coordinates q."""
        q = np.asarray(q, dtype=float)
        return self.coupling @ q if self._coupled else q

    def rnea(self, data: pin.Data, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Joint torques (10,) of q1..q10 (the lumbar torque is the person's, left out)."""
        if not self._coupled:
            return pin.rnea(self.model, data, q, v, a)
        return pin.rnea(self.model, data, self.full(q), self.full(v), self.full(a))[:N_Q]

    def crba(self, data: pin.Data, q: np.ndarray) -> np.ndarray:
        """d tau / d qdd (10, 10) along the coupling (the mass matrix for the rigid HAT)."""
        if not self._coupled:
            return pin.crba(self.model, data, q)
        return pin.crba(self.model, data, self.full(q))[:N_Q] @ self.coupling

    def rnea_derivatives(self, data: pin.Data, q: np.ndarray, v: np.ndarray, a: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """tau (10,) and its derivatives by q, v and a (10, 10 each) along the coupling."""
        if not self._coupled:
            dq, dv, da = pin.computeRNEADerivatives(self.model, data, q, v, a)
            return data.tau, dq, dv, da
        dq, dv, da = pin.computeRNEADerivatives(self.model, data, self.full(q), self.full(v),
                                                self.full(a))
        g = self.coupling
        return data.tau[:N_Q], dq[:N_Q] @ g, dv[:N_Q] @ g, da[:N_Q] @ g

    def points(self, q: np.ndarray, names: tuple[str, ...] = POINT_NAMES) -> np.ndarray:
        """World positions (len(names), 3) of named points for configuration ``q``."""
        pin.framesForwardKinematics(self.model, self.data, self.full(q))
        return np.array([self.data.oMf[self.frame_ids[n]].translation for n in names])

    def points_and_jacobians(self, q: np.ndarray, names: tuple[str, ...]
                             ) -> tuple[np.ndarray, np.ndarray]:
        """Positions (k, 3) and translational Jacobians (k, 3, 10) d p / d q of named points."""
        pin.computeJointJacobians(self.model, self.data, self.full(q))
        pin.updateFramePlacements(self.model, self.data)
        pos = np.empty((len(names), 3))
        jac = np.empty((len(names), 3, N_Q))
        for i, n in enumerate(names):
            fid = self.frame_ids[n]
            pos[i] = self.data.oMf[fid].translation
            j = pin.getFrameJacobian(self.model, self.data, fid,
                                     pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3]
            jac[i] = j @ self.coupling if self._coupled else j
        return pos, jac

    def trajectory_points(self, q: np.ndarray, names: tuple[str, ...] = POINT_NAMES
                          ) -> np.ndarray:
        """Positions (N, len(names), 3) along a trajectory of configurations (N, 10)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        return np.stack([self.points(row, names) for row in q])


def hat_rotation(q4: np.ndarray | float, q5: np.ndarray | float) -> np.ndarray:
    """Orientation of the HAT, Ry(q4) Rx(q5) (Table 3 order), shape (..., 3, 3)."""
    q4 = np.asarray(q4, dtype=float)
    q5 = np.asarray(q5, dtype=float)
    c4, s4, c5, s5 = np.cos(q4), np.sin(q4), np.cos(q5), np.sin(q5)
    z = np.zeros_like(c4 * c5)
    o = np.ones_like(z)
    ry = np.stack([np.stack([c4 * o, z, s4 * o], -1), np.stack([z, o, z], -1),
                   np.stack([-s4 * o, z, c4 * o], -1)], -2)
    rx = np.stack([np.stack([o, z, z], -1), np.stack([z, c5 * o, -s5 * o], -1),
                   np.stack([z, s5 * o, c5 * o], -1)], -2)
    return ry @ rx
