"""Teach-and-replay with real-time phase synchronization (Aoyagi et al. 2007, sections II.D-E).

The pieces, in the order a session uses them:

* :class:`TeachBuffer` records the 18-D state (the nine task axes of ``geometry.TASK_AXIS_NAMES``
  and their velocities) while the device backdrives, plus the right-heel rising edges.
* :func:`compute_mean_trajectory` segments the recording into gait cycles at the minimum of the
  lateral position y (REP 103, y left: the paper's "leftmost" point; only consistency matters,
  section II.E), normalizes each cycle's time to T in [0, 1), and averages the cycles into the
  mean reference :class:`MeanTrajectory` with period T0 (section II.D). Too short or irregular
  teaches raise :class:`~pam_pogo_core.errors.TeachError` with the reason.
* :class:`PhaseEstimator` is eq. (2): the state normalized by the reference's midrange and
  amplitude, a weighted norm against every reference sample, arg-min = T_est.
* :class:`ReplayTimer` is eqs. (3)-(6): a variable-speed integrator wrapping at 1 whose input is
  u = f0 + K e, saturated so it never runs backwards nor too fast; sync off gives u = f0.
* :class:`FootswitchSync` is the legacy algorithm of section II.D (step period between right-heel
  rising edges plus a small lead/lag constant), kept as a selectable baseline.
* :class:`ReferenceOutput` gives x_d(T_rep) and xdot_d(T_rep) with a per-axis amplitude scale about
  the midrange and an offset (Table IV (F)).

Everything here is ROS-free numpy (the teach's cycle detector, :mod:`pam_pogo_core.gait_cycles`,
also scipy). The per-sample methods (``estimate``, ``step``, ``update``,
``evaluate``, ``append``) run in the replay node's 500 Hz loop: they allocate nothing per call
beyond numpy scalars.

The modules, one concern each (this package re-exports their public API, so
``from pam_pogo_core import phase; phase.ReplayEngine`` is the way in):

* :mod:`.mean_trajectory`: :class:`MeanTrajectory`, its ``.npz`` format,
  :class:`MeanTrajectoryError`, the layout of the 18-D state;
* :mod:`.teach`: :class:`TeachBuffer`, :class:`TeachConfig`, :class:`TeachReport`,
  :func:`compute_mean_trajectory` (cycles from :mod:`pam_pogo_core.gait_cycles`, the one
  detector the analysis uses too, which also defines :func:`wrap_phase`);
* :mod:`.sync`: :class:`PhaseEstimator` (eq. (2)), :class:`ReplayTimer` (eqs. (3)-(6)),
  :func:`timing_error`, :func:`timer_problem`, :class:`FootswitchSync`;
* :mod:`.engine`: :class:`ReferenceOutput`, :func:`shaping_problem`, :func:`speed_ceiling`,
  :class:`ReplaySettings`, :class:`ReplayEngine`.
"""
from __future__ import annotations

from pam_pogo_core.gait_cycles import wrap_phase
from pam_pogo_core.geometry import (LATERAL_AXIS, N_TASK, OBLIQUITY_AXIS, POGO_AXES, ROTATION_AXIS,
                                    TASK_AXIS_NAMES, TASK_AXIS_UNITS)
from pam_pogo_core.phase.engine import (ESTIMATORS, ReferenceOutput, ReplayEngine, ReplaySettings,
                                        shaping_problem, speed_ceiling)
from pam_pogo_core.phase.mean_trajectory import (FORMAT_VERSION, MIN_SAMPLES, N_STATE, PAM_STATE,
                                                 POGO_STATE, STATE_NAMES, MeanTrajectory,
                                                 MeanTrajectoryError)
from pam_pogo_core.phase.sync import (MAX_ANCHOR_LEAN, MAX_HEEL_DEBOUNCE_S, FootswitchSync,
                                      HeelAnchor, HeelRecord, PhaseEstimator, ReplayTimer,
                                      anchor_problem, timer_problem, timing_error)
from pam_pogo_core.phase.teach import (TeachBuffer, TeachConfig, TeachReport,
                                       compute_mean_trajectory, find_lateral_minima)

__all__ = [
    'ESTIMATORS', 'FORMAT_VERSION', 'FootswitchSync', 'HeelAnchor', 'HeelRecord', 'LATERAL_AXIS',
    'MAX_ANCHOR_LEAN', 'MAX_HEEL_DEBOUNCE_S', 'MIN_SAMPLES',
    'MeanTrajectory', 'MeanTrajectoryError', 'N_STATE', 'N_TASK', 'OBLIQUITY_AXIS', 'PAM_STATE',
    'POGO_AXES', 'POGO_STATE', 'PhaseEstimator', 'ROTATION_AXIS', 'ReferenceOutput',
    'ReplayEngine', 'ReplaySettings', 'ReplayTimer', 'STATE_NAMES', 'TASK_AXIS_NAMES',
    'TASK_AXIS_UNITS', 'TeachBuffer', 'TeachConfig', 'TeachReport', 'compute_mean_trajectory',
    'anchor_problem', 'find_lateral_minima', 'shaping_problem', 'speed_ceiling', 'timer_problem',
    'timing_error', 'wrap_phase',
]
