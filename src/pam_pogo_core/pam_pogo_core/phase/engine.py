"""The replayed reference and the per-sample replay engine (sections II.D-E, Fig. 2, Table IV).

* :class:`ReferenceOutput` gives x_d(T_rep) and xdot_d(T_rep) with a per-axis amplitude scale about
  the midrange and an offset (Table IV (F)); :func:`shaping_problem` says why a scale / offset
  is refused (limits, the device's hard stops and strokes).
* :class:`ReplayEngine` is one replay step: the estimator (eq. (2) or the footswitch baseline),
  the timer (eqs. (3)-(6)) and the output, with its tunables :class:`ReplaySettings`.

``ReplayEngine.step`` / ``reference`` and ``ReferenceOutput.evaluate`` run in the replay node's
500 Hz loop: they allocate nothing per call beyond numpy scalars.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pam_pogo_core.geometry import (N_PAM, N_TASK, OBLIQUITY_AXIS, ROTATION_AXIS, TASK_AXIS_NAMES,
                                    TASK_AXIS_UNITS, Geometry, pam_lengths)
from pam_pogo_core.phase.mean_trajectory import N_STATE, MeanTrajectory
from pam_pogo_core.phase.sync import (FootswitchSync, HeelAnchor, PhaseEstimator, ReplayTimer,
                                      timing_error)
from pam_pogo_core.timing import SAMPLE_PERIOD_S


# ---------------------------------------------------------------------------------------------
# Reference output
# ---------------------------------------------------------------------------------------------
class ReferenceOutput:
    """x_d(T_rep) and xdot_d(T_rep) with per-axis amplitude scale and offset (Table IV (F)).

    ``x = m + s (x_d - m) + o`` about each axis's midrange m, and ``xdot = s dx_d/dT u`` at the
    replay speed u. Linear interpolation between the reference samples, periodic in T.
    """

    def __init__(self, mean: MeanTrajectory) -> None:
        self.mean = mean
        self.samples = mean.samples
        self._mid = mean.midrange[:N_TASK]
        self._dxdT = mean.velocity * mean.period_s
        self._pos = np.empty_like(mean.position)
        self._dpos = np.empty_like(mean.position)
        self._vel = np.empty_like(mean.position)
        self._dvel = np.empty_like(mean.position)
        self.scale = np.ones(N_TASK)
        self.offset = np.zeros(N_TASK)
        self.set_shaping(self.scale, self.offset)

    def set_shaping(self, scale: np.ndarray, offset: np.ndarray) -> None:
        """Precompute the shaped reference (validate first with :func:`shaping_problem`)."""
        self.scale = np.asarray(scale, dtype=float).copy()
        self.offset = np.asarray(offset, dtype=float).copy()
        self._pos[:] = self.shaped_positions(self.scale, self.offset)
        self._dpos[:] = np.roll(self._pos, -1, axis=0) - self._pos
        self._vel[:] = self._dxdT * self.scale
        self._dvel[:] = np.roll(self._vel, -1, axis=0) - self._vel

    def shaped_positions(self, scale: np.ndarray, offset: np.ndarray) -> np.ndarray:
        return self._mid + np.asarray(scale) * (self.mean.position - self._mid) + np.asarray(offset)

    def evaluate(self, t_rep: float, speed: float, position_out: np.ndarray,
                 velocity_out: np.ndarray) -> None:
        """Write x_d(T_rep) and xdot_d(T_rep) at replay speed ``speed`` [1/s] into the outputs."""
        q = (t_rep % 1.0) * self.samples
        i = int(q)
        if i >= self.samples:
            i = self.samples - 1
        w = q - i
        np.multiply(self._dpos[i], w, out=position_out)
        position_out += self._pos[i]
        np.multiply(self._dvel[i], w, out=velocity_out)
        velocity_out += self._vel[i]
        velocity_out *= speed


def shaping_problem(mean: MeanTrajectory | None, scale: np.ndarray, offset: np.ndarray, *,
                    max_scale: float, max_offset: np.ndarray, pogo: bool,
                    geometry: Geometry | None = None,
                    stop_limits: tuple[float, float] | None = None) -> str | None:
    """Why an amplitude scale / offset is refused, or None (checked before anything changes).

    Each value must be finite, the scale in [0, max_scale] (negative would invert the pattern),
    the offset within ``max_offset`` per axis. With ``geometry`` and ``mean``, the shaped reference of the
    axes to be replayed (PAM, and POGO if ``pogo``) must stay within the device: rotation and
    obliquity inside the hard stops (or the tighter ``stop_limits`` (rotation, obliquity) [rad]
    the safety node vents at), every PAM cylinder and POGO knee cylinder inside its stroke, hip
    angles inside their range.
    """
    scale = np.asarray(scale, dtype=float)
    offset = np.asarray(offset, dtype=float)
    max_offset = np.asarray(max_offset, dtype=float)
    if scale.shape != (N_TASK,) or offset.shape != (N_TASK,):
        return f'amplitude_scale and offset need {N_TASK} values'
    for i, name in enumerate(TASK_AXIS_NAMES):
        if not math.isfinite(scale[i]) or not 0.0 <= scale[i] <= max_scale:
            return f'amplitude_scale[{name}]={scale[i]} outside [0, {max_scale}]'
        if not math.isfinite(offset[i]) or abs(offset[i]) > max_offset[i]:
            return (f'offset[{name}]={offset[i]} {TASK_AXIS_UNITS[i]} beyond '
                    f'+-{max_offset[i]} {TASK_AXIS_UNITS[i]}')
    if geometry is None or mean is None:
        return None
    mid = mean.midrange[:N_TASK]
    pos = mid + scale * (mean.position - mid) + offset
    safety = stop_limits or (math.inf, math.inf)
    stops = ((ROTATION_AXIS, geometry.rotation_limit_rad, safety[0]),
             (OBLIQUITY_AXIS, geometry.obliquity_limit_rad, safety[1]))
    for axis, stop, vent in stops:
        lim, what = (stop, 'hard stop') if stop <= vent else (vent, "safety node's limit")
        peak = float(np.max(np.abs(pos[:, axis])))
        if peak > lim:
            return (f'shaped reference reaches {TASK_AXIS_NAMES[axis]} {np.degrees(peak):.1f} deg, '
                    f'beyond the +-{np.degrees(lim):.1f} deg {what}')
    lo, hi = geometry.pam_cylinder.min_length_m, geometry.pam_cylinder.max_length_m
    step = max(1, mean.samples // 200)
    lengths = np.array([pam_lengths(geometry, p) for p in pos[::step, :5]])
    if np.any(lengths < lo) or np.any(lengths > hi):
        return (f'shaped reference needs PAM cylinder lengths {lengths.min():.3f}..'
                f'{lengths.max():.3f} m, outside the stroke [{lo}, {hi}] m')
    if pogo:
        for axis in (5, 7):
            qlo, qhi = geometry.hip_flexion_range_rad
            q = pos[:, axis]
            if q.min() < qlo or q.max() > qhi:
                return (f'shaped reference drives {TASK_AXIS_NAMES[axis]} to '
                        f'{q.min():.2f}..{q.max():.2f} rad, outside [{qlo}, {qhi}] rad')
        klo, khi = geometry.pogo_cylinder.min_length_m, geometry.pogo_cylinder.max_length_m
        for axis in (6, 8):
            q = pos[:, axis]
            if q.min() < klo or q.max() > khi:
                return (f'shaped reference drives {TASK_AXIS_NAMES[axis]} cylinder to '
                        f'{q.min():.3f}..{q.max():.3f} m, outside its stroke [{klo}, {khi}] m')
    return None


def speed_ceiling(mean: MeanTrajectory, scale: np.ndarray, *, pogo: bool,
                  velocity_limit: np.ndarray, max_speed_ratio: float) -> tuple[float, int]:
    """The replay timer's top speed, as a fraction of f0, for a shaped reference.

    The reference velocity is ``scale * dx_d/dt * u / f0``: at the timer's top speed u_max a
    scaled pattern moves faster than the walker taught it. ``velocity_limit`` (9 task axes, the
    speeds the safety node vents at, or a fraction of them) bounds it on every replayed axis
    (PAM, and POGO if ``pogo``): the ceiling is ``max_speed_ratio`` or lower so that the
    reference never reaches the limit. Returns (ceiling, the axis that sets it, -1 if none); a
    ceiling at or below 1 means the reference is too fast even at the taught speed.
    """
    axes = N_TASK if pogo else N_PAM
    peak = np.abs(np.asarray(scale, dtype=float)[:axes]) * mean.peak_velocity[:axes]
    limit = np.asarray(velocity_limit, dtype=float)[:axes]
    ratio = np.full(axes, math.inf)
    moving = peak > 0.0
    ratio[moving] = limit[moving] / peak[moving]
    axis = int(np.argmin(ratio))
    if ratio[axis] >= max_speed_ratio:
        return float(max_speed_ratio), -1
    return float(ratio[axis]), axis


# ---------------------------------------------------------------------------------------------
# One replay step: estimator + timer + footswitch baseline + output (the node's hot path)
# ---------------------------------------------------------------------------------------------
ESTIMATORS = ('state', 'footswitch', 'anchored')


@dataclass(frozen=True)
class ReplaySettings:
    """Tunables of the replay loop (ROS parameters of the replay node).

    Attributes:
        step_period_s: plant step [s]; the timer integrates one step ahead.
        gain: K of eqs. (4)-(6).
        min_speed_ratio, max_speed_ratio: saturation of u, fractions of f0.
        weights: W of eq. (2), 18 values (positions then velocities).
        footswitch_gain, footswitch_lead_lag, footswitch_period_window: see FootswitchSync.
        anchor_gain, heel_debounce_s, anchor_lead, anchor_trail: see HeelAnchor (estimator
            "anchored").
        shaping_ramp_s: a running replay's new amplitude scale / offset is blended in, and
            a new reference installed mid-replay faded in, over this long [s] (0: at once),
            so the reference, and the PD force, do not step.
    """

    step_period_s: float = SAMPLE_PERIOD_S
    gain: float = 2.5
    min_speed_ratio: float = 0.0
    max_speed_ratio: float = 2.0
    weights: tuple[float, ...] = (1.0,) * N_STATE
    footswitch_gain: float = 1.0
    footswitch_lead_lag: float = 0.05
    footswitch_period_window: tuple[float, float] = (0.5, 2.0)
    anchor_gain: float = 1.0
    heel_debounce_s: float = 0.08
    anchor_lead: float = 0.0
    anchor_trail: float = 0.0
    shaping_ramp_s: float = 1.0


class ReplayEngine:
    """The per-sample replay computation for one reference (sections II.D-E, Fig. 2).

    Call :meth:`footswitch_sample` for each footswitch sample and :meth:`step` for each state
    sample k; afterwards :attr:`t_est` (eq. (2)), :attr:`t_phase` (the chosen estimator's, what
    is published; :attr:`phase_known`), :attr:`t_rep`, :attr:`error`, :attr:`speed` describe step
    k and :meth:`reference` gives x_d for step k + 1 (the timer has already advanced).
    """

    def __init__(self, mean: MeanTrajectory, settings: ReplaySettings = ReplaySettings()) -> None:
        self.mean = mean
        self.settings = settings
        self.estimator = PhaseEstimator(mean, settings.weights)
        self.timer = ReplayTimer(mean.nominal_speed, gain=settings.gain,
                                 min_speed_ratio=settings.min_speed_ratio,
                                 max_speed_ratio=settings.max_speed_ratio)
        self.footswitch: FootswitchSync | None = None
        if math.isfinite(mean.heel_strike_phase):
            self.footswitch = FootswitchSync(
                mean.nominal_speed, mean.heel_strike_phase, gain=settings.footswitch_gain,
                lead_lag=settings.footswitch_lead_lag,
                period_window=tuple(settings.footswitch_period_window),
                min_speed_ratio=settings.min_speed_ratio, max_speed_ratio=settings.max_speed_ratio)
        self.anchor: HeelAnchor | None = None
        if math.isfinite(mean.heel_strike_phase):
            self.anchor = HeelAnchor(mean.heel_strike_phase, mean.period_s,
                                     gain=settings.anchor_gain,
                                     debounce_s=settings.heel_debounce_s,
                                     lead=settings.anchor_lead,
                                     trail=settings.anchor_trail)
        self.output = ReferenceOutput(mean)
        self.t_est = 0.0
        # The walker's phase by the chosen estimator (what GaitPhase publishes), and whether it
        # is known (the footswitch baseline's is not before its first stride).
        self.t_phase = 0.0
        self.phase_known = True
        self.distance = 0.0
        self.t_rep = 0.0
        self.error = 0.0
        self.speed = 0.0
        self._align = True

    def footswitch_sample(self, t: float, right_closed: bool) -> bool:
        """Feed the right heel switch; True on a rising edge (False without a heel-strike
        phase in the reference: then neither heel estimator exists)."""
        if self.anchor is not None:
            self.anchor.update(t, right_closed)
        if self.footswitch is None:
            return False
        return self.footswitch.update(t, right_closed, self.timer.t_rep)

    def continue_from(self, other: 'ReplayEngine') -> None:
        """Carry the timer and last estimate over from the engine this one replaces (new settings)."""
        self.timer.reset(other.timer.t_rep)
        self._align = other._align
        self.t_est, self.distance = other.t_est, other.distance
        if self.anchor is not None and other.anchor is not None:
            self.anchor.continue_from(other.anchor)
        self.t_rep, self.error, self.speed = other.t_rep, other.error, other.speed

    def realign(self) -> None:
        """Start the next replay step in phase with the estimate (no initial jolt)."""
        self._align = True

    def restart(self) -> None:
        """The plant restarted (its steps and clock from 0): realign, and forget the heel
        strikes, which are of the old clock (a phase extrapolated from them would run from
        a strike in the future)."""
        self.realign()
        if self.anchor is not None:
            self.anchor.reset()
        if self.footswitch is not None:
            self.footswitch.reset()

    def set_speed_ceiling(self, ratio: float) -> None:
        """Saturate the timer (and the footswitch baseline) at ``ratio`` x f0 instead of the
        settings' ``max_speed_ratio`` (never above it): the shaped reference's velocity limit
        (:func:`speed_ceiling`). Needs ratio > 1, as the settings' own ceiling does."""
        r = min(float(ratio), self.settings.max_speed_ratio)
        if not r > 1.0:
            raise ValueError(f'speed ceiling {ratio} x f0 leaves the replay no room to catch up')
        self.timer.u_max = r * self.timer.nominal_speed
        if self.footswitch is not None:
            self.footswitch.u_max = r * self.footswitch.nominal_speed

    def catch_up(self, steps: int) -> None:
        """Advance the timer over ``steps`` missed samples at the last speed."""
        if steps > 0 and self.speed > 0:
            self.timer.advance(self.speed, steps * self.settings.step_period_s)

    def step(self, t: float, position: np.ndarray, velocity: np.ndarray, *, valid: bool = True,
             replaying: bool, sync: bool, estimator: str = 'state') -> None:
        """Process state sample k at time ``t`` and advance the replay timer to step k + 1."""
        if valid:
            self.t_est, self.distance = self.estimator.estimate(position, velocity)
        use_fs = estimator == 'footswitch' and self.footswitch is not None
        self.phase_known = True
        if estimator == 'anchored' and self.anchor is not None:
            self.t_phase = self.anchor.phase(t, self.t_est)
        elif use_fs:
            p = self.footswitch.phase(t)
            self.phase_known = math.isfinite(p)
            self.t_phase = p if self.phase_known else 0.0
        else:
            self.t_phase = self.t_est
        if not replaying:
            self._align = True
            self.t_rep = self.error = self.speed = 0.0
            return
        # Until the footswitch baseline knows the phase, the timer runs on eq. (2)'s.
        t_phase = self.t_phase if self.phase_known else self.t_est
        if self._align:
            self.timer.reset(t_phase)
            self._align = False
        dt = self.settings.step_period_s
        self.t_rep = self.timer.t_rep
        if use_fs:
            self.error = timing_error(t_phase, self.t_rep)
            self.speed = self.footswitch.speed if sync else self.timer.nominal_speed
            self.timer.advance(self.speed, dt)
        else:
            self.error, self.speed = self.timer.step(t_phase, dt, sync)

    def reference(self, position_out: np.ndarray, velocity_out: np.ndarray) -> float:
        """Write x_d, xdot_d at the advanced timer into the outputs; return T_rep(k + 1)."""
        t_next = self.timer.t_rep
        self.output.evaluate(t_next, self.speed, position_out, velocity_out)
        return t_next
