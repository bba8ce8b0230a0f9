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
    )


def _inertia(seg: Segment) -> pin.Inertia:
    return pin.Inertia(seg.mass_kg, np.asarray(seg.com_m), np.diag(seg.inertia_kg_m2))


def build_pinocchio_model(params: HumanModelParams) -> pin.Model:
    """Build the Table 3 chain: three prismatic and seven revolute joints, paper frames."""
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
    bodies = {4: params.hat, 7: params.upper_leg, 8: params.lower_leg, 9: params.foot}
    parent = 0
    for i, (kind, name) in enumerate(zip(kinds, JOINT_NAMES)):
        placement = pin.SE3(np.eye(3), np.array(offsets.get(i, (0.0, 0.0, 0.0))))
        parent = model.addJoint(parent, kind, placement, name)
        if i in bodies:
            model.appendBodyToJoint(parent, _inertia(bodies[i]), here)
    points = {
        'stance_hip': (5, (0.0, 0.0, 0.0)),
        'swing_hip': (8, (0.0, 0.0, 0.0)),
        'knee': (9, (0.0, 0.0, 0.0)),
        'ankle': (10, (0.0, 0.0, 0.0)),
        'heel': (10, (-params.l_heel_m, -params.l_foot_m, 0.0)),
        'toe': (10, (params.l_toe_m, -params.l_foot_m, 0.0)),
        'hat_top': (5, (0.0, _HAT_TOP_M, 0.5 * params.l_hip_m)),
    }
    for name, (joint, offset) in points.items():
        model.addFrame(pin.Frame(name, joint, pin.SE3(np.eye(3), np.array(offset)),
                                 pin.FrameType.OP_FRAME))
    return model


class HumanModel:
    """The Pinocchio model with its data and named points (a thin, reusable wrapper)."""

    def __init__(self, params: HumanModelParams | None = None) -> None:
        self.params = params if params is not None else load_model_params()
        self.model = build_pinocchio_model(self.params)
        self.data = self.model.createData()
        self.frame_ids = {n: self.model.getFrameId(n) for n in POINT_NAMES}

    def points(self, q: np.ndarray, names: tuple[str, ...] = POINT_NAMES) -> np.ndarray:
        """World positions (len(names), 3) of named points for configuration ``q``."""
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        return np.array([self.data.oMf[self.frame_ids[n]].translation for n in names])

    def points_and_jacobians(self, q: np.ndarray, names: tuple[str, ...]
                             ) -> tuple[np.ndarray, np.ndarray]:
        """Positions (k, 3) and translational Jacobians (k, 3, 10) d p / d q of named points."""
        q = np.asarray(q, dtype=float)
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        pos = np.empty((len(names), 3))
        jac = np.empty((len(names), 3, N_Q))
        for i, n in enumerate(names):
            fid = self.frame_ids[n]
            pos[i] = self.data.oMf[fid].translation
            jac[i] = pin.getFrameJacobian(self.model, self.data, fid,
                                          pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3]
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
