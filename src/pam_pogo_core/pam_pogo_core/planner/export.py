"""Planned pelvic motion -> a replay reference (:class:`pam_pogo_core.phase.MeanTrajectory`).

The planner solves one swing (the paper's half cycle, right leg swinging). A replayable gait
cycle is built from it the way the paper's symmetry assumption (section 2.1) implies:

1. half cycle = the planned swing (0..t_f) followed by the normative double support up to the
   other leg's toe-off (same time scaling as the swing); the planned stance-hip rotations meet
   the normative ones with equal position and velocity at heel strike (end conditions, eqs.
   (20)-(21)), so the splice is C1;
2. second half = the first mirrored left <-> right, about the walking midline: the lateral,
   rotation and obliquity values half way between the half cycle's start and its end (the
   recording's lateral origin is not the midline: mirrored about 0 the cycle jumped 66 mm
   sideways, 1.1 deg in rotation and 1.7 deg in obliquity), so those axes close exactly; the
   rotation and obliquity are thereby shifted by that midpoint (``ExportReport.midline``);
3. the remaining left/right asymmetry of the recording (forward, vertical, the legs) is spread
   over the half cycle with a smoothstep so the cycle closes exactly;
4. T = 0 is put at the lateral minimum, as a teach is segmented (phase.py), and the pelvis
   translation is taken about its cycle mean (the replay's offset sets the working point).

Axis mapping, paper frame (x forward, y up, z right) -> workcell REP 103 (x forward, y left,
z up): x = x, y = -z, z = y. The HAT orientation Ry(q4) Rx(q5) in paper axes is Rz(q4) Rx(q5) in
REP axes, exactly the workcell pelvis's Rz(rotation) Rx(obliquity): rotation = q4 (swivel about
vertical), obliquity = q5 (lateral tilt about forward). The pelvis position is the midpoint of
the two hip joint centres. POGO axes: hip flexion angle [rad] and knee cylinder length [m]
(``geometry.yaml``) from the model's leg angles; values outside the orthosis' joint ranges are
limited to them and counted in the report (the plan is a PAM pattern: ``has_pogo`` is False).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pam_pogo_core.errors import PlannerError
from pam_pogo_core.geometry import N_TASK, TASK_AXIS_NAMES, Geometry, load_geometry
from pam_pogo_core.phase import MeanTrajectory
from pam_pogo_core.planner.model import HumanModel, hat_rotation
from pam_pogo_core.planner.normative import SwingReference, smoothstep
from pam_pogo_core.planner.problem import Rollout

_AXIS = {name: i for i, name in enumerate(TASK_AXIS_NAMES)}
#: Task-vector mirror (left <-> right): lateral, rotation and obliquity change sign, legs swap.
_MIRROR_SIGN = np.array([1.0, -1.0, 1.0, -1.0, -1.0, 1.0, 1.0, 1.0, 1.0])
_MIRROR_PERM = np.array([0, 1, 2, 3, 4, 7, 8, 5, 6])


@dataclass
class ExportReport:
    """What :func:`planned_cycle` did."""

    period_s: float
    samples: int
    heel_strike_phase: float
    limited_samples: dict[str, int] = field(default_factory=dict)
    closure_jump: np.ndarray = field(default_factory=lambda: np.zeros(N_TASK))
    #: The cycle-mean pelvis position taken off the exported translations (paper's frame
    #: mapped to REP 103) [m]: the plan's pose x at sample time is ``task[:3] - mean``.
    translation_mean_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    #: The walking midline taken off the mirrored axes (lateral [m], rotation and obliquity
    #: [rad]; zero elsewhere): the plan's pose is ``task - midline`` before the translation
    #: mean is taken off.
    midline: np.ndarray = field(default_factory=lambda: np.zeros(N_TASK))


def task_vectors(q: np.ndarray, stance_leg: np.ndarray, model: HumanModel, geom: Geometry,
                 limited: dict[str, int] | None = None) -> np.ndarray:
    """Workcell task vectors (n, 9) for model configurations q (n, 10) and stance legs (n, 5).

    The swing leg is the right one, the stance leg the left (the paper's case).
    """
    q = np.atleast_2d(q)
    half = 0.5 * model.params.l_hip_m
    rot = hat_rotation(q[:, 3], q[:, 4])
    centre = q[:, 0:3] + rot[:, :, 2] * half            # midpoint of the hips, paper frame
    out = np.empty((q.shape[0], N_TASK))
    out[:, 0] = centre[:, 0]
    out[:, 1] = -centre[:, 2]
    out[:, 2] = centre[:, 1]
    out[:, 3] = q[:, 3]
    out[:, 4] = q[:, 4]
    legs = {'left': (stance_leg[:, 2], -stance_leg[:, 3]), 'right': (q[:, 7], -q[:, 8])}
    lo_h, hi_h = geom.hip_flexion_range_rad
    lo_k, hi_k = geom.knee_flexion_range_rad
    for side, (hip, knee) in legs.items():
        if limited is not None:
            limited[f'{side}_hip'] = limited.get(f'{side}_hip', 0) + int(
                np.count_nonzero((hip < lo_h) | (hip > hi_h)))
            limited[f'{side}_knee'] = limited.get(f'{side}_knee', 0) + int(
                np.count_nonzero((knee < lo_k) | (knee > hi_k)))
        out[:, _AXIS[f'{side}_hip']] = np.clip(hip, lo_h, hi_h)
        out[:, _AXIS[f'{side}_knee']] = geom.knee_cylinder.length(np.clip(knee, lo_k, hi_k))
    return out


def mirror(task: np.ndarray) -> np.ndarray:
    """The left/right mirror image of task vectors (..., 9)."""
    return task[..., _MIRROR_PERM] * _MIRROR_SIGN


def planned_cycle(rollout: Rollout, reference: SwingReference, model: HumanModel, *,
                  samples: int = 200, geometry: Geometry | None = None
                  ) -> tuple[MeanTrajectory, ExportReport]:
    """One replayable gait cycle from a planned swing (see the module docstring).

    Args:
        rollout: the planned swing.
        reference: the normative reference it was planned against.
        model: the human model.
        samples: samples per cycle (even, >= 40).
        geometry: workcell geometry (default ``geometry.yaml``).

    Raises:
        PlannerError: bad ``samples`` or a rollout that does not belong to ``reference``.
    """
    if samples < 40 or samples % 2:
        raise PlannerError(f'samples must be even and >= 40, got {samples}')
    if abs(rollout.t[-1] - reference.t_f) > 1e-9:
        raise PlannerError('the rollout does not span the reference swing')
    geom = geometry if geometry is not None else load_geometry()
    ev = reference.gait.events
    half = (ev.contralateral_toe_off_s - ev.toe_off_s) / reference.scale   # planner seconds
    if half <= reference.t_f:
        raise PlannerError('half cycle shorter than the swing: check the gait events')
    n_half = samples // 2
    t = np.arange(n_half) * (half / n_half)
    swing = t <= reference.t_f
    q = np.empty((n_half, rollout.q.shape[1]))
    for j in range(q.shape[1]):
        q[swing, j] = np.interp(t[swing], rollout.t, rollout.q[:, j])
    q[~swing] = reference.q(t[~swing])
    limited: dict[str, int] = {}
    task = task_vectors(q, reference.stance_leg(t), model, geom, limited)
    # Close the cycle: the half cycle must end where the mirrored start begins. Mirror about
    # the midline (half way between start and end on the axes the mirror negates).
    end = task_vectors(reference.q(half), reference.stance_leg(half), model, geom)[0]
    midline = np.where(_MIRROR_SIGN < 0, 0.5 * (task[0] + end), 0.0)
    task -= midline
    end = end - midline
    jump = mirror(task[0]) - end
    task += np.outer(smoothstep(t / half, 0), jump)
    cycle = np.vstack([task, mirror(task)])
    start = int(np.argmin(cycle[:, _AXIS['y']]))
    cycle = np.roll(cycle, -start, axis=0)
    mean = cycle[:, 0:3].mean(axis=0)
    cycle[:, 0:3] -= mean
    heel_strike = ((reference.t_f / (2.0 * half)) - start / samples) % 1.0
    traj = MeanTrajectory.from_positions(cycle, 2.0 * half, source='planner', has_pogo=False,
                                         cycles=0, heel_strike_phase=heel_strike)
    return traj, ExportReport(2.0 * half, samples, heel_strike, limited, jump, mean, midline)


def export_reference(rollout: Rollout, reference: SwingReference, model: HumanModel,
                     path: Path | str, *, samples: int = 200, overwrite: bool = False
                     ) -> tuple[Path, ExportReport]:
    """Write the planned cycle as a MeanTrajectory ``.npz`` the replay node loads.

    Raises:
        PlannerError: see :func:`planned_cycle`.
        pam_pogo_core.phase.MeanTrajectoryError: the file exists (unless ``overwrite``) or
            cannot be written.
    """
    traj, report = planned_cycle(rollout, reference, model, samples=samples)
    return traj.save(path, overwrite=overwrite), report
