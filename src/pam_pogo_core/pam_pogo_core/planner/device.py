"""What PAM can do for a plan: the stance-hip torques it can produce and the SetMode check.

The planner's robot drives the stance hip's swivel q4 and lateral tilt q5 (Wang et al. 2005).
PAM acts on the pelvis belt; the stance leg holds the stance hip, so any force PAM puts on the
belt turns the pelvis about the stance hip as well as any moment. The torque PAM can produce
about the stance hip's two axes in a pose is therefore the linear program

    maximise t  subject to  A(pose) J(pose)^T f = t (tau4, tau5),
                            -p_s A_b <= f_i <= p_s A_a  (each of the six PAM cylinders)

with J the cylinders' length Jacobian (generalized belt forces ``Q = J^T f``: x, y, z force,
moments about rotation and obliquity) and A the two rows that take Q to moments about the
stance hip's vertical axis and its forward axis (``Q_rot + z . (r x F)``, ``Q_obl + x' . (r x
F)``, r from the stance hip to the belt origin); the net force goes into the stance leg. It is
:func:`pam_pogo_core.geometry.pam_capability`'s LP with the stance hip as the pivot.

Frames: the planner's paper axes map to the workcell's REP 103 axes as in ``export.py``
(rotation = q4, obliquity = q5); the stance (left) hip sits ``l_hip / 2`` to the left (+y) of
the belt origin, the midpoint of the hips.
"""
from __future__ import annotations

import numpy as np

from pam_pogo_core.geometry import Geometry, pam_capability, pelvis_rotation
from pam_pogo_core.planner.model import LUMBAR

#: Directions (tau4, tau5) whose capabilities bound the box :func:`torque_limits` returns.
_BOX_DIRECTIONS = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])


def stance_hip_capability(geom: Geometry, torque: np.ndarray, pose: np.ndarray,
                          l_hip_m: float, supply_gauge_pa: float | None = None) -> float:
    """Largest multiple t of stance-hip torques (tau4, tau5) [N m] PAM can produce at ``pose``.

    ``t >= 1``: PAM can produce ``torque`` there (module docstring). ``pose`` is the belt's
    5-DOF pose (x, y, z, rotation, obliquity).

    Raises:
        ValueError: a zero or non-finite torque.
        RuntimeError: the LP solver failed.
    """
    tau = np.asarray(torque, dtype=float)
    if tau.shape != (2,):
        raise ValueError(f'torque must be (tau4, tau5), got {torque!r}')
    pose = np.asarray(pose, dtype=float)
    rot = pelvis_rotation(pose[3], pose[4], 0.0)
    r = rot @ np.array([0.0, -0.5 * l_hip_m, 0.0])          # stance hip -> belt origin
    z = np.array([0.0, 0.0, 1.0])
    x_after_rotation = np.array([np.cos(pose[3]), np.sin(pose[3]), 0.0])
    rows = np.zeros((2, 5))
    rows[0, :3], rows[0, 3] = np.cross(z, r), 1.0
    rows[1, :3], rows[1, 4] = np.cross(x_after_rotation, r), 1.0
    return pam_capability(geom, tau, pose=pose, rows=rows, supply_gauge_pa=supply_gauge_pa)


def torque_limits(geom: Geometry, l_hip_m: float, margin: float) -> np.ndarray:
    """Symmetric limits (|tau4|, |tau5|) [N m] for the optimiser at the neutral pose.

    The box is inscribed in PAM's capability polygon: its aspect is that of the two one-axis
    capabilities (the smaller sign of each), scaled until all four corners are feasible, then
    by ``margin`` for the poses away from neutral (the plan is checked pose by pose with
    :func:`capability_along`).
    """
    zero = np.zeros(5)
    caps = np.array([stance_hip_capability(geom, d, zero, l_hip_m) for d in _BOX_DIRECTIONS])
    axes = np.array([min(caps[0], caps[1]), min(caps[2], caps[3])])
    corner = min(stance_hip_capability(geom, axes * s, zero, l_hip_m)
                 for s in ((1, 1), (1, -1), (-1, 1), (-1, -1)))
    return margin * min(corner, 1.0) * axes


def capability_along(geom: Geometry, torque: np.ndarray, poses: np.ndarray, l_hip_m: float
                     ) -> np.ndarray:
    """Per sample, the plan's demand over PAM's capability (> 1: beyond it; 0: no torque).

    Args:
        torque: (n, 2) stance-hip torques (tau4, tau5) [N m].
        poses: (n, 5) belt poses at those samples.
    """
    torque = np.atleast_2d(np.asarray(torque, dtype=float))
    out = np.zeros(torque.shape[0])
    for i, (tau, pose) in enumerate(zip(torque, poses)):
        if np.any(tau):
            out[i] = 1.0 / stance_hip_capability(geom, tau, pose, l_hip_m)
    return out


def device_report(rollout, reference, model, geom: Geometry, *, samples: int = 200,
                  every: int = 5, safety_file: str = 'safety.yaml') -> dict:
    """How a planned swing fits PAM: SetMode's replay check, force capability, lumbar.

    Args:
        rollout: the planned swing (:class:`~pam_pogo_core.planner.problem.Rollout`).
        reference: its :class:`~pam_pogo_core.planner.normative.SwingReference`.
        model: the :class:`~pam_pogo_core.planner.model.HumanModel` it was planned with.
        geom: the workcell geometry.
        samples: samples per exported cycle (as ``pam-pogo plan --samples``).
        every: evaluate the capability LP on every ``every``-th integration step.
        safety_file: the safety node's parameters (the replay node's ``safety_file``): its
            hard-stop and over-speed limits.

    Returns:
        ``workspace_refusal``: SetMode's reason to refuse the exported cycle at amplitude 1
        and offset 0 (:func:`pam_pogo_core.replay.replay_problem`), or None when it passes;
        ``speed_ceiling``: the replay timer's top speed for it [x f0] and
        ``speed_ceiling_axis`` (the axis whose over-speed limit sets it, '' for the default
        ``max_speed_ratio``); ``capability_ratio_max``: the largest demand
        over capability along the swing (> 1: PAM cannot produce the torques) and
        ``capability_ratio_max_t_s``; ``lumbar_bending_max_deg`` for the lumbar HAT (else
        None).
    """
    from pam_pogo_core.geometry import TASK_AXIS_NAMES
    from pam_pogo_core.phase import ReplaySettings, speed_ceiling
    from pam_pogo_core.planner.export import planned_cycle, task_vectors
    from pam_pogo_core.replay import ShapingLimits, replay_problem
    from pam_pogo_core.safety import config_from_file

    traj, report = planned_cycle(rollout, reference, model, samples=samples, geometry=geom)
    n_task = traj.position.shape[1]
    limits = ShapingLimits(max_amplitude_scale=1.0, max_offset_m=np.inf,
                           max_offset_rad=np.inf).with_safety(config_from_file(safety_file))
    top = ReplaySettings().max_speed_ratio
    ones = np.ones(n_task)
    refusal = replay_problem(traj, ones, np.zeros(n_task), pogo=False, limits=limits,
                             geometry=geom, max_speed_ratio=top)
    ceiling, axis = speed_ceiling(traj, ones, pogo=False,
                                  velocity_limit=limits.reference_velocity_limit(),
                                  max_speed_ratio=top)
    k = np.arange(0, rollout.t.size, every)
    poses = task_vectors(rollout.q[k], reference.stance_leg(rollout.t[k]), model, geom)[:, :5]
    poses[:, :3] -= report.translation_mean_m
    ratio = capability_along(geom, rollout.tau[k][:, 3:5], poses, model.params.l_hip_m)
    worst = int(np.argmax(ratio))
    bend = None
    if model.hat == 'lumbar':
        bending = (rollout.q @ model.coupling.T)[:, LUMBAR[0]]
        bend = float(np.rad2deg(np.abs(bending).max()))
    return {'workspace_refusal': refusal, 'speed_ceiling': ceiling,
            'speed_ceiling_axis': TASK_AXIS_NAMES[axis] if axis >= 0 else '',
            'capability_ratio_max': float(ratio[worst]),
            'capability_ratio_max_t_s': float(rollout.t[k][worst]),
            'lumbar_bending_max_deg': bend}
