"""The simulated person: a walker with a gait of their own (ROS-free, numpy only).

The beat phenomenon of the paper (sections I, III.B, IV.A) only appears if the simulated person
has a rhythm and a pattern of their own that a compliant robot can perturb, and that a weak person
cannot defend. This module is that person. It is deterministic under an injected
``numpy.random.Generator`` and costs about 15 us per 2 ms step (a few dozen numpy calls on
preallocated buffers, no per-sample Python loops).

Model (phase phi in [0, 1), origin at the walker's own lateral minimum, i.e. the minimum of y,
REP 103 y left; paper section II.E):

* Phase dynamics::

      dphi/dt = f_c(t) + kappa * g * sin(2 pi wrap(phi_body - phi)) / (2 pi)

  ``phi_body - phi`` is the phase by which the body's actual lateral and rotation state (position
  and velocity) leads the walker's own intended state at phi: with, for axis i in {y, rotation},
  the first harmonic ``A_i e^{j 2 pi phi}`` of the intended pattern,
  ``Z = sum_i ((q_i - c_i) - j qdot_i / omega) / A_i`` (omega = 2 pi f_c) is ``e^{j 2 pi phi}``
  for a pure sinusoid, so ``wrap(phi_body - phi) = arg(Z_body / Z_expected) / (2 pi)``, with
  ``Z_expected = sum_i H_i(omega) Z_intended,i``: the body compared with what the person expects
  of it, H_i the first-harmonic response of axis i to the intent under the muscle law below (the
  person's own inertia, strength, trainers, harness). A weak walker's body lags and falls short
  of the intent on its own, which is no perturbation to them; they time their drive ahead by
  that lag (the pattern is evaluated at ``phi - arg(H_y) / (2 pi)``) so that the body's lateral
  minimum, not the intent's, falls at phi = 0. H_i is each axis alone by default; with the
  model constant ``expected_response_coupled`` 1 (stop 65) it is the coupled response, from the
  person's full joint-space inertia at the neutral pose with every axis's intent (the pelvis's mass
  centre sits off its rotation axis and the legs hang from it: walking alone, SCI1's lateral
  sway is 0.28 of his intent, which the coupled response expects and the one-axis one puts at
  0.63; docs/ARCHITECTURE.md, "The expectation of one's own body"). Values between blend the
  two (how much of that coupling the person's expectation holds); a walker that balances by
  stepping keeps the one-axis one.
  ``g = min(1, |Z_body| / |Z_expected|)`` fades the pull when the body hardly moves. Because
  phi_body follows whatever moves the sensed body, a weak walker (low muscle stiffness) is
  pulled along by a device that moves it while a strong one keeps its rhythm.
  The sine (Adler's equation of a forced oscillator) pulls with slope kappa near lock and at
  most kappa / (2 pi): a walker further than about that from the robot's cadence slips through
  its phase (the beats of condition D) instead of being held.
  What the person senses of their body's phase is the pelvis's (above) blended with their
  hips': ``r = (1 - l) Z_body / Z_expected + l r_hips``, ``l`` the model's
  ``entrainment_leg_share``, ``r_hips = sum_i Z_body,i conj(Z_expected,i) / sum_i
  |Z_expected,i|^2`` over the two hips' flexion (each against its own expected response: they
  are half a cycle apart), then ``wrap(phi_body - phi) = arg(r) / (2 pi)`` and ``g = min(1,
  |r|)``. With ``l`` 0 the pelvis alone (the walker before stop 63); with ``l`` 1, the
  default, the rhythm is reset by the hips only, the afferents that time the step (hip
  extension and limb load start the swing: Grillner & Rossignol 1978, Brain Res 146: 269; Pang
  & Yang 2000, J Physiol 528: 389; in spinal cord injury: Dietz et al. 2002, Brain 125: 2626),
  and a device at the pelvis entrains the walker only through what it does to the legs
  (docs/ARCHITECTURE.md, "What entrains the walker").
* Cadence::

      f_c = f_nat * cadence_scale * (1 + sigma_c * eps_n) * (1 + reaction_gain * p)

  ``eps_n`` of unit variance, drawn once per cycle and clipped at 3 SD: ``sqrt(1 - h) w_n +
  sqrt(h) x_n``, ``w_n`` ~ N(0, 1) white and ``x_n = rho x_{n-1} + sqrt(1 - rho^2) v_n`` a
  persistent part (AR(1), ``rho = exp(-1 / N_c)``, ``N_c`` ``cadence_persistence_strides`` 20).
  ``h`` is ``cadence_persistent_share``: 0 by default (white, cycle by cycle independent); 0.5
  is the option of a stride interval that drifts, correlated over hundreds of strides rather
  than scattered about one mean (Hausdorff et al. 1995, J Appl Physiol 78:349, nine minutes of
  walking: DFA exponent 0.83, 0.5 once shuffled; an AR(1) is the shortest stand-in for their
  power law over a session's tens of strides; docs/ARCHITECTURE.md, "A cadence that drifts"), ``p``
  the perceived perturbation ``min(1, max(0, -LP(P_robot)) / (reference_power_w c))``, LP a
  first-order low-pass with time constant ``perturbation_time_constant_s`` and ``c =
  (s w_m^2 + w_p^2) / (w_m^2 + w_p^2)`` at the pelvis (Muscles below) how firmly the person
  resists a push against an unimpaired person: the same resistance threatens the balance of a
  weak walker more (1 for s = 1, 0.22 for SCI1's 0.1, lower still while fatigued). A device that
  resists the walker on balance (out-of-phase forces, or the drag of a backdriven device's
  seals) makes quicker steps (paper sections I and V: "a tendency to take shorter and quicker
  steps on average when they were attached to the device"); net assistance (P_robot > 0) does
  not. Low-passed before it is rectified: within a step power flows both ways. Two options
  (model constants, both 0 by default, the walker before stop 64) make it the *unexpected*
  part of that power: ``perturbation_adaptation_s`` ``T_a`` gives the person an expectation
  ``E`` of the device's power, a running mean of LP(P_robot) with that time constant, and the
  perturbation is read from ``u = LP(P_robot) - E`` instead (a load that stays the same comes
  to be expected: people walking against a steady resistance restore their gait within tens
  of strides, Lam et al. 2006, J Neurophysiol 95: 766; Emken et al. 2007 model the adaptation
  step by step); ``dragged_share`` ``d`` counts a net push ahead as well, ``max(0, -u) + d
  max(0, u)`` (the paper's "unexpected forces" when out of synchronization, section V, pull
  and push alike; 0: assistance is no perturbation). A third option reads the unexpected
  force from the body's timing rather than from power: ``timing_mismatch_cycles`` ``m`` makes
  the perturbation ``max(p, LP(|wrap(phi_pelvis - phi)|) / m)``, phi_pelvis the pelvis's phase
  against what the person expects of it (``arg(Z_body / Z_expected)`` above, whatever share of
  the rhythm the hips set), ahead or behind alike: a device that helps along the person's
  timing is no perturbation, one that moves them out of phase is, whether it then delivers
  power or takes it (0 by default, the walker before stop 65). P_robot is
  the power the device delivers into the person at the belt and, with POGO strapped on, at the
  legs (the plant passes all ten cylinders' forces, seal friction included, less the work of
  carrying the device's own mass): a leg held back in its swing unsettles the step as a push
  at the pelvis unsettles balance (PAM's power alone was tried: docs/ARCHITECTURE.md, "What
  the walker reacts to").
* Intended pattern: per body axis a short Fourier series,
  ``q*_i(phi) = c_i + s_i(phi) * sum_k a_ik cos(2 pi n_k (phi - phi0_i) + p_ik)``, with
  phi0 = 0 for the pelvis and the leg's heel-strike phase for the legs (right at
  ``right_heel_strike_phase``, left half a cycle later), so left and right are half a cycle
  apart (Fig. 3: lateral and rotation at stride frequency, forward and vertical at twice it).
  ``s_i`` carries a per-cycle amplitude factor ``1 + sigma_a * eps`` blended smoothly (smoothstep)
  from one cycle to the next, and, on the forward and hip axes, the stride-length factor
  ``1 / (cadence_scale * (1 + reaction_gain * p))`` (low-passed): at a constant treadmill speed
  quicker steps are shorter steps.
* Muscles (generalized forces on the 12 body joints, order :data:`BODY_AXES`)::

      tau = K (q* - q) + D (s qdot* - qdot) + s M(q) qddot*
            + K_t (q_n - q) + D_t (qdot_n - qdot) - K_h q

  s is the strength (1 - impairment, times a fatigue factor in (0, 1] that a scripted
  scenario may lower and restore during a run: :meth:`Walker.set_strength_factor`,
  :mod:`pam_pogo_core.walker_events`). It sets how firmly the pattern is defended,
  ``K = (s w_m^2 + w_p^2) M`` and ``D = 2 zeta sqrt(K M)`` (M the person's diagonal inertia,
  w_m the muscle and w_p the passive-tissue bandwidth), and how much of the force that drives
  the pattern the person can produce: the feed-forward of the intended velocity and
  acceleration (M(q) the body's joint-space inertia) is scaled by s. An unimpaired walker
  (s = 1) produces the intended motion unaided; a weak one falls short of it, by more the weaker
  they are, and the trainers' pull (or the robot's replay) makes up the difference: that is
  why the robot delivers net power to a person with SCI in synchronized replay (paper Fig. 8)
  and hardly any to an unimpaired one. The trainer term pulls toward
  the nominal pattern ``q_n`` (without the per-cycle amplitude variability) with
  ``K_t = assist w_t^2 M``: trainers make a weak walker's pattern consistent. They hold every
  axis, or the legs only (``trainer_at_pelvis`` False: PAM replays in the pelvis trainer's
  place, the paper's condition E). ``K_h`` is the BWS harness (a pendulum of the unloaded weight
  laterally and forward, a spring vertically). The person's weight itself is carried by the BWS
  and the stance legs; the plant models that as gravity compensation of the person's segments.
* Effort (slacking): the person lets out only the share ``u`` in [0, 1] of their drive,
  the feed-forward ``F = s D qdot* + s M qddot*`` above becoming ``u F``, one ``u`` per body
  part (:data:`EFFORT_GROUPS`: pelvis, left leg, right leg; 1 at the start). Over each of
  their cycles they sense how much of that drive something else supplies, the regression
  of the others' force (the trainers' pull and the device's generalized force on the joints)
  on F over the part's axes, ``h = sum F f_others / sum F^2``, and move their effort toward
  the rest, ``u <- u + effort_adaptation_rate (clip(1 - h, 0, 1) - u)``: together they
  supply the drive the person would alone. A force that resists (a backdriven device's
  seals and mass, h < 0) leaves u at 1, their strength's limit; constant forces (weight
  compensation) hardly correlate with F. So a person walking alone, or only resisted, keeps
  u = 1 and every sample as without this term, and one carried by trainers or the robot does
  less: the "slacking" of the human motor system that assist-as-needed training is built
  against (Emken et al. 2007, J Neurophysiol 97: step-to-step adaptation that trades error
  against effort, ``x_{i+1} = f x_i + g e_i``, effort falling whenever a robot takes on part
  of the work; Reinkensmeyer et al. 2009). The muscle stiffness and damping (the person
  holding their pattern) are not scaled: a slacking person still resists being moved off it.
  The surface EMG (:meth:`active_torque`, :mod:`pam_pogo_core.emg`) follows u. The
  trainers' part of h alone, their pull without the device's force, is ``trainer_share``
  (what they would ask the robot to take on: the protocol's condition F answers it).
* Lateral balance (``lateral_balance``, a population-wide choice; the plant's
  ``walker.lateral_balance``). ``impedance`` (the default): the lateral axis is held to the
  pattern by the muscle law above, like every other axis. ``foot_placement``: the lateral
  axis has no pattern stiffness and no drive; the unloaded weight is an inverted pendulum of
  length ``leg_length_m`` over the stance foot, ``F = k_g (y - y_foot - c s ydot)`` with
  ``k_g = (1 - bws) W / l`` (the harness pendulum still pulls back), ``c`` the
  ``ankle_damping_s`` of the lateral ankle strategy (a centre-of-pressure shift under the
  foot against the CoM's velocity, at most a few cm; Hof et al. 2010, J Exp Biol 213: 2655).
  At each step the person places the new foot at the extrapolated centre of mass plus a
  margin (Hof et al. 2005, J Biomech 38: 1; ``XcoM = y + ydot / w0``,
  ``w0 = sqrt(k_g / m)``), ``y_foot = mid + (1 - kc)(XcoM - mid) +- b``, ``kc`` the
  ``foot_centering`` toward the pattern's midline, the step ``min_/max_step_half_width_m`` from
  the midline at least and at most. ``b`` is calibrated once (the periodic orbit of that step
  map of the pendulum, its CoP damping and the harness alone) so that the body sways the
  pattern's lateral amplitude (with the whole body, detached, it sways 1.1-1.3 times it, a
  very weak walker more). The weight moves to the new foot in double support (from its heel
  strike until the other foot leaves the ground), at the moment that puts the orbit's turn at
  phi = 0 (right foot) and 1/2 (left): the CoP damping brings the turn early in the step, so
  the transfer comes late in double support (at heel strike, the lateral minimum came 7-10 %
  of a cycle before phi = 0; so timed, 3-6 %, the rest mostly the push of the other axes
  through the body's inertia). ``b`` is scaled by the pelvis effort (a person who lets the
  device carry the pelvis pushes out less) and by ``k_g / (k_g + k_d)``, ``k_d`` the lateral
  stiffness the person has learned the device to have: people walking in external lateral
  springs take narrower, less variable steps, the more so the stiffer the springs (Donelan et
  al. 2004, J Biomech 37: 827: -47 %; IJmker et al. 2013, J Biomech 46: 2109: 760-1820 N/m).
  ``k_d`` is what the person can sense: at each step the mean lateral force of the device over
  the step against the step's mean lateral position, each as the deviation from that side's
  running mean (over ``step_mean_steps``), regressed over ``device_learning_steps`` steps
  with a prior of no device (deviations below ``device_prior_sd_m`` teach little):
  ``k_d = max(0, -cov(dF, dy) / (var(dy) + sd0^2))``. A device that holds a position (PAM
  replaying, with its PD stiffness) answers a step off the routine with a proportional
  restoring force; a backdriven one answers with its mass and seals, not with the position,
  and teaches ``k_d ~ 0``. The internal model of a novel environment is learned over tens of
  movements (Shadmehr & Mussa-Ivaldi 1994, J Neurosci 14: 3208; Burdet et al. 2001, Nature
  414: 446). ``hip_and_foot``: as ``foot_placement``, and the stance hip's abductors hold the
  share ``h = stance_hip_share * strength`` of the lateral pattern by the muscle law (its
  stiffness, damping and drive times ``h``), the step margin ``b`` times ``1 - h``: the
  abductors control the pelvis in the frontal plane over the stance leg, and a person too weak
  to (hip abductor weakness, as in incomplete SCI) leaves it to the pendulum and the steps.
  With the hip holding the pelvis, its step-to-step deviations are mostly the device's doing
  (force and position move together) and the regression above learns ``k_d ~ 0`` whatever the
  device. So each foot is placed with a motor noise ``n`` (``step_noise_sd_m``, clipped at 3
  SD; step width SD about 2 cm on a treadmill: Grabiner & Troy 2005, J NeuroEng Rehabil 2: 25),
  which the person knows as their own (an efference copy), and the device is learned from what
  that noise did: ``k_d = max(0, -c_nF c_ny / (c_ny^2 + (sd0 sd_n)^2))``, ``c_nF``, ``c_ny`` the
  running covariances over ``device_learning_steps`` of the step's noise with its force and
  position deviations (an instrument: the device's own pushes do not follow the noise).
* Footswitches: the right heel is loaded for ``(phi - phi_R) mod 1 < stance_fraction``, the left
  for ``(phi - phi_R - 0.5) mod 1 < stance_fraction``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np

from pam_pogo_core.blend import smoothstep
from pam_pogo_core.config import load_yaml, require, resolve
from pam_pogo_core.config import require_number as _num
from pam_pogo_core.errors import ConfigError

GRAVITY = 9.81
#: The lateral balance models (module docstring, Lateral balance).
LATERAL_BALANCE = ('impedance', 'foot_placement', 'hip_and_foot')
BODY_AXES = ('x', 'y', 'z', 'rotation', 'obliquity', 'tilt',
             'left_abduction', 'left_hip', 'left_knee',
             'right_abduction', 'right_hip', 'right_knee')
N_BODY = len(BODY_AXES)
PELVIS_PATTERN_AXES = ('x', 'y', 'z', 'rotation', 'obliquity', 'tilt')
LEG_PATTERN_AXES = ('abduction', 'hip', 'knee')
_REQUIRED_PATTERN = ('x', 'y', 'z', 'rotation', 'obliquity', 'hip', 'knee')
_MAX_HARMONIC = 6
_SUBJECT_KEYS = {'id', 'sex', 'age', 'body_weight_n', 'bws_fraction', 'treadmill_speed_mps', 'asia',
                 'lower_limb_motor_score', 'impairment', 'natural_cadence_hz',
                 'cadence_variability', 'amplitude_variability', 'reaction_gain',
                 'phase_coupling_hz',
                 'right_heel_strike_phase', 'stance_fraction', 'pattern', 'model', 'source'}
# Axes whose amplitude follows the stride length (forward excursion, hip flexion).
_STRIDE_AXES = (0, 7, 10)
_PELVIS_IDX = slice(0, 6)
_LEG_IDX = slice(6, 12)
_PHASE_AXES = (1, 3)   # lateral and rotation: the body phase is read from them
_HIP_AXES = (7, 10)    # left and right hip flexion (the legs' share of the sensed phase)
_TWO_PI = 2.0 * math.pi
_INV_TWO_PI = 1.0 / _TWO_PI
_STRIDE_FACTOR_MAX = 1.2   # longest step relative to natural: legs do not stretch further
#: The body parts whose effort adapts on its own (module docstring, Effort).
EFFORT_GROUPS = ('pelvis', 'left_leg', 'right_leg')
_EFFORT_SLICES = (_PELVIS_IDX, slice(6, 9), slice(9, 12))


@dataclass(frozen=True)
class Harmonic:
    """One term ``amplitude * cos(2 pi n t + phase_rad)`` of a pattern [m or rad]."""

    n: int
    amplitude: float
    phase_rad: float


@dataclass(frozen=True)
class AxisPattern:
    """Intended pattern of one axis over its cycle: offset plus harmonics [m or rad]."""

    offset: float
    harmonics: tuple[Harmonic, ...]

    def evaluate(self, t: np.ndarray | float) -> np.ndarray:
        """Value at cycle time ``t`` (cycles)."""
        t = np.asarray(t, dtype=float)
        out = np.full(t.shape, self.offset)
        for h in self.harmonics:
            out = out + h.amplitude * np.cos(2.0 * np.pi * h.n * t + h.phase_rad)
        return out


@dataclass(frozen=True)
class WalkerModel:
    """Population-level constants of the walker (overridable per subject, section ``model``).

    Values are chosen, not measured: they set the closed-loop stiffness of a person's own
    pattern relative to the robot's PD gains of Table I (e.g. lateral 2800 N/m): an unimpaired
    80 kg person defends the lateral pattern with about 7.5 kN/m, a person with strength 0.1
    (SCI1, ASIA C, 62 kg) with about 1.4 kN/m, half the robot's. ``phase_coupling_hz`` is the
    default kappa; subject files set their own (weak walkers lean more on afferent timing cues).
    """

    pelvis_muscle_bandwidth_hz: float = 1.5
    leg_muscle_bandwidth_hz: float = 2.0
    passive_bandwidth_hz: float = 0.6
    trainer_bandwidth_hz: float = 1.5
    damping_ratio: float = 0.7
    phase_coupling_hz: float = 0.15       # kappa [1/s per cycle of phase error]
    reference_power_w: float = 2.0        # resisting power perceived as full perturbation
    perturbation_time_constant_s: float = 1.5
    # The person's expectation of the device's power: a running mean with this time constant
    # (0: none, the walker before stop 64: every net resistance is a perturbation).
    perturbation_adaptation_s: float = 0.0
    # How much a net push ahead (the device delivering power beyond the expectation) unsettles
    # the person, against a net resistance (0: not at all, the walker before stop 64).
    dragged_share: float = 0.0
    # The timing mismatch the person feels as a full perturbation: how far out of phase the
    # device moves their pelvis from what they expect of it, low-passed [cycle] (0: not felt,
    # the walker before stop 65; module docstring, Cadence).
    timing_mismatch_cycles: float = 0.0
    # How much of their body's coupled dynamics the person's expectation of their own response
    # holds (module docstring, Phase dynamics): 0, each axis alone (the default); 1, the
    # segments' inertial coupling too (the plant's full joint-space inertia; stop 65).
    expected_response_coupled: float = 0.0
    stride_time_constant_s: float = 0.5
    harness_length_m: float = 1.5         # BWS cable: lateral/forward pendulum of the unloaded weight
    harness_vertical_stiffness_n_per_m: float = 2000.0
    # Effort (module docstring): the share of the way to the new effort taken per walker
    # cycle (0: never slacks; Emken et al. 2007 fit 1 - f = 0.1-0.3 per step).
    effort_adaptation_rate: float = 0.2
    # Lateral balance by foot placement (module docstring; used with lateral_balance
    # 'foot_placement' only).
    leg_length_m: float = 0.9             # the pendulum of the unloaded weight over the foot
    foot_centering: float = 0.1           # share of the step toward the pattern's midline
    ankle_damping_s: float = 0.3          # CoP shift per CoM velocity (x strength) [s]
    min_step_half_width_m: float = 0.02
    max_step_half_width_m: float = 0.3
    step_mean_steps: float = 10.0         # the person's picture of their routine step
    device_learning_steps: float = 25.0   # the device's stiffness, learned over so many steps
    device_prior_sd_m: float = 0.001      # step deviations that teach little about the device
    # 'hip_and_foot' only: the share of the lateral pattern the stance hip's abductors hold by
    # the muscle law at full strength (times the strength; the rest by stepping).
    stance_hip_share: float = 0.5
    # 'hip_and_foot' only: the motor noise of each foot's lateral placement (SD, clipped at 3
    # SD), the self-made deviations the device's stiffness is learned from.
    step_noise_sd_m: float = 0.01
    # Stride-to-stride cadence (module docstring, Cadence): the share of its variance that is
    # persistent (0: white, the default; Hausdorff et al. 1995 found stride intervals
    # correlated over hundreds of strides), and how many strides that part stays correlated.
    cadence_persistent_share: float = 0.0
    cadence_persistence_strides: float = 20.0
    # Entrainment (module docstring, Phase dynamics): the share of the body's sensed phase read
    # from the hips' flexion (hip afferents) rather than the pelvis's sway and rotation (1, the
    # default since stop 63: the hips only; 0: the pelvis only, the walker before).
    entrainment_leg_share: float = 1.0


#: Model constants that may be 0 (the others must be positive).
_MODEL_ZERO_OK = frozenset({'effort_adaptation_rate', 'foot_centering', 'ankle_damping_s',
                            'stance_hip_share', 'step_noise_sd_m', 'cadence_persistent_share',
                            'entrainment_leg_share', 'perturbation_adaptation_s',
                            'dragged_share', 'timing_mismatch_cycles',
                            'expected_response_coupled'})


@dataclass(frozen=True)
class Subject:
    """A simulated person (Table II and III of the paper plus their gait model)."""

    id: str
    sex: str
    age: int
    body_weight_n: float
    bws_fraction: float
    treadmill_speed_mps: float
    asia: str
    impairment: float
    natural_cadence_hz: float
    cadence_variability: float
    amplitude_variability: float
    reaction_gain: float
    phase_coupling_hz: float
    right_heel_strike_phase: float
    stance_fraction: float
    pattern: dict[str, AxisPattern]
    model: WalkerModel = field(default_factory=WalkerModel)
    source: str = ''

    @property
    def body_mass_kg(self) -> float:
        return self.body_weight_n / GRAVITY

    @property
    def strength(self) -> float:
        return 1.0 - self.impairment


#: The impairment from which a person is in the SCI range (below it: unimpaired), the one
#: boundary of the population sweeps' bins and of the trainers' full help under the protocol's
#: trainers ``as_needed``.
SCI_RANGE_FROM_IMPAIRMENT = 0.15


# ---------------------------------------------------------------------------------------------
# Subject files
# ---------------------------------------------------------------------------------------------

def _axis_pattern(data: Any, where: str) -> AxisPattern:
    if not isinstance(data, dict):
        raise ConfigError(f'{where}: expected a mapping with offset and harmonics')
    unknown = set(data) - {'offset', 'harmonics'}
    if unknown:
        raise ConfigError(f'{where}: unknown keys {sorted(unknown)}')
    offset = _num(data, 'offset', where) if 'offset' in data else 0.0
    items = data.get('harmonics', [])
    if not isinstance(items, list):
        raise ConfigError(f'{where}.harmonics: expected a list')
    harmonics = []
    for i, h in enumerate(items):
        w = f'{where}.harmonics[{i}]'
        if not isinstance(h, dict):
            raise ConfigError(f'{w}: expected a mapping with n, amplitude, phase_rad')
        n = require(h, 'n', w)
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= _MAX_HARMONIC:
            raise ConfigError(f'{w}.n: expected an integer in [1, {_MAX_HARMONIC}], got {n!r}')
        harmonics.append(Harmonic(n, _num(h, 'amplitude', w, 0.0), _num(h, 'phase_rad', w)))
    return AxisPattern(offset, tuple(harmonics))


def load_subject(path: Path | str) -> Subject:
    """Load and validate a subject file (see ``config/subjects/*.yaml``).

    Raises:
        ConfigError: a missing or invalid value, naming the file and the key.
    """
    p = resolve(path)
    return subject_from_data(load_yaml(p), p.name)


def subject_from_data(data: dict[str, Any], where: str) -> Subject:
    """Validate the contents of a subject file (:func:`load_subject`) already read; ``where``
    names it in the errors.

    Raises:
        ConfigError: a missing or invalid value, naming ``where`` and the key.
    """
    if not isinstance(data, dict):
        raise ConfigError(f'{where}: expected a mapping of subject keys')
    unknown_top = set(data) - _SUBJECT_KEYS
    if unknown_top:
        raise ConfigError(f'{where}: unknown keys {sorted(unknown_top)}; known: '
                          f'{sorted(_SUBJECT_KEYS)}')
    sid = require(data, 'id', where)
    if not isinstance(sid, str) or not sid:
        raise ConfigError(f'{where}.id: expected a non-empty string')
    age = require(data, 'age', where)
    if isinstance(age, bool) or not isinstance(age, int) or not 0 < age < 130:
        raise ConfigError(f'{where}.age: expected an integer age in years, got {age!r}')
    pattern_data = require(data, 'pattern', where)
    if not isinstance(pattern_data, dict):
        raise ConfigError(f'{where}.pattern: expected a mapping of axes')
    unknown = set(pattern_data) - set(PELVIS_PATTERN_AXES) - set(LEG_PATTERN_AXES)
    if unknown:
        raise ConfigError(f'{where}.pattern: unknown axes {sorted(unknown)}; known: '
                          f'{PELVIS_PATTERN_AXES + LEG_PATTERN_AXES}')
    for k in _REQUIRED_PATTERN:
        require(pattern_data, k, f'{where}.pattern')
    pattern = {k: _axis_pattern(pattern_data.get(k, {}), f'{where}.pattern.{k}')
               for k in PELVIS_PATTERN_AXES + LEG_PATTERN_AXES}
    model = WalkerModel()
    if 'model' in data:
        md = data['model']
        if not isinstance(md, dict):
            raise ConfigError(f'{where}.model: expected a mapping')
        known = set(WalkerModel.__dataclass_fields__)
        bad = set(md) - known
        if bad:
            raise ConfigError(f'{where}.model: unknown keys {sorted(bad)}; known: {sorted(known)}')
        model = replace(model, **{k: _num(md, k, f'{where}.model', 0.0,
                                          lo_open=k not in _MODEL_ZERO_OK) for k in md})
        for k in ('step_mean_steps', 'device_learning_steps'):     # running means' lengths
            if getattr(model, k) < 1.0:
                raise ConfigError(f'{where}.model.{k}: must be at least 1 (steps), got '
                                  f'{getattr(model, k)}')
        for k in ('stance_hip_share', 'cadence_persistent_share', 'entrainment_leg_share',
                  'dragged_share', 'expected_response_coupled'):
            if getattr(model, k) > 1.0:
                raise ConfigError(f'{where}.model.{k}: a share, at most 1, got '
                                  f'{getattr(model, k)}')
        if model.min_step_half_width_m >= model.max_step_half_width_m:
            raise ConfigError(f'{where}.model.min_step_half_width_m: must be below '
                              f'max_step_half_width_m ({model.max_step_half_width_m})')
    # The axes the gait phase is read from (the hips' only while they are sensed).
    phase_axes = {'y': '', 'rotation': ''}
    if model.entrainment_leg_share > 0.0:
        phase_axes['hip'] = ' with model.entrainment_leg_share above 0'
    for k, why in phase_axes.items():
        if not any(h.n == 1 and h.amplitude > 0 for h in pattern[k].harmonics):
            raise ConfigError(f'{where}.pattern.{k}: needs a first harmonic (n: 1) with a '
                              f'positive amplitude (the gait phase is read from it{why})')
    cadence = _num(data, 'natural_cadence_hz', where, 0.3, 2.0)
    kappa = _num(data, 'phase_coupling_hz', where, 0.0) if 'phase_coupling_hz' in data \
        else model.phase_coupling_hz
    if kappa >= cadence:
        raise ConfigError(f'{where}.phase_coupling_hz: must be below natural_cadence_hz '
                          f'({cadence}) so the phase never runs backwards')
    subject = Subject(
        id=sid, sex=str(require(data, 'sex', where)), age=age,
        body_weight_n=_num(data, 'body_weight_n', where, 100.0, 2000.0),
        bws_fraction=_num(data, 'bws_fraction', where, 0.0, 0.9),
        treadmill_speed_mps=_num(data, 'treadmill_speed_mps', where, 0.0, 3.0, lo_open=True),
        asia=str(require(data, 'asia', where)),
        impairment=_num(data, 'impairment', where, 0.0, 0.99),
        natural_cadence_hz=cadence,
        cadence_variability=_num(data, 'cadence_variability', where, 0.0, 0.2),
        amplitude_variability=_num(data, 'amplitude_variability', where, 0.0, 0.3),
        reaction_gain=_num(data, 'reaction_gain', where, 0.0, 0.5),
        phase_coupling_hz=kappa,
        right_heel_strike_phase=_num(data, 'right_heel_strike_phase', where, 0.0, 1.0)
        if 'right_heel_strike_phase' in data else 0.75,
        stance_fraction=_num(data, 'stance_fraction', where, 0.5, 0.8)
        if 'stance_fraction' in data else 0.6,
        pattern=pattern, model=model, source=str(data.get('source', '')),
    )
    return subject


# ---------------------------------------------------------------------------------------------
# The walker
# ---------------------------------------------------------------------------------------------

def _lateral_minimum(pattern: AxisPattern) -> float:
    t = np.linspace(0.0, 1.0, 4000, endpoint=False)
    return float(t[np.argmin(pattern.evaluate(t))])


class Walker:
    """A person walking on the treadmill with a gait of their own (see the module docstring).

    Args:
        subject: who walks.
        inertia: (12,) the person's own diagonal inertia on :data:`BODY_AXES` [kg or kg m^2]
            (their internal model: the device's mass is not in it).
        rng: the plant's random generator (all randomness of a run comes from it).
        cadence_scale: multiplies the natural cadence.
        trainer_assist: trainer assistance level in [0, 1].
        trainer_at_pelvis: whether a trainer also holds the pelvis (False: the legs' trainers
            only, PAM in the pelvis trainer's place as in the paper's condition E).
        lateral_balance: one of :data:`LATERAL_BALANCE` (module docstring).
        inertia_product: optional ``f(vec, out)`` writing ``M(q) vec`` with the body's current
            joint-space inertia into ``out`` (the plant passes MuJoCo's); the feed-forward of the
            intended acceleration then includes the coupling between segments. Default: the
            diagonal ``inertia``.
        inertia_matrix: optional (12, 12) joint-space inertia of the person at the neutral
            pose (the plant passes MuJoCo's, without the device), for the expectation of the
            coupled response (model constant ``expected_response_coupled``). Default: the
            diagonal ``inertia``.

    ``strength`` is the effective strength now, ``subject.strength * strength_factor`` (the
    factor 1 unless fatigue lowers it, :meth:`set_strength_factor`).
    """

    def __init__(self, subject: Subject, inertia: np.ndarray, rng: np.random.Generator, *,
                 cadence_scale: float = 1.0, trainer_assist: float = 0.0,
                 trainer_at_pelvis: bool = True, lateral_balance: str = 'impedance',
                 inertia_product: Callable[[np.ndarray, np.ndarray], None] | None = None,
                 inertia_matrix: np.ndarray | None = None) -> None:
        inertia = np.asarray(inertia, dtype=float)
        if inertia.shape != (N_BODY,) or not np.all(inertia > 0):
            raise ValueError(f'inertia must be {N_BODY} positive values')
        if inertia_matrix is None:
            inertia_matrix = np.diag(inertia)
        inertia_matrix = np.asarray(inertia_matrix, dtype=float)
        if inertia_matrix.shape != (N_BODY, N_BODY) or not np.allclose(inertia_matrix,
                                                                      inertia_matrix.T):
            raise ValueError(f'inertia_matrix must be a symmetric {N_BODY} x {N_BODY} matrix')
        self._inertia_matrix = inertia_matrix.copy()
        if lateral_balance not in LATERAL_BALANCE:
            raise ValueError(f'lateral_balance must be one of {", ".join(LATERAL_BALANCE)}, '
                             f'got {lateral_balance!r}')
        self.lateral_balance = lateral_balance
        self._stepping = lateral_balance in ('foot_placement', 'hip_and_foot')
        # Each axis's expected response over its one-axis value (coupled expectation only).
        # (A walker that balances by stepping keeps the one-axis expectation: their lateral
        # axis follows the steps and has no linear response.)
        self._coupled = subject.model.expected_response_coupled > 0.0 and not self._stepping
        self._coupling = [1.0 + 0j] * N_BODY
        # The share of the lateral pattern the stance hip holds at full strength (0: all by
        # stepping); times the strength now (:meth:`_apply_strength`).
        self._hip_share_full = (subject.model.stance_hip_share
                                if lateral_balance == 'hip_and_foot' else 0.0)
        self.hip_share = 0.0
        self.subject = subject
        self.rng = rng
        self.inertia = inertia.copy()
        self._inertia_product = inertia_product or self._diagonal_product
        self._ff_force = np.zeros(N_BODY)
        m = subject.model
        self._dt_cache = -1.0
        # Pattern coefficients, all axes on the common phase phi: G(phi) = C cos + S sin.
        n_h = _MAX_HARMONIC
        self._two_pi_n = 2.0 * np.pi * np.arange(1, n_h + 1)
        cmat = np.zeros((N_BODY, n_h))
        smat = np.zeros((N_BODY, n_h))
        self.offset = np.zeros(N_BODY)
        shift = _lateral_minimum(subject.pattern['y'])   # pelvis origin at the lateral minimum
        phi_r = subject.right_heel_strike_phase
        origins = [shift] * 6 + [phi_r - 0.5] * 3 + [phi_r] * 3
        names = list(PELVIS_PATTERN_AXES) + list(LEG_PATTERN_AXES) * 2
        for i, (name, t0) in enumerate(zip(names, origins)):
            pat = subject.pattern[name]
            self.offset[i] = pat.offset
            for h in pat.harmonics:
                ph = h.phase_rad + 2.0 * np.pi * h.n * t0
                cmat[i, h.n - 1] += h.amplitude * np.cos(ph)
                smat[i, h.n - 1] -= h.amplitude * np.sin(ph)
        tpn = self._two_pi_n
        # Rows: G, dG/dphi, d2G/dphi2 stacked; columns: [cos(2 pi n phi), sin(2 pi n phi)].
        self._w = np.vstack([np.hstack([cmat, smat]),
                             np.hstack([smat * tpn, -cmat * tpn]),
                             np.hstack([-cmat * tpn ** 2, -smat * tpn ** 2])])
        # Rows multiplying the amplitude's phase derivative: [0, G, 2 dG/dphi].
        self._w_amp = np.vstack([np.zeros((N_BODY, 2 * n_h)), self._w[:N_BODY],
                                 2.0 * self._w[N_BODY:2 * N_BODY]])
        self._w_all = np.vstack([self._w, self._w_amp])
        # The same rows as complex coefficients C - jS on e^{j 2 pi n phi} (one exp, one matmul).
        self._w_complex = self._w_all[:, :n_h] - 1j * self._w_all[:, n_h:]    # (72, n_h)
        self._j_two_pi_n = 1j * self._two_pi_n
        self._cang = np.zeros(n_h, dtype=complex)
        self._cbasis = np.zeros(n_h, dtype=complex)
        self._cg_flat = np.zeros(6 * N_BODY, dtype=complex)
        self._cg = self._cg_flat.reshape(6, N_BODY)
        self._amp_buf = np.zeros(N_BODY)
        self._damp_buf = np.zeros(N_BODY)
        # First-harmonic complex amplitudes of lateral and rotation (phase reading).
        self._a1 = [complex(cmat[i, 0], -smat[i, 0]) for i in _PHASE_AXES]
        self._a1_hips = [complex(cmat[i, 0], -smat[i, 0]) for i in _HIP_AXES]
        self._z1 = cmat[:, 0] - 1j * smat[:, 0]          # every axis's first harmonic
        self._leg_share = m.entrainment_leg_share
        self._basis = np.empty(2 * n_h)
        self._ang = np.empty(n_h)
        self._g = np.empty((6, N_BODY))
        self._state = np.empty((3, N_BODY))     # rows: q*, dq*/dt, d2q*/dt2
        self._tmp = np.empty((3, N_BODY))
        self._rates = np.ones((3, 1))
        self._sfv = np.ones(N_BODY)
        self._stride_idx = np.array(_STRIDE_AXES)
        self._nom_amp = np.ones(N_BODY)
        # Muscle, harness and trainer gains.
        unloaded = subject.bws_fraction * subject.body_weight_n
        self._harness = np.zeros(N_BODY)
        self._harness[0] = self._harness[1] = unloaded / m.harness_length_m
        self._harness[2] = m.harness_vertical_stiffness_n_per_m if subject.bws_fraction > 0 else 0.0
        w_m = np.empty(N_BODY)
        w_m[_PELVIS_IDX] = 2.0 * np.pi * m.pelvis_muscle_bandwidth_hz
        w_m[_LEG_IDX] = 2.0 * np.pi * m.leg_muscle_bandwidth_hz
        w_p = 2.0 * np.pi * m.passive_bandwidth_hz
        self._w_m2 = w_m ** 2
        self._w_p2 = w_p ** 2
        # Strength-dependent gains (:meth:`_apply_strength` fills them in place) and their sums
        # with the trainer and the harness (:meth:`_update_sums`).
        self._own_rate = np.empty(N_BODY)
        self._stiff_rate = np.empty(N_BODY)
        self.muscle_stiffness = np.empty(N_BODY)
        self._active_share = np.empty(N_BODY)
        self.muscle_damping = np.empty(N_BODY)
        self._drive_damping = np.empty(N_BODY)
        self._k_sum = np.empty(N_BODY)
        self._d_sum = np.empty(N_BODY)
        # Effort per body part (module docstring, Effort), per axis, the drive it lets out
        # (s u, s u D), and the cycle's sums of drive x drive and drive x others' force.
        self.effort = np.ones(len(EFFORT_GROUPS))
        self.help_share = np.zeros(len(EFFORT_GROUPS))
        # The trainers' part of ``help_share`` alone (their pull, without the device's force):
        # how much of each body part's drive they supplied over the person's last cycle.
        self.trainer_share = np.zeros(len(EFFORT_GROUPS))
        self._effort_axes = np.ones(N_BODY)
        self._drive_axes = np.empty(N_BODY)
        self._drive_damping_axes = np.empty(N_BODY)
        self._full_drive = np.empty(N_BODY)
        self._others = np.empty(N_BODY)
        self._prod = np.empty(N_BODY)
        self._trainer_pos = np.empty(N_BODY)
        self._trainer_vel = np.empty(N_BODY)
        self._sum_dd = np.zeros(N_BODY)
        self._sum_do = np.zeros(N_BODY)
        self._sum_dt = np.zeros(N_BODY)
        self.strength_factor = 1.0
        # Lateral balance by foot placement (module docstring): the device stiffness learned;
        # NaN for the impedance walker.
        self.device_stiffness = math.nan
        if self._stepping:
            self._setup_stepping()
        self._apply_strength(subject.strength)
        self._kt_unit = (2.0 * np.pi * m.trainer_bandwidth_hz) ** 2 * self.inertia
        # State.
        self.cadence_scale = 1.0
        self.trainer_assist = 0.0
        self.trainer_at_pelvis = bool(trainer_at_pelvis)
        self._kt = np.zeros(N_BODY)
        self._dt = np.zeros(N_BODY)
        self.set_trainer_assist(trainer_assist)
        self.set_cadence_scale(cadence_scale)
        self.phase = 0.0
        self.cycles = 0
        self.perturbation = 0.0
        self.robot_power_lp = 0.0
        self.robot_power_expected = 0.0
        self.timing_mismatch_lp = 0.0
        self._pelvis_ratio = 1.0 + 0.0j
        self.cadence_hz = subject.natural_cadence_hz * self.cadence_scale
        self.phase_rate = self.cadence_hz
        self.stride_factor = self._stride_target()
        sig_a = subject.amplitude_variability
        self._amp_cur = 1.0 + sig_a * self.rng.standard_normal(N_BODY)
        self._amp_next = 1.0 + sig_a * self.rng.standard_normal(N_BODY)
        self._amp_diff = self._amp_next - self._amp_cur
        # The persistent part of the cadence's fluctuation (unit variance), drawn from its
        # stationary distribution, then an AR(1) step per cycle, on a stream of its own (a
        # child of the run's generator, which spawning does not advance): the white part and
        # every other draw are those of a walker without it.
        self._cadence_rng = rng.spawn(1)[0]
        self._cadence_rho = math.exp(-1.0 / m.cadence_persistence_strides)
        self._cadence_slow = float(self._cadence_rng.standard_normal())
        self._cycle_factor = self._draw_cycle_factor()
        # Outputs of the latest step (read by the plant for the ground truth).
        self.q_star = self._state[0]
        self.qd_star = self._state[1]
        self.qdd_star = self._state[2]
        self.tau = np.zeros(N_BODY)
        self.phase_error = 0.0
        self._pattern(self.phase, self.cadence_hz)

    # -- runtime settings --
    def set_cadence_scale(self, value: float) -> None:
        """Multiply the natural cadence by ``value`` (> 0)."""
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f'cadence_scale must be positive, got {value}')
        self.cadence_scale = float(value)
        self._update_advance()

    def set_trainer_assist(self, value: float) -> None:
        """Set the trainer assistance level in [0, 1] and the gains that go with it."""
        if not (math.isfinite(value) and 0.0 <= value <= 1.0):
            raise ValueError(f'trainer_assist must be in [0, 1], got {value}')
        self.trainer_assist = float(value)
        self._set_trainer_gains()

    def set_trainer_at_pelvis(self, value: bool) -> None:
        """Whether a trainer holds the pelvis as well as the legs (False: PAM is in their place,
        the paper's condition E: "thus acting in place of the trainer at the pelvis. The
        trainers assisted at the legs as needed")."""
        self.trainer_at_pelvis = bool(value)
        self._set_trainer_gains()

    def _set_trainer_gains(self) -> None:
        """``K_t = assist w_t^2 M`` and its damping on the axes the trainers hold (module
        docstring, Muscles), in place."""
        np.multiply(self._kt_unit, self.trainer_assist, out=self._kt)
        if not self.trainer_at_pelvis:
            self._kt[_PELVIS_IDX] = 0.0
        np.multiply(self._kt, self.inertia, out=self._dt)
        np.sqrt(self._dt, out=self._dt)
        self._dt *= 2.0 * self.subject.model.damping_ratio
        self._update_sums()

    def set_strength_factor(self, value: float) -> None:
        """Multiply the subject's strength by ``value`` in (0, 1] (fatigue; 1: as the subject
        file says) and recompute everything that depends on it, as the constructor does.

        Works on the walker's buffers in place: no allocation, and nothing at all when the
        factor does not change (the plant calls this from its step while a fatigue runs).
        """
        if not (math.isfinite(value) and 0.0 < value <= 1.0):
            raise ValueError(f'strength_factor must be in (0, 1], got {value}')
        if value == self.strength_factor:
            return
        self.strength_factor = float(value)
        self._apply_strength(self.subject.strength * self.strength_factor)
        self._update_sums()

    def _apply_strength(self, s: float) -> None:
        """The gains strength ``s`` sets (module docstring, Muscles), into their buffers:
        ``K = (s w_m^2 + w_p^2) M``, ``D = 2 zeta sqrt(K M)``, the active share of K, the
        drive s and its damping s D. The one definition, for the constructor and fatigue."""
        self.strength = float(s)
        own = self._own_rate
        rate = self._stiff_rate
        np.multiply(self._w_m2, s, out=own)                   # s w_m^2
        np.add(own, self._w_p2, out=rate)                     # s w_m^2 + w_p^2
        # How firmly the pelvis resists a push, against an unimpaired person's: a resistance
        # is felt against it (module docstring, Cadence).
        self.resistance_capacity = float(rate[1] / (self._w_m2[1] + self._w_p2))
        np.multiply(rate, self.inertia, out=self.muscle_stiffness)
        # The share of that stiffness the muscles make (the rest is passive tissue): what
        # activates them, for the EMG (:meth:`active_torque`).
        np.divide(own, rate, out=self._active_share)
        damping = self.muscle_damping
        np.multiply(self.muscle_stiffness, self.inertia, out=damping)
        np.sqrt(damping, out=damping)
        damping *= 2.0 * self.subject.model.damping_ratio
        # The share of the pattern's driving force the person produces (module docstring).
        self.drive = self.strength
        np.multiply(damping, s, out=self._drive_damping)
        if self._stepping:       # the lateral axis balances by stepping (and the stance hip)
            h = self.hip_share = self._hip_share_full * self.strength
            self.muscle_stiffness[1] *= h
            self.muscle_damping[1] *= h
            self._drive_damping[1] *= h
        self._apply_effort()

    def _setup_stepping(self) -> None:
        """The inverted pendulum over the stance foot and the step margin that lets it sway
        the pattern's lateral amplitude alone (module docstring, Lateral balance)."""
        from scipy.linalg import expm
        subj, m = self.subject, self.subject.model
        mass = self.inertia[1]
        self._k_g = (1.0 - subj.bws_fraction) * subj.body_weight_n / m.leg_length_m
        self._w0 = math.sqrt(self._k_g / mass)
        y = subj.pattern['y'].evaluate(np.linspace(0.0, 1.0, 400, endpoint=False))
        self.lateral_midline_m = 0.5 * (float(y.max()) + float(y.min()))
        amp = 0.5 * (float(y.max()) - float(y.min()))
        kc, w0, kg = m.foot_centering, self._w0, self._k_g
        # One step of the free walker from the left foot's placement: z = [y, v, y0, v0, 1]
        # (about the midline), the foot at (1 - kc)(y0 + v0 / w0) + b with b = 1, the CoP
        # damping of the stance foot included.
        a = np.zeros((5, 5))
        a[0, 1] = 1.0
        a[1, 0] = (kg - self._harness[1]) / mass
        a[1, 1] = -kg * m.ankle_damping_s * subj.strength / mass
        a[1, 2:] = -(kg / mass) * np.array([1.0 - kc, (1.0 - kc) / w0, 1.0])
        t_step = 0.5 / subj.natural_cadence_hz
        n_s = 200
        e_full, e_tick = expm(a * t_step), expm(a * (t_step / n_s))
        # The periodic orbit: a step ends where the next (mirrored) one starts.
        y0, v0 = np.linalg.solve(e_full[:2, :2] + e_full[:2, 2:4] + np.eye(2), -e_full[:2, 4])
        z = np.array([y0, v0, y0, v0, 1.0])
        ys = np.empty(n_s + 1)
        for k in range(n_s + 1):         # once, at construction
            ys[k] = z[0]
            z = e_tick @ z
        k_ext = int(np.argmax(np.abs(ys)))
        self.step_margin_m = amp / abs(ys[k_ext])       # b for the pattern's amplitude
        # The new foot takes the weight so that the body turns over it at phi = 0 (right) and
        # 1/2 (left), the lateral minimum and maximum; the CoP damping brings the turn early in
        # the step. The weight moves to the new foot in double support: from its heel strike
        # until the other foot leaves the ground.
        lead = 0.5 * k_ext / n_s                         # cycles from placement to the turn
        phi_r = subj.right_heel_strike_phase
        delay = min((1.0 - lead - phi_r) % 1.0, max(0.0, subj.stance_fraction - 0.5))
        right = (phi_r + delay) % 1.0
        #: The phases at which the left and the right foot take the weight, in (0, 1].
        self.step_phases = ((right - 0.5) % 1.0 or 1.0, right or 1.0)
        # The right foot down at phi = 0 (the lateral minimum) as on the orbit.
        self.foot_y = (self.lateral_midline_m
                       - self.step_margin_m * ((1.0 - kc) * (y0 + v0 / w0) + 1.0))
        # What the person has learned of the device (module docstring): per side the
        # running mean step [y, F]; the step's sums [y, F, samples]; the regression's sums.
        self._step_sums = np.zeros(3)
        self._step_mean = np.zeros((2, 2))
        self._step_seen = [False, False]
        self._var_dy = 0.0
        self._cov_dy_df = 0.0
        # hip_and_foot: the placement noise of the foot that began the step now ending, and
        # its covariances with the step's deviations [y, F] (the instrument, module docstring).
        self._noise = 0.0
        self._noise_sd = (self.subject.model.step_noise_sd_m
                          if self.lateral_balance == 'hip_and_foot' else 0.0)
        self._cov_n = np.zeros(2)
        self.device_stiffness = 0.0

    def _apply_effort(self) -> None:
        """The drive the effort lets out, per axis: ``s u`` and ``s u D`` (in place)."""
        for u, sl in zip(self.effort, _EFFORT_SLICES):
            self._effort_axes[sl] = u
        np.multiply(self._effort_axes, self.drive, out=self._drive_axes)
        np.multiply(self._effort_axes, self._drive_damping, out=self._drive_damping_axes)
        if self._stepping:
            self._drive_axes[1] *= self.hip_share

    def _place_foot(self, side: float, y: float, yd: float) -> None:
        """A step (side +1: left foot, -1: right): learn from the step that ended, then put
        the new foot down (module docstring, Lateral balance)."""
        m = self.subject.model
        sums = self._step_sums
        if sums[2] > 0.0:
            mean_y, mean_f = sums[0] / sums[2], sums[1] / sums[2]
            i = 0 if side > 0 else 1
            mean = self._step_mean[i]
            if self._step_seen[i]:
                dy, df = mean_y - mean[0], mean_f - mean[1]
                mean[0] += dy / m.step_mean_steps
                mean[1] += df / m.step_mean_steps
                rate = 1.0 / m.device_learning_steps
                if self._noise_sd > 0.0:
                    # What the person's own step noise did: the device's answer to it over
                    # the pelvis's (an instrument: the device's own pushes do not follow it).
                    cov = self._cov_n
                    cov[0] += rate * (self._noise * dy - cov[0])
                    cov[1] += rate * (self._noise * df - cov[1])
                    prior = m.device_prior_sd_m * self._noise_sd
                    self.device_stiffness = max(
                        0.0, -cov[1] * cov[0] / (cov[0] * cov[0] + prior * prior))
                else:
                    self._var_dy += rate * (dy * dy - self._var_dy)
                    self._cov_dy_df += rate * (dy * df - self._cov_dy_df)
                    self.device_stiffness = max(
                        0.0, -self._cov_dy_df / (self._var_dy + m.device_prior_sd_m ** 2))
            else:
                mean[0], mean[1] = mean_y, mean_f
                self._step_seen[i] = True
            sums.fill(0.0)
        kc = m.foot_centering
        b = (self.step_margin_m * (1.0 - self.hip_share) * self.effort[0] * self._k_g
             / (self._k_g + self.device_stiffness))
        off = (1.0 - kc) * (y + yd / self._w0 - self.lateral_midline_m) + side * b
        if self._noise_sd > 0.0:
            self._noise = self._noise_sd * min(3.0, max(-3.0, float(self.rng.standard_normal())))
            off += self._noise
        half_width = min(m.max_step_half_width_m, max(m.min_step_half_width_m, side * off))
        self.foot_y = self.lateral_midline_m + side * half_width

    def _adapt_effort(self) -> None:
        """At the end of a walker cycle: each body part's share of the drive that others
        supplied in the cycle, and the effort moved toward the rest (module docstring)."""
        rate = self.subject.model.effort_adaptation_rate
        for g, sl in enumerate(_EFFORT_SLICES):
            dd = float(self._sum_dd[sl].sum())
            if dd <= 0.0:
                continue
            h = float(self._sum_do[sl].sum()) / dd
            self.help_share[g] = h
            self.trainer_share[g] = float(self._sum_dt[sl].sum()) / dd
            target = min(1.0, max(0.0, 1.0 - h))
            self.effort[g] += rate * (target - self.effort[g])
        self._sum_dd.fill(0.0)
        self._sum_do.fill(0.0)
        self._sum_dt.fill(0.0)
        self._apply_effort()

    def _update_sums(self) -> None:
        """Stiffness and damping of muscles, trainers and harness together (in place), and the
        drive's advance that goes with them."""
        np.add(self.muscle_stiffness, self._kt, out=self._k_sum)
        self._k_sum += self._harness
        np.add(self.muscle_damping, self._dt, out=self._d_sum)
        self._update_advance()

    def _update_advance(self) -> None:
        # The person times their drive ahead by the lag of their own response, so that the
        # body (not the intent) reaches its lateral minimum at phi = 0.
        # (Stepping: the lateral axis follows the steps, not an intent; the rotation sets it.)
        omega = 2.0 * math.pi * self.natural_cadence_hz
        if self._coupled:
            # The coupled expectation as a correction of each axis's one-axis response (the
            # per-step response keeps its own cadence): blended by how much of it they hold.
            c = self.subject.model.expected_response_coupled
            alone = np.array([self._own_response(i, omega, one_axis=True)
                              for i in range(N_BODY)])
            corr = 1.0 + c * (self._coupled_response(omega) / alone - 1.0)
            self._coupling = [complex(x) for x in corr]
        h = self._own_response(_PHASE_AXES[1] if self._stepping else _PHASE_AXES[0], omega)
        self._advance = -math.atan2(h.imag, h.real) / (2.0 * math.pi)

    def _own_response(self, i: int, omega: float, k_dev: float = 0.0, d_dev: float = 0.0, *,
                      one_axis: bool = False) -> complex:
        """The person's expectation of how body axis ``i`` follows their intended motion at
        ``omega`` (first harmonic; their own diagonal inertia, muscles, trainers, harness):
        q = H q*, from ``tau`` above with q* = e^{j omega t} (1 for a stepping lateral axis:
        the body there is compared with the pattern itself). ``k_dev``, ``d_dev``: a device's
        spring and damper tracking that same pattern as well (:meth:`response_with_device`).
        With ``expected_response_coupled`` above 0 the person's own response (no device) is
        corrected by the segments' coupling (:meth:`_coupled_response`); ``one_axis``: not."""
        if i == 1 and self._stepping:
            return 1.0 + 0j
        m = self.inertia[i]
        w2 = omega * omega
        num = complex(self.muscle_stiffness[i] + self._kt[i] + k_dev - self.drive * m * w2,
                      omega * (self._drive_damping[i] + self._dt[i] + d_dev))
        den = complex(self._k_sum[i] + k_dev - m * w2, omega * (self._d_sum[i] + d_dev))
        if self._coupled and not one_axis and k_dev == 0.0 and d_dev == 0.0:
            return num / den * self._coupling[i]
        return num / den

    def _coupled_response(self, omega: float) -> np.ndarray:
        """The body's first-harmonic response to the whole intent at ``omega`` with the
        segments' inertial coupling (12,), per axis over its intent (1 where an axis has no
        first harmonic): ``(K_sum - w^2 M + j w D_sum) Z = (K + K_t - s w^2 M + j w (s D +
        D_t)) Z*``, M the person's joint-space inertia at the neutral pose."""
        w2 = omega * omega
        mm = self._inertia_matrix
        a = np.diag(self._k_sum + 1j * omega * self._d_sum) - w2 * mm
        b = (np.diag(self.muscle_stiffness + self._kt
                     + 1j * omega * (self._drive_damping + self._dt)) - self.drive * w2 * mm)
        z = np.linalg.solve(a, b @ self._z1)
        out = np.ones(N_BODY, dtype=complex)
        has = np.abs(self._z1) > 1e-9 * max(1e-12, float(np.abs(self._z1).max()))
        out[has] = z[has] / self._z1[has]
        return out

    @property
    def harness_stiffness(self) -> np.ndarray:
        """The BWS harness's stiffness per body axis (12,), a copy [N/m]: the pendulum of the
        unloaded weight laterally and forward, a spring vertically (module docstring)."""
        return self._harness.copy()

    def response_with_device(self, axis: str, stiffness: float, damping: float,
                             frequency_hz: float | None = None) -> complex:
        """How body ``axis`` (:data:`BODY_AXES`) follows the person's intended pattern when a
        device's PD (``stiffness``, ``damping``: N/m and N s/m, or per rad) tracks that same
        pattern too, q = G q* at ``frequency_hz`` (default: the current cadence): the one-axis
        linear picture of a synchronized replay whose reference is the person's own intent,
        with the person's law of the module docstring (Muscles) at their current strength and
        trainers, the axis alone (no coupling to the others). ``stiffness = damping = 0`` is
        the one-axis response. Off the hot path (docs/ARCHITECTURE.md, "What keeps the body
        inside the reference")."""
        i = BODY_AXES.index(axis)
        if i == 1 and self._stepping:
            raise ValueError('the lateral axis of a walker that balances by stepping has no '
                             'linear response to its pattern')
        f = self.cadence_hz if frequency_hz is None else frequency_hz
        return self._own_response(i, 2.0 * math.pi * f, stiffness, damping, one_axis=True)

    def expected_response(self, axis: str, frequency_hz: float | None = None, *,
                          coupled: bool | None = None) -> complex:
        """What the person expects of body ``axis`` (:data:`BODY_AXES`) walking on their own,
        q = H q* at ``frequency_hz`` (default: the current cadence): the response the body's
        phase is compared with (module docstring, Phase dynamics), coupled or one-axis as
        the model's ``expected_response_coupled`` says; ``coupled`` True or False: the fully
        coupled or the one-axis response whatever the model says (a walker that balances by
        stepping has no coupled one)."""
        i = BODY_AXES.index(axis)
        omega = 2.0 * math.pi * (self.cadence_hz if frequency_hz is None else frequency_hz)
        if coupled is None:
            return self._own_response(i, omega)
        if not coupled:
            return self._own_response(i, omega, one_axis=True)
        if self._stepping:
            raise ValueError('a walker that balances by stepping has no coupled linear '
                             'response')
        return complex(self._coupled_response(omega)[i])

    @property
    def step_half_width_m(self) -> float:
        """The stance foot's distance from the pattern's midline [m] (foot placement; NaN for
        the impedance walker, who has no feet)."""
        return abs(self.foot_y - self.lateral_midline_m) if self._stepping else math.nan

    @property
    def resisting_power_w(self) -> float:
        """Net power the device takes from the person, low-passed, beyond what they expect of
        it (0 while it assists; plus ``dragged_share`` of a push ahead) [W]."""
        u = self.robot_power_lp - self.robot_power_expected
        return max(0.0, -u) + self.subject.model.dragged_share * max(0.0, u)

    @property
    def natural_cadence_hz(self) -> float:
        """Unperturbed stride frequency (natural cadence times cadence_scale) [1/s]."""
        return self.subject.natural_cadence_hz * self.cadence_scale

    def _diagonal_product(self, vec: np.ndarray, out: np.ndarray) -> None:
        np.multiply(self.inertia, vec, out=out)

    def _draw_cycle_factor(self) -> float:
        share = self.subject.model.cadence_persistent_share
        rho = self._cadence_rho
        eps = float(self.rng.standard_normal())
        if share > 0.0:
            step = float(self._cadence_rng.standard_normal())
            self._cadence_slow = rho * self._cadence_slow + math.sqrt(1.0 - rho * rho) * step
            eps = math.sqrt(1.0 - share) * eps + math.sqrt(share) * self._cadence_slow
        # Clipped at 3 SD so an extreme draw cannot stop the walker (changes the SD by < 2 %).
        return 1.0 + self.subject.cadence_variability * min(3.0, max(-3.0, eps))

    def _stride_target(self) -> float:
        f = self.cadence_scale * (1.0 + self.subject.reaction_gain * self.perturbation)
        return min(_STRIDE_FACTOR_MAX, 1.0 / f)

    # -- pattern --
    def _pattern(self, phi: float, phi_rate: float) -> None:
        """Fill q_star, qd_star, qdd_star at phase ``phi`` moving at ``phi_rate`` [1/s]."""
        # Basis e^{j 2 pi n phi}; Re(W_c e^{j 2 pi n phi}) = C cos + S sin for every row.
        np.multiply(self._j_two_pi_n, phi + self._advance, out=self._cang)
        np.exp(self._cang, out=self._cbasis)
        self._w_complex.dot(self._cbasis, out=self._cg_flat)
        g = self._cg.real                        # (6, 12): G, G', G'', 0, G, 2 G'
        # Per-cycle amplitude blended with smoothstep (zero slope at the cycle ends keeps the
        # lateral minimum at phi = 0), times the stride factor on the stride axes:
        # q* = c + a G, dq*/dphi = a' G + a G', d2q*/dphi2 = a G'' + 2 a' G' (a'' neglected).
        b, db = smoothstep(phi)
        sfv = self._sfv
        sfv[self._stride_idx] = self.stride_factor
        amp = self._amp_buf
        np.multiply(self._amp_diff, b, out=amp)
        amp += self._amp_cur
        amp *= sfv
        damp = self._damp_buf
        np.multiply(self._amp_diff, db, out=damp)
        damp *= sfv
        state = self._state
        np.multiply(g[:3], amp, out=state)
        np.multiply(g[3:], damp, out=self._tmp)
        state += self._tmp
        rates = self._rates
        rates[1, 0] = phi_rate
        rates[2, 0] = phi_rate * phi_rate
        state *= rates
        state[0] += self.offset
        self._g0 = g[0]
        self._g1 = g[1]

    def _phase_lead(self, q: np.ndarray, qd: np.ndarray, omega: float) -> tuple[float, float]:
        """(wrap(phi_body - phi) [cycles], coupling weight g) from lateral and rotation."""
        zb = 0j
        zs = 0j
        inv_w = 1.0 / omega
        for a1, i in zip(self._a1, _PHASE_AXES):
            c = self.offset[i]
            zb += complex(q[i] - c, -qd[i] * inv_w) / a1
            # Compared with the motion the person expects of their body, not with the intent
            # itself: a weak walker's body lags and falls short of the intent on its own, and
            # that is no perturbation to them.
            zs += self._own_response(i, omega) * complex(self.q_star[i] - c,
                                                         -self.qd_star[i] * inv_w) / a1
        mag_s = abs(zs)
        if mag_s < 1e-9:
            self._pelvis_ratio = 1.0 + 0.0j
            return 0.0, 0.0
        ratio = zb / zs
        self._pelvis_ratio = ratio
        share = self._leg_share
        if share > 0.0:
            # The hips, each against its own expected response (left and right are half a
            # cycle apart: summed like the pelvis's axes they would cancel): their
            # least-squares ratio, blended with the pelvis's.
            num = 0j
            den = 0.0
            for a1, i in zip(self._a1_hips, _HIP_AXES):
                c = self.offset[i]
                zbi = complex(q[i] - c, -qd[i] * inv_w) / a1
                zsi = self._own_response(i, omega) * complex(self.q_star[i] - c,
                                                             -self.qd_star[i] * inv_w) / a1
                num += zbi * zsi.conjugate()
                den += zsi.real * zsi.real + zsi.imag * zsi.imag
            if den > 1e-18:
                ratio = (1.0 - share) * ratio + share * (num / den)
                return math.atan2(ratio.imag, ratio.real) / (2.0 * math.pi), min(1.0, abs(ratio))
        return math.atan2(ratio.imag, ratio.real) / (2.0 * math.pi), min(1.0, abs(zb) / mag_s)

    # -- loading --
    def heel_loaded(self, phi: float | None = None) -> tuple[bool, bool]:
        """(left, right) heel loaded at phase ``phi`` (default: the current phase)."""
        phi = self.phase if phi is None else phi
        phi_r = self.subject.right_heel_strike_phase
        st = self.subject.stance_fraction
        right = bool((phi - phi_r) % 1.0 < st)
        left = bool((phi - phi_r - 0.5) % 1.0 < st)
        return left, right

    def nominal_pattern(self, phi: np.ndarray) -> np.ndarray:
        """Nominal intended positions (len(phi), 12) at phases ``phi`` (no per-cycle noise)."""
        ang = np.multiply.outer(np.asarray(phi, dtype=float), self._two_pi_n)
        basis = np.concatenate([np.cos(ang), np.sin(ang)], axis=-1)
        return self.offset + basis @ self._w[:N_BODY].T

    def initial_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Body position and velocity (12,) on the intended pattern at the current phase."""
        self._pattern(self.phase, self.cadence_hz)
        return self.q_star.copy(), self.qd_star.copy()

    def active_torque(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """The muscles' own share of the person's force (12,) at the latest :meth:`step`, for
        body state (q, qd): the active part of the pattern's stiffness and damping and the
        feed-forward, without the passive tissue, the trainer and the harness (what surface EMG
        sees; :mod:`pam_pogo_core.emg`). Computed on demand, off the plant's hot path."""
        own = self.muscle_stiffness * (self.q_star - q)
        own += self._drive_damping_axes * self.qd_star
        own -= self.muscle_damping * qd
        own *= self._active_share
        own += self._ff_force
        return own

    # -- the step --
    def step(self, q: np.ndarray, qd: np.ndarray, robot_power_w: float, dt: float,
             device_force: np.ndarray | None = None) -> np.ndarray:
        """Muscle and trainer forces for the body state, then advance the gait by ``dt``.

        Args:
            q, qd: body position and velocity (12,) in :data:`BODY_AXES` order [m, rad].
            robot_power_w: mechanical power the device delivers into the body now [W].
            dt: step [s].
            device_force: the device's generalized force on the body joints now (12,) [N or
                N m] (the plant's cylinder forces through their Jacobians), for the share of
                the person's drive that it supplies (Effort); None: no device.

        Returns:
            The generalized force (12,) the person (and trainer) applies [N or N m]; a view of
            an internal buffer, valid until the next call.
        """
        subj = self.subject
        mdl = subj.model
        if dt != self._dt_cache:
            self._dt_cache = dt
            self._a_pert = 1.0 - math.exp(-dt / mdl.perturbation_time_constant_s)
            self._a_stride = 1.0 - math.exp(-dt / mdl.stride_time_constant_s)
            self._a_adapt = (1.0 - math.exp(-dt / mdl.perturbation_adaptation_s)
                             if mdl.perturbation_adaptation_s > 0.0 else 0.0)
        f_c = (subj.natural_cadence_hz * self.cadence_scale * self._cycle_factor
               * (1.0 + subj.reaction_gain * self.perturbation))
        self.cadence_hz = f_c
        phi = self.phase
        self._pattern(phi, self.phase_rate)
        lead, weight = self._phase_lead(q, qd, 2.0 * math.pi * f_c)
        self.phase_error = lead
        # Adler's coupling: slope kappa near lock, capture range kappa / 2 pi. (A sawtooth,
        # kappa * lead, held walkers up to kappa / 2 away: (D) locked instead of beating.)
        rate = f_c + subj.phase_coupling_hz * weight * math.sin(_TWO_PI * lead) * _INV_TWO_PI
        self.phase_rate = rate
        # Muscles pull toward the intended pattern (computed at the previous step's phase rate,
        # which changes slowly); the trainer toward the nominal one (no per-cycle amplitude noise).
        tau = self.tau
        np.multiply(self.muscle_stiffness, self.q_star, out=tau)
        tau -= self._k_sum * q
        tau += self._drive_damping_axes * self.qd_star
        tau -= self._d_sum * qd
        self._inertia_product(self.qdd_star, self._ff_force)
        # The drive at full effort, s (D qdot* + M qddot*), of which the person lets out u.
        full = self._full_drive
        np.multiply(self._ff_force, self.drive, out=full)
        if self._stepping:       # the stance leg's push: the lateral drive
            f_stance = self._k_g * (q[1] - self.foot_y
                                    - mdl.ankle_damping_s * self.strength * qd[1])
            full[1] = full[1] * self.hip_share + f_stance
            tau[1] += f_stance
        self._ff_force *= self._drive_axes
        tau += self._ff_force
        np.multiply(self._drive_damping, self.qd_star, out=self._prod)
        full += self._prod
        others = self._others
        if device_force is None:
            others.fill(0.0)
        else:
            others[:] = device_force
        if self._stepping:
            sums = self._step_sums
            sums[0] += q[1]
            sums[1] += others[1]
            sums[2] += 1.0
        if self.trainer_assist > 0.0:
            nom = self._nom_amp
            nom[self._stride_idx] = self.stride_factor
            pos, vel = self._trainer_pos, self._trainer_vel
            np.multiply(nom, self._g0, out=pos)
            pos += self.offset
            np.multiply(nom, self._g1, out=vel)
            vel *= rate
            np.multiply(self._kt, pos, out=self._prod)
            tau += self._prod
            np.multiply(self._dt, vel, out=self._prod)
            tau += self._prod
            # The trainers' own force, K_t (q_n - q) + D_t (qdot_n - qdot), is others' too.
            pos -= q
            pos *= self._kt
            others += pos
            vel -= qd
            vel *= self._dt
            others += vel
            np.multiply(full, pos, out=self._prod)
            self._sum_dt += self._prod
            np.multiply(full, vel, out=self._prod)
            self._sum_dt += self._prod
        # The cycle's sums for the share of the drive others supply (Effort).
        np.multiply(full, full, out=self._prod)
        self._sum_dd += self._prod
        np.multiply(full, others, out=self._prod)
        self._sum_do += self._prod
        # Perceived perturbation: the resisting part of the low-passed robot power, normalized
        # (section V). Filtered before rectified: the power a compliant device exchanges with
        # the body swings both ways within a step, and only a net resistance is felt as one;
        # against the expected power when the person has an expectation (adaptation).
        self.robot_power_lp += (robot_power_w - self.robot_power_lp) * self._a_pert
        self.robot_power_expected += ((self.robot_power_lp - self.robot_power_expected)
                                      * self._a_adapt)
        p = self.resisting_power_w / (mdl.reference_power_w * self.resistance_capacity)
        if mdl.timing_mismatch_cycles > 0.0:
            # The pelvis moved out of phase with what the person expects of it, either way.
            r = self._pelvis_ratio
            self.timing_mismatch_lp += ((abs(math.atan2(r.imag, r.real)) * _INV_TWO_PI
                                         - self.timing_mismatch_lp) * self._a_pert)
            p = max(p, self.timing_mismatch_lp / mdl.timing_mismatch_cycles)
        self.perturbation = min(1.0, p)
        self.stride_factor += (self._stride_target() - self.stride_factor) * self._a_stride
        # Advance the phase; a new cycle draws its cadence and next amplitude factors.
        phi_before = phi
        phi += rate * dt
        if self._stepping:
            left, right = self.step_phases
            if phi_before < left <= phi:
                self._place_foot(1.0, float(q[1]), float(qd[1]))
            elif phi_before < right <= phi:
                self._place_foot(-1.0, float(q[1]), float(qd[1]))
        if phi >= 1.0:
            phi -= 1.0
            self.cycles += 1
            self._amp_cur = self._amp_next
            self._amp_next = 1.0 + subj.amplitude_variability * self.rng.standard_normal(N_BODY)
            self._amp_diff = self._amp_next - self._amp_cur
            self._cycle_factor = self._draw_cycle_factor()
            self._adapt_effort()
        elif phi < 0.0:   # cannot happen while phase_coupling_hz < natural cadence
            phi += 1.0
        self.phase = phi
        return tau
