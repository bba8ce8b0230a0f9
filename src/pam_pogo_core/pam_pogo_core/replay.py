"""The replay node's logic: mode manager, teach buffer and the per-step reference policy.

One definition used by the ``replay`` node (which converts messages, logs and publishes) and by
the in-process runner (``pam_pogo_control.inprocess``), so the two never differ in what the
replay node does. The algorithms (eqs. (2)-(6), the teach) are in :mod:`pam_pogo_core.phase`.

Modes: ``vented`` (the safety status says VENTED; the graph starts there) -> ``backdrive`` when
safety arms; ``teach`` records the 18-D state; ``replay`` drives toward the reference. A
request that is unknown, malformed, unsafe, or made while vented is refused with a reason and
changes nothing. Any request while a recording runs first turns the recording into the new mean
trajectory (refused, keeping the old reference and the recording, if the teach is unusable);
``cancel`` discards a running recording instead.

Per step (:meth:`ReplayManager.step`): from the kinematic state of plant step k (and the
footswitch samples up to k) the reference of step k + 1 and the gait phase of step k, with the
gain multipliers of the reference (:mod:`pam_pogo_core.assist`: the phase schedule in force
times the assistance level, which adapts once per replay cycle with ``assist: adaptive``).
"""
from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from pam_pogo_core import assist, phase
from pam_pogo_core.blend import hermite_fade, smoothstep
from pam_pogo_core.errors import TeachError
from pam_pogo_core.geometry import N_TASK, POGO_AXES, TASK_AXIS_NAMES, TASK_AXIS_UNITS, Geometry
from pam_pogo_core.safety import SafetyConfig, config_from_file

MODES = ('vented', 'backdrive', 'teach', 'replay')
REQUESTS = ('backdrive', 'teach', 'replay', 'cancel')
#: How a refused teach's answer ends: the teach error, then this (a client that wants to teach
#: again cancels, a client that wants more data waits and asks again).
TEACH_KEPT = 'recording continues (mode cancel discards it)'


@dataclass
class ModeRequest:
    """A ``SetMode`` request (pam_pogo_msgs/srv/SetMode), transport-free, with its defaults."""

    mode: str
    sync: bool = True
    estimator: str = 'state'
    pogo: bool = False
    teach_pogo: bool = False
    amplitude_scale: Sequence[float] = (1.0,) * N_TASK
    offset: Sequence[float] = (0.0,) * N_TASK
    assist: str = 'fixed'
    gain_schedule: str = ''


@dataclass
class ShapingLimits:
    """What an amplitude scale / offset may be (the replay node's parameters), and what the
    safety node vents at (its parameters file, the replay node's ``safety_file``): a shaped
    reference beyond those would be vented mid-replay, so SetMode refuses it, and the replay
    timer's top speed is lowered to keep the reference's velocity inside them."""

    max_amplitude_scale: float = 2.0
    max_offset_m: float = 0.05
    max_offset_rad: float = 0.2
    check_workspace: bool = True
    max_gain_scale: float = 3.0
    # The safety node's over-speed limits of the 9 task axes (pelvis_velocity_limit then
    # pogo_velocity_limit) and hard-stop limits; the fraction of the speeds a reference may use.
    velocity_limit: tuple[float, ...] = (SafetyConfig.pelvis_velocity_limit
                                         + SafetyConfig.pogo_velocity_limit)
    rotation_limit_rad: float = SafetyConfig.rotation_limit_rad
    obliquity_limit_rad: float = SafetyConfig.obliquity_limit_rad
    reference_velocity_fraction: float = 1.0

    def max_offset(self) -> np.ndarray:
        return np.array([self.max_offset_m if u == 'm' else self.max_offset_rad
                         for u in TASK_AXIS_UNITS])

    def with_safety(self, safety: SafetyConfig) -> 'ShapingLimits':
        """These limits with the safety node's hard-stop and over-speed limits."""
        return dataclasses.replace(
            self, velocity_limit=tuple(safety.pelvis_velocity_limit)
            + tuple(safety.pogo_velocity_limit),
            rotation_limit_rad=float(safety.rotation_limit_rad),
            obliquity_limit_rad=float(safety.obliquity_limit_rad))

    def reference_velocity_limit(self) -> np.ndarray:
        """(9,) the fastest a replayed reference may move each task axis."""
        return self.reference_velocity_fraction * np.asarray(self.velocity_limit, dtype=float)


@dataclass
class ReplayStep:
    """The outputs of one step (arrays reused from step to step)."""

    step: int = -1                      # the kinematic state's step k
    # /pam/reference, for step k + 1
    position: np.ndarray = field(default_factory=lambda: np.zeros(N_TASK))
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(N_TASK))
    replay_time: float = 0.0
    pam_active: bool = False
    pogo_active: bool = False
    gain_scale_p: np.ndarray = field(default_factory=lambda: np.ones(N_TASK))
    gain_scale_d: np.ndarray = field(default_factory=lambda: np.ones(N_TASK))
    # /pam/gait_phase, of step k
    estimator: str = 'state'
    sync: bool = True
    replaying: bool = False
    t_est: float = 0.0
    t_rep: float = 0.0
    error: float = 0.0
    speed: float = 0.0
    nominal_speed: float = 0.0
    match_distance: float = 0.0


_constant_schedule = assist.GainSchedule.constant


@dataclass
class AssistState:
    """The assistance at a replay cycle boundary (``/pam/assist``, pam_pogo_msgs/AssistState)."""

    t: float = 0.0                      # sim time of the boundary [s]
    cycle: int = 0                      # replay cycles completed since the replay started
    samples: int = 0                    # steps of the finished cycle (0: the replay starts)
    assist: str = 'fixed'
    level: np.ndarray = field(default_factory=lambda: np.ones(N_TASK))
    mean_level: float = 1.0
    error: np.ndarray = field(default_factory=lambda: np.zeros(N_TASK))
    pattern_error: float = 0.0
    schedule: assist.GainSchedule = field(default_factory=_constant_schedule)


def replay_problem(mean: phase.MeanTrajectory, scale: np.ndarray, offset: np.ndarray, *,
                   pogo: bool, limits: ShapingLimits, geometry: Geometry,
                   max_speed_ratio: float) -> str | None:
    """SetMode's reason to refuse replaying ``mean`` with this amplitude scale and offset (PAM,
    and POGO if ``pogo``), or None: the shaping limits; with ``check_workspace`` the device's
    strokes and the hard stops (the tighter of geometry's and the safety node's); and the
    safety node's over-speed limits, which the shaped reference must not reach at the taught
    speed (:func:`pam_pogo_core.phase.speed_ceiling`; faster replays are capped below them)."""
    reason = phase.shaping_problem(
        mean, scale, offset, max_scale=limits.max_amplitude_scale,
        max_offset=limits.max_offset(), pogo=pogo,
        geometry=geometry if limits.check_workspace else None,
        stop_limits=(limits.rotation_limit_rad, limits.obliquity_limit_rad))
    if reason:
        return reason
    ceiling, axis = phase.speed_ceiling(mean, scale, pogo=pogo,
                                        velocity_limit=limits.reference_velocity_limit(),
                                        max_speed_ratio=max_speed_ratio)
    if ceiling > 1.0:
        return None
    name, unit = TASK_AXIS_NAMES[axis], TASK_AXIS_UNITS[axis]
    taught = float(mean.peak_velocity[axis])
    which = 'pelvis_velocity_limit' if axis < POGO_AXES.start else 'pogo_velocity_limit'
    share = ('' if limits.reference_velocity_fraction == 1.0
             else f'{limits.reference_velocity_fraction:g} x ')
    return (f'shaped reference moves {name} at up to {abs(scale[axis]) * taught:.3g} {unit}/s '
            f'at the taught speed, beyond {share}the safety node\'s {which} '
            f'({limits.velocity_limit[axis]:g} {unit}/s), which would vent the replay: '
            f'amplitude_scale[{name}] must stay below '
            f'{limits.reference_velocity_limit()[axis] / taught:.3g}')


def ceiling_problem(schedule: assist.GainSchedule, assist_mode: str,
                    settings: assist.AssistSettings, limits: ShapingLimits) -> str:
    """Why a schedule with an assistance mode can exceed the gain ceiling, or '': its peak
    times the highest level the mode reaches (a_max adaptive, a_0 fixed) against
    ``max_gain_scale``. SetMode, the node's run-time parameters and the protocol's command line
    check with this."""
    top = settings.max_level if assist_mode == 'adaptive' else settings.initial_level
    if schedule.peak * top > limits.max_gain_scale + 1e-12:
        return (f'gain_schedule {schedule.name!r} peaks at {schedule.peak:g} x the configured '
                f'gains; with assist {assist_mode} (level up to {top:g}) that is '
                f'{schedule.peak * top:g} x, above max_gain_scale {limits.max_gain_scale:g}')
    return ''


class ReplayManager:
    """Mode manager, teach buffer, phase estimation and replay timer of one workcell."""

    def __init__(self, geometry: Geometry, settings: phase.ReplaySettings,
                 teach: phase.TeachConfig, *, teach_max_samples: int,
                 limits: ShapingLimits | None = None,
                 on_mean: Callable[[phase.MeanTrajectory], None] | None = None,
                 schedules: dict[str, assist.GainSchedule] | None = None,
                 assist_settings: assist.AssistSettings | None = None,
                 on_assist: Callable[['AssistState'], None] | None = None) -> None:
        self.geometry = geometry
        self.settings = settings
        self.teach_config = teach
        self.limits = limits or ShapingLimits()
        #: Called with the new mean trajectory whenever one is installed (publish it).
        self.on_mean = on_mean
        self.mode = 'vented'
        self.sync = True
        self.estimator = 'state'
        self.pogo = False
        self.scale = np.ones(N_TASK)
        self.offset = np.zeros(N_TASK)
        self.message = 'waiting for the safety status (the graph starts vented)'
        self.mean: phase.MeanTrajectory | None = None
        self.engine: phase.ReplayEngine | None = None
        # A running recording: None, 'teach' (backdrive teach) or 'legs' (replay + teach_pogo).
        self.recording: str | None = None
        self.record_pogo = False
        self.teach_buffer = phase.TeachBuffer(max_samples=int(teach_max_samples))
        self.safety_armed: bool | None = None     # None: no safety status yet
        self.out = ReplayStep()
        self.teach_overflowed = False             # set when the buffer first refuses a sample
        self._fs_queue: deque = deque(maxlen=4096)
        self._fs_last_step = -1
        self._fs_right = False
        self._last_step = -1
        self._last_t = 0.0
        # Assistance (pam_pogo_core.assist): the schedules by name, the one in force, the one
        # requested (in force from the next replay cycle boundary), the assist-as-needed loop.
        self.schedules = schedules or {assist.CONSTANT: assist.GainSchedule.constant()}
        self.schedule = self.schedules[assist.CONSTANT]
        self.schedule_requested = self.schedule
        self.assist_requested = 'fixed'
        self.assist = assist.AssistAsNeeded(assist_settings or assist.AssistSettings())
        #: Called with :attr:`assist_state` at each replay cycle boundary and when a replay
        #: starts (publish it).
        self.on_assist = on_assist
        self.assist_state = AssistState()
        #: The replay timer's top speed in force [x f0] and the task axis whose over-speed
        #: limit sets it (-1: the settings' max_speed_ratio does).
        self.speed_ceiling = settings.max_speed_ratio
        self.speed_ceiling_axis = -1
        self._prev_t_rep = -1.0          # T_rep of the previous reference (-1: none yet)
        self._schedule_phase0 = 0.0      # T_rep of the schedule's origin
        self._pattern_pos = np.zeros(N_TASK)
        self._pattern_vel = np.zeros(N_TASK)
        self._sched_p = np.ones(N_TASK)
        self._sched_d = np.ones(N_TASK)
        # A shaping ramp (settings.shaping_ramp_s): the reference blends from the shaping in
        # force before (a second output of the same mean) to the new one, steps k0 .. k0 + n.
        self._ramp_from: phase.ReferenceOutput | None = None
        self._ramp_active = False
        self._ramp_k0 = 0
        self._ramp_steps = 1
        self._ramp_s = 0.0
        self._ramp_pos = np.zeros(N_TASK)
        self._ramp_vel = np.zeros(N_TASK)
        self._ramp_d = np.zeros(N_TASK)
        self._ramp_dv = np.zeros(N_TASK)
        # A new reference installed mid-replay: the step between the last reference sent (its
        # continuation) and the new one's first is faded out over shaping_ramp_s, on the axes
        # under position control before and after (a group that engages the controller fades).
        self._fade_active = False
        self._fade_pending = False       # the step is measured at the first new reference
        self._fade_k0 = 0
        self._fade_steps = 1
        self._fade_s = 0.0
        self._fade_prev_k = 0            # the step the last reference sent was for
        self._fade_prev_x = np.zeros(N_TASK)
        self._fade_prev_v = np.zeros(N_TASK)
        self._fade_axes = np.zeros(N_TASK, dtype=bool)
        self._fade_e = np.zeros(N_TASK)
        self._fade_ev = np.zeros(N_TASK)
        self._fade_tmp = np.zeros(N_TASK)

    # -- settings -----------------------------------------------------------------------------
    def replace_settings(self, settings: phase.ReplaySettings) -> None:
        """New replay settings; a running engine continues from its state. Raises ValueError
        (nothing changed) if the settings do not work with the reference."""
        if self.engine is not None and self.mean is not None:
            engine = phase.ReplayEngine(self.mean, settings)
            engine.continue_from(self.engine)
            engine.output.set_shaping(self.scale, self.offset)
            self.engine = engine
        self.settings = settings
        self._apply_speed_ceiling()

    def _ceiling(self, mean: phase.MeanTrajectory, scale: np.ndarray,
                 pogo: bool) -> tuple[float, int]:
        return phase.speed_ceiling(mean, scale, pogo=pogo,
                                   velocity_limit=self.limits.reference_velocity_limit(),
                                   max_speed_ratio=self.settings.max_speed_ratio)

    def _apply_speed_ceiling(self) -> None:
        """Saturate the engine's timer where the shaped reference reaches the safety node's
        over-speed limits (SetMode has refused a replay too fast even at the taught speed);
        during a shaping ramp for the larger of the two scales of each axis."""
        if self.engine is None or self.mean is None:
            return
        scale = self.scale
        if self._ramp_active:
            scale = np.maximum(np.abs(scale), np.abs(self._ramp_from.scale))
        ratio, axis = self._ceiling(self.mean, scale, self.pogo)
        if ratio <= 1.0:
            ratio, axis = self.settings.max_speed_ratio, -1   # no such replay is accepted
        self.engine.set_speed_ceiling(ratio)
        self.speed_ceiling, self.speed_ceiling_axis = ratio, axis

    def set_limits(self, limits: ShapingLimits) -> str:
        """New shaping limits (the safety node's limits changed at run time): later requests
        are checked against them and a running replay's speed ceiling follows them at once.
        Returns why the running replay's shaped reference now reaches them even at the taught
        speed (the safety node may vent it; SetMode would refuse it now), or ''."""
        self.limits = limits
        self._apply_speed_ceiling()
        if self.mode != 'replay' or self.mean is None:
            return ''
        return replay_problem(self.mean, self.scale, self.offset, pogo=self.pogo, limits=limits,
                              geometry=self.geometry,
                              max_speed_ratio=self.settings.max_speed_ratio) or ''

    def assist_limits_problem(self, limits: ShapingLimits,
                              settings: assist.AssistSettings) -> str:
        """Why new limits / assistance constants do not hold for the schedule and assistance
        in force or requested, or '' (the node's run-time parameter check)."""
        for schedule, mode in ((self.schedule, self.assist.mode),
                               (self.schedule_requested, self.assist_requested)):
            reason = ceiling_problem(schedule, mode, settings, limits)
            if reason:
                return f'{reason} (in force or requested now)'
        return ''

    def install(self, mean: phase.MeanTrajectory,
                engine: phase.ReplayEngine | None = None) -> None:
        """Make ``mean`` the reference; the next replay step starts in phase with the estimate."""
        engine = engine or phase.ReplayEngine(mean, self.settings)
        engine.output.set_shaping(self.scale, self.offset)
        self.mean = mean
        self.engine = engine
        self._ramp_active = False
        self._ramp_from = None
        if self.on_mean is not None:
            self.on_mean(mean)

    # -- the hot path -------------------------------------------------------------------------
    def add_footswitch(self, step: int, t: float, right: bool) -> None:
        """Queue a footswitch sample; it is used with the kinematic state of the same step, so
        the order in which the two streams arrive does not change the result."""
        self._fs_queue.append((step, t, right))

    def _consume_footswitches(self, step: int) -> None:
        q = self._fs_queue
        while q and q[0][0] <= step:
            k, t, right = q.popleft()
            if k <= self._fs_last_step:
                continue   # re-published sample (lockstep start-up)
            self._fs_last_step = k
            rising = right and not self._fs_right
            self._fs_right = right
            if rising and self.recording is not None:
                self.teach_buffer.add_heel_strike(t)
            if self.engine is not None:
                self.engine.footswitch_sample(t, right)

    def step(self, k: int, t: float, position: np.ndarray, velocity: np.ndarray,
             valid: bool) -> bool:
        """The kinematic state of step ``k`` (time ``t`` [s]): fill :attr:`out` with the gait
        phase of k and the reference of k + 1. Returns False for a repeated step (the plant
        re-publishing a sample): :attr:`out` is unchanged, answer it again."""
        if k == self._last_step:
            return False
        gap = k - self._last_step - 1 if self._last_step >= 0 and k > self._last_step else 0
        if k < self._last_step:
            self._fs_last_step = -1   # the plant restarted
            if self.engine is not None:
                self.engine.restart()
            if self._ramp_active:     # the controller re-engages: no blend to finish
                self._ramp_active = False
                self._apply_speed_ceiling()
            self._fade_active = self._fade_pending = False
        self._last_step = k
        self._last_t = t
        self._consume_footswitches(k)
        if self.recording is not None and valid:
            if not self.teach_buffer.append(t, position, velocity) and \
                    self.teach_buffer.overflowed:
                self.teach_overflowed = True
        replaying = self.mode == 'replay'
        out = self.out
        eng = self.engine
        out.step = k
        out.estimator = self.estimator
        out.sync = self.sync
        out.replaying = replaying
        if eng is not None:
            if gap and replaying:
                eng.catch_up(gap)
            eng.step(t, position, velocity, valid=valid, replaying=replaying, sync=self.sync,
                     estimator=self.estimator)
            phase_known = eng.phase_known
            out.t_est = eng.t_phase
            out.t_rep = eng.t_rep
            out.error = eng.error
            out.speed = eng.speed
            out.nominal_speed = eng.timer.nominal_speed
            out.match_distance = eng.distance
        else:
            out.t_est = out.t_rep = out.error = out.speed = out.nominal_speed = 0.0
            out.match_distance = 0.0
            phase_known = False
        if replaying and eng is not None:
            if self._prev_t_rep >= 0.0 and valid and phase_known:
                # The walker's shape error: the measured pose against the reference at the
                # phase the estimator places them (eq. (2)'s best match), not at the replay's
                # T_rep: a timing lag is the synchronization's to correct, not a shortfall of
                # the person's that more stiffness should make up.
                eng.output.evaluate(out.t_est, 0.0, self._pattern_pos, self._pattern_vel)
                self.assist.accumulate(position, self._pattern_pos)
            out.replay_time = eng.reference(out.position, out.velocity)
            if self._ramp_active:
                self._blend_shaping(k + 1, out, eng.speed)
            if self._fade_active:
                self._fade_step(k + 1, out)
            out.pam_active = True
            out.pogo_active = self.pogo
            if not self.pogo:
                out.position[POGO_AXES] = position[POGO_AXES]
                out.velocity[POGO_AXES] = 0.0
            if out.replay_time < self._prev_t_rep - 0.5:
                self._cycle_boundary(t)
            self._prev_t_rep = out.replay_time
            self._gain_scales(out)
        else:
            # Not under position control: hold the measured pose (no PD force if ever used).
            out.position[:] = position
            out.velocity[:] = 0.0
            out.replay_time = 0.0
            out.pam_active = False
            out.pogo_active = False
            out.gain_scale_p[:] = 1.0
            out.gain_scale_d[:] = 1.0
        return True

    def _ramp_fraction(self, k: int) -> float:
        return min(1.0, max(0.0, (k - self._ramp_k0) / self._ramp_steps))

    def _blend_shaping(self, k: int, out: ReplayStep, speed: float) -> None:
        """The reference of step ``k`` during a shaping ramp: a smoothstep b from the old
        shaping's reference to the new one's, ``x = x_old + b (x_new - x_old)``, and its
        velocity with the ramp's own rate ``db/dt (x_new - x_old)``."""
        x = self._ramp_fraction(k)
        if x >= 1.0:
            self._ramp_active = False
            self._apply_speed_ceiling()     # the new shaping's own ceiling from now on
            return
        b, db = smoothstep(x)
        db /= self._ramp_s
        self._ramp_from.evaluate(out.replay_time, speed, self._ramp_pos, self._ramp_vel)
        d, dv = self._ramp_d, self._ramp_dv
        np.subtract(out.position, self._ramp_pos, out=d)
        np.subtract(out.velocity, self._ramp_vel, out=dv)
        np.multiply(d, b, out=out.position)
        out.position += self._ramp_pos
        np.multiply(dv, b, out=out.velocity)
        out.velocity += self._ramp_vel
        d *= db
        out.velocity += d

    def _fade_step(self, k: int, out: ReplayStep) -> None:
        """The reference of step ``k`` while a new reference's step is faded out: at its first
        step the new reference is off the old one's continuation (the last reference sent plus
        its velocity times the steps since) by ``e`` and ``ev``; ``out`` gets the cubic Hermite
        fade of both, so it starts at the continuation with its velocity and ends on the new
        reference, both without a step."""
        e, ev, tmp = self._fade_e, self._fade_ev, self._fade_tmp
        if self._fade_pending:
            self._fade_pending = False
            self._fade_k0 = k
            np.multiply(self._fade_prev_v, (k - self._fade_prev_k) * self.settings.step_period_s,
                        out=e)
            e += self._fade_prev_x
            e -= out.position
            np.subtract(self._fade_prev_v, out.velocity, out=ev)
            e *= self._fade_axes             # the others are not faded
            ev *= self._fade_axes
        p, dp, q, dq = hermite_fade((k - self._fade_k0) / self._fade_steps)
        if p == 0.0 and q == 0.0:
            self._fade_active = False
            return
        np.multiply(e, p, out=tmp)
        out.position += tmp
        np.multiply(ev, self._fade_s * q, out=tmp)
        out.position += tmp
        np.multiply(e, dp / self._fade_s, out=tmp)
        out.velocity += tmp
        np.multiply(ev, dq, out=tmp)
        out.velocity += tmp

    def _start_fade(self, pogo_before: bool) -> None:
        """Fade the new reference in from the last one sent (``self.out``) over
        shaping_ramp_s."""
        self._fade_prev_x[:] = self.out.position
        self._fade_prev_v[:] = self.out.velocity
        self._fade_prev_k = self.out.step + 1
        self._fade_axes[:] = False
        self._fade_axes[:POGO_AXES.start] = True
        self._fade_axes[POGO_AXES] = pogo_before and self.pogo
        self._fade_s = float(self.settings.shaping_ramp_s)
        self._fade_steps = max(1, round(self._fade_s / self.settings.step_period_s))
        self._fade_active = self._fade_pending = True

    def _shaping_in_force(self) -> tuple[np.ndarray, np.ndarray]:
        """The scale and offset of the last reference (a ramp's blend of the two)."""
        if not self._ramp_active:
            return self.scale.copy(), self.offset.copy()
        b = smoothstep(self._ramp_fraction(self._last_step + 1))[0]
        old = self._ramp_from
        return (old.scale + b * (self.scale - old.scale),
                old.offset + b * (self.offset - old.offset))

    def _start_ramp(self, scale: np.ndarray, offset: np.ndarray) -> None:
        """Blend from ``scale`` / ``offset`` to the shaping in force over shaping_ramp_s."""
        if self._ramp_from is None:
            self._ramp_from = phase.ReferenceOutput(self.mean)
        self._ramp_from.set_shaping(scale, offset)
        self._ramp_s = float(self.settings.shaping_ramp_s)
        self._ramp_steps = max(1, round(self._ramp_s / self.settings.step_period_s))
        self._ramp_k0 = self._last_step + 1
        self._ramp_active = True

    def _gain_scales(self, out: ReplayStep) -> None:
        """The reference's gain multipliers: schedule at its phase times the level."""
        sp, sd = self._sched_p, self._sched_d
        self.schedule.evaluate(out.replay_time - self._schedule_phase0, sp, sd)
        ceiling = self.limits.max_gain_scale
        level = self.assist.level
        np.multiply(sp, level, out=out.gain_scale_p)
        np.minimum(out.gain_scale_p, ceiling, out=out.gain_scale_p)
        np.multiply(sd, level, out=out.gain_scale_d)
        np.minimum(out.gain_scale_d, ceiling, out=out.gain_scale_d)

    def _cycle_boundary(self, t: float) -> None:
        """T_rep wrapped: the assistance's per-cycle update, then what was requested during
        the cycle (schedule, assistance mode: ``fixed`` goes back to a_0) takes effect."""
        report = self.assist.end_cycle()
        if self.assist_requested != self.assist.mode:
            self.assist.mode = self.assist_requested
            if self.assist.mode == 'fixed':
                self.assist.level[:] = self.assist.settings.initial_level
        self._activate_schedule(self.schedule_requested)
        self._announce_assist(t, report)

    def _activate_schedule(self, schedule: assist.GainSchedule) -> None:
        self.schedule = schedule
        hs = self.mean.heel_strike_phase if self.mean is not None else math.nan
        self._schedule_phase0 = hs if schedule.origin == 'right_heel_strike' else 0.0

    def _announce_assist(self, t: float, report: assist.CycleReport | None) -> None:
        st = self.assist_state
        st.t = t
        st.assist = self.assist.mode
        st.schedule = self.schedule
        st.level[:] = self.assist.level
        st.mean_level = self.assist.mean_level()
        if report is None:
            st.cycle, st.samples, st.pattern_error = self.assist.cycles, 0, 0.0
            st.error[:] = 0.0
        else:
            st.cycle, st.samples = report.cycle + 1, report.samples
            st.error[:] = report.error
            st.pattern_error = report.pattern_error
        if self.on_assist is not None:
            self.on_assist(st)

    # -- safety -------------------------------------------------------------------------------
    def on_safety(self, armed: bool, why: str = '') -> bool:
        """The safety status (ARMED or VENTED, with the fault's name or message). Returns True
        when the mode changed (:attr:`message` says how)."""
        previous = self.safety_armed
        self.safety_armed = armed
        if not armed:
            if self.mode != 'vented' or previous is None:
                dropped = ' (teach recording discarded)' if self.recording else ''
                self._stop_recording()
                was_replaying = self.mode == 'replay'
                self.assist.reset()
                self._prev_t_rep = -1.0
                self.mode = 'vented'
                if was_replaying:
                    self._announce_assist(self._last_t, None)   # the level is back at a_0
                self.message = f'safety vented: {why or "vented"}{dropped}'
                return True
        elif self.mode == 'vented':
            self.mode = 'backdrive'
            self.message = 'safety armed: backdrive'
            return True
        return False

    def deactivate(self) -> None:
        """No references while inactive: the controller backdrives (or is safe, vented)."""
        self._stop_recording()
        self.mode = 'backdrive' if self.safety_armed else 'vented'
        self.message = 'the replay node is inactive: no references'

    # -- requests -----------------------------------------------------------------------------
    def set_mode(self, req: ModeRequest) -> tuple[bool, str]:
        """Validate everything first; change state only when the whole request is acceptable.
        On success :attr:`message` is the answer."""
        ok, message = self._set_mode(req)
        if ok:
            self.message = message
        return ok, message

    def _set_mode(self, req: ModeRequest) -> tuple[bool, str]:
        mode = req.mode.strip().lower()
        if mode not in REQUESTS:
            return False, f'unknown mode {req.mode!r}; one of {", ".join(REQUESTS)}'
        if self.mode == 'vented':
            return False, f'workcell is vented ({self.message}); reset safety first'
        estimator = req.estimator.strip().lower() or 'state'
        if estimator not in phase.ESTIMATORS:
            return False, f'unknown estimator {req.estimator!r}; one of {", ".join(phase.ESTIMATORS)}'
        scale = np.asarray(req.amplitude_scale, dtype=float)
        offset = np.asarray(req.offset, dtype=float)
        assist_mode = (req.assist or 'fixed').strip().lower()
        if assist_mode not in assist.ASSIST_MODES:
            return False, (f'unknown assist {req.assist!r}; one of '
                           f'{", ".join(assist.ASSIST_MODES)}')
        schedule_name = (req.gain_schedule or assist.CONSTANT).strip()
        schedule = self.schedules.get(schedule_name)
        if schedule is None:
            return False, (f'unknown gain_schedule {req.gain_schedule!r}; one of '
                           f'{", ".join(sorted(self.schedules))}')
        reason = ceiling_problem(schedule, assist_mode, self.assist.settings, self.limits)
        if reason:
            return False, reason
        if mode == 'cancel':
            if self.recording is None:
                return False, 'no teach recording to cancel'
            was = self.recording
            self._stop_recording()
            if was == 'teach':
                self.mode = 'backdrive'
                return True, 'teach cancelled, recording discarded: backdrive'
            return True, 'leg teach cancelled, recording discarded: replay continues'
        if req.teach_pogo and (mode != 'replay' or req.pogo):
            return False, ('teach_pogo records the legs while PAM replays: needs mode replay '
                           'with pogo false')
        # A running recording becomes the candidate reference (nothing installed yet).
        mean = self.mean
        note = ''
        if self.recording is not None:
            try:
                mean, report = self._compute_teach()
            except TeachError as exc:
                return False, f'{exc}; {TEACH_KEPT}'
            note = f'new mean trajectory: {report.summary()}; '
        lim = self.limits
        # Scale and offset are replay settings; outside replay they only have to be sane.
        if mode in ('teach', 'backdrive'):
            reason = phase.shaping_problem(None, scale, offset,
                                           max_scale=lim.max_amplitude_scale,
                                           max_offset=lim.max_offset(), pogo=False)
            if reason:
                return False, reason
        if mode == 'teach':
            self._commit(mean, mode='teach', sync=req.sync, estimator=estimator,
                         pogo=bool(req.pogo), scale=scale, offset=offset,
                         assist_mode=assist_mode, schedule=schedule)
            self._start_recording('teach', bool(req.pogo))
            what = 'PAM + POGO' if req.pogo else 'PAM'
            return True, f'{note}teach: recording {what} in backdrive'
        if mode == 'backdrive':
            self._commit(mean, mode='backdrive', sync=req.sync, estimator=estimator,
                         pogo=bool(req.pogo), scale=scale, offset=offset,
                         assist_mode=assist_mode, schedule=schedule)
            return True, f'{note}backdrive'
        # replay
        if mean is None:
            return False, 'no reference: teach one (mode teach) or load one first'
        if req.pogo and not mean.has_pogo:
            return False, ('the reference has no taught POGO axes: teach the legs first '
                           '(replay with teach_pogo) or replay PAM only')
        if schedule.origin == 'right_heel_strike' and not math.isfinite(mean.heel_strike_phase):
            return False, (f'gain_schedule {schedule_name!r} is timed from the right heel '
                           'strike, unknown for this reference (taught without footswitches, '
                           'or planned)')
        if estimator != 'state' and not math.isfinite(mean.heel_strike_phase):
            return False, (f'the {estimator} estimator needs the reference\'s heel-strike phase, '
                           'unknown for this reference (taught without footswitches, or planned)')
        reason = replay_problem(mean, scale, offset, pogo=bool(req.pogo), limits=lim,
                                geometry=self.geometry,
                                max_speed_ratio=self.settings.max_speed_ratio)
        if reason:
            return False, reason
        self._commit(mean, mode='replay', sync=req.sync, estimator=estimator,
                     pogo=bool(req.pogo), scale=scale, offset=offset,
                     assist_mode=assist_mode, schedule=schedule)
        if req.teach_pogo:
            self._start_recording('legs', True)
        parts = [f'sync {"on" if self.sync else "off"}', f'estimator {self.estimator}',
                 'PAM + POGO' if self.pogo else 'PAM only']
        if assist_mode != 'fixed' or schedule.name != assist.CONSTANT:
            pending = self.schedule is not schedule or self.assist.mode != assist_mode
            when = ' from the next cycle' if pending else ''
            parts.append(f'assist {assist_mode}, gain schedule {schedule.name}{when}')
        if self._ramp_active:
            parts.append(f'new shaping blended in over {self._ramp_s:g} s')
        if self._fade_pending:
            parts.append(f'new reference faded in over {self._fade_s:g} s')
        if self.speed_ceiling_axis >= 0:
            parts.append(f'replay speed capped at {self.speed_ceiling:.2f} x the taught '
                         f'({TASK_AXIS_NAMES[self.speed_ceiling_axis]} over-speed limit)')
        if req.teach_pogo:
            parts.append('recording the legs (next set_mode computes the PAM + POGO reference)')
        return True, f'{note}replay: ' + ', '.join(parts)

    def _compute_teach(self) -> tuple[phase.MeanTrajectory, object]:
        buf = self.teach_buffer
        if len(buf) < 2:
            raise TeachError('teach too short: nothing recorded yet')
        mean, report = phase.compute_mean_trajectory(
            buf.t, buf.position, buf.velocity, heel_strikes=buf.heel_strikes,
            has_pogo=self.record_pogo, config=self.teach_config, source='teach')
        if not self.record_pogo and self.mean is not None and self.mean.has_pogo:
            mean = mean.with_pogo_from(self.mean)
        return mean, report

    def _commit(self, mean, *, mode: str, sync: bool, estimator: str, pogo: bool,
                scale: np.ndarray, offset: np.ndarray, assist_mode: str = 'fixed',
                schedule: assist.GainSchedule | None = None) -> None:
        was_replaying = self.mode == 'replay'
        # Another replay (a new reference, sync, estimator, legs or shaping) starts the
        # assistance afresh; changing only the assistance or the schedule continues it.
        same_replay = was_replaying and mean is self.mean and bool(sync) == self.sync and \
            estimator == self.estimator and pogo == self.pogo and \
            np.array_equal(scale, self.scale) and np.array_equal(offset, self.offset)
        self.assist_requested = assist_mode
        self.schedule_requested = schedule or self.schedules[assist.CONSTANT]
        self._stop_recording()
        # A running replay that changes its shaping blends into it (another reference is faded
        # in below; no replay before or after needs either: the controller fades a group in);
        # one that changes something else (sync, estimator, assistance) lets a blend go on.
        same_reference = was_replaying and mode == 'replay' and mean is self.mean
        reshaped = not (np.array_equal(scale, self.scale) and np.array_equal(offset, self.offset))
        ramp_from = None
        if same_reference and reshaped and self.settings.shaping_ramp_s > 0.0:
            ramp_from = self._shaping_in_force()
        if not (same_reference and not reshaped):
            self._ramp_active = False
        # A new reference mid-replay is faded in from the last one sent (which may be a blend).
        fade = was_replaying and mode == 'replay' and mean is not self.mean and \
            self.out.replaying and self.settings.shaping_ramp_s > 0.0
        pogo_before = self.pogo
        if mode != 'replay':
            self._fade_active = self._fade_pending = False
        self.sync = bool(sync)
        self.estimator = estimator
        self.pogo = pogo
        self.scale = scale.copy()
        self.offset = offset.copy()
        if mean is not self.mean:
            self.install(mean)
            if self.engine is not None:
                self.engine.realign()
        elif self.engine is not None:
            self.engine.output.set_shaping(self.scale, self.offset)
            if not was_replaying:
                self.engine.realign()
        self.mode = mode
        if ramp_from is not None:
            self._start_ramp(*ramp_from)
        if fade:
            self._start_fade(pogo_before)
        self._apply_speed_ceiling()
        if mode == 'replay':
            replayed = np.zeros(N_TASK, dtype=bool)
            replayed[:POGO_AXES.start] = True
            replayed[POGO_AXES] = pogo
            self.assist.set_axes(self.mean.amplitude[:N_TASK] * np.abs(self.scale), replayed)
            if not same_replay:
                # A replay starts at a_0 with the requested schedule and assistance.
                self.assist.mode = assist_mode
                self.assist.reset()
                self._prev_t_rep = -1.0
                self._activate_schedule(self.schedule_requested)
                self._announce_assist(self._last_t, None)

    def _start_recording(self, kind: str, pogo: bool) -> None:
        self.teach_buffer.clear()
        self.recording = kind
        self.record_pogo = pogo
        self.teach_overflowed = False

    def _stop_recording(self) -> None:
        self.recording = None
        self.teach_buffer.clear()

    # -- references on disk -------------------------------------------------------------------
    def save(self, path: str) -> tuple[bool, str]:
        if self.mean is None:
            return False, 'no reference to save'
        try:
            saved = self.mean.save(path)
        except phase.MeanTrajectoryError as exc:
            return False, str(exc)
        return True, f'saved to {saved}'

    def load(self, path: str) -> tuple[bool, str]:
        """Load a reference (refused while replaying or recording); :attr:`message` says what."""
        if self.mode == 'replay' or self.recording is not None:
            return False, (f'cannot change the reference in mode {self.mode}; switch to '
                           'backdrive first')
        try:
            mean = phase.MeanTrajectory.load(path)
            engine = phase.ReplayEngine(mean, self.settings)
        except (phase.MeanTrajectoryError, ValueError) as exc:
            return False, str(exc)
        self.install(mean, engine)
        self.message = (f'reference loaded from {mean.source}: T0 = {mean.period_s:.3f} s, '
                        f'{mean.samples} samples, {"PAM + POGO" if mean.has_pogo else "PAM"}')
        return True, self.message


# -- construction from the replay node's parameters (config/replay.yaml) ------------------------
def replay_settings(p: dict) -> phase.ReplaySettings:
    """The replay timer's settings from the node's parameter values (names as in replay.yaml)."""
    return phase.ReplaySettings(
        step_period_s=float(p['sample_period_s']), gain=float(p['feedback_gain']),
        min_speed_ratio=float(p['min_speed_ratio']), max_speed_ratio=float(p['max_speed_ratio']),
        weights=tuple(float(w) for w in p['weights']),
        footswitch_gain=float(p['footswitch_gain']),
        footswitch_lead_lag=float(p['footswitch_lead_lag']),
        footswitch_period_window=tuple(float(w) for w in p['footswitch_period_window']),
        anchor_gain=float(p['anchor_gain']), heel_debounce_s=float(p['heel_debounce_s']),
        anchor_lead=float(p['anchor_lead']), anchor_trail=float(p['anchor_trail']),
        shaping_ramp_s=float(p['shaping_ramp_s']))


def teach_config(p: dict) -> phase.TeachConfig:
    """The teach's acceptance rules from the node's parameter values (ValueError if they
    contradict each other)."""
    return phase.TeachConfig(
        samples=int(p['reference_samples']), min_cycles=int(p['teach_min_cycles']),
        min_period_s=float(p['teach_min_period_s']), max_period_s=float(p['teach_max_period_s']),
        max_period_cv=float(p['teach_max_period_cv']),
        period_outlier=float(p['teach_period_outlier']),
        max_shape_error=float(p['teach_max_shape_error']),
        max_outlier_fraction=float(p['teach_max_outlier_fraction']),
        min_lateral_amplitude_m=float(p['teach_min_lateral_amplitude_m']))


#: The safety node's parameters the shaping limits are made of (:meth:`ShapingLimits.with_safety`).
SAFETY_SHAPING_PARAMETERS = ('pelvis_velocity_limit', 'pogo_velocity_limit',
                             'rotation_limit_rad', 'obliquity_limit_rad')


def safety_with(safety: SafetyConfig, values: dict) -> SafetyConfig:
    """``safety`` with the values of :data:`SAFETY_SHAPING_PARAMETERS` in ``values`` (the
    safety node's parameters as they are now; other names are ignored). ConfigError, naming
    the parameter, if one is malformed."""
    merged = {**dataclasses.asdict(safety),
              **{name: values[name] for name in SAFETY_SHAPING_PARAMETERS if name in values}}
    return SafetyConfig.from_mapping(merged)


def shaping_limits(p: dict, safety: SafetyConfig | None = None) -> ShapingLimits:
    """The shaping limits from the node's parameter values and the safety node's
    configuration (default: read from ``p['safety_file']``; ConfigError if unusable)."""
    if safety is None:
        safety = config_from_file(str(p['safety_file']))
    return ShapingLimits(max_amplitude_scale=float(p['max_amplitude_scale']),
                         max_offset_m=float(p['max_offset_m']),
                         max_offset_rad=float(p['max_offset_rad']),
                         check_workspace=bool(p['check_workspace']),
                         max_gain_scale=float(p['max_gain_scale']),
                         reference_velocity_fraction=float(p['reference_velocity_fraction'])
                         ).with_safety(safety)


def assist_settings(p: dict) -> assist.AssistSettings:
    """The assist-as-needed constants from the node's parameter values (ConfigError if they
    contradict each other)."""
    return assist.AssistSettings(
        forgetting=float(p['assist_forgetting']), error_gain=float(p['assist_error_gain']),
        error_tolerance=float(p['assist_error_tolerance']),
        initial_level=float(p['assist_initial_level']), min_level=float(p['assist_min_level']),
        max_level=float(p['assist_max_level']),
        axes=tuple(bool(v) for v in p['assist_axes']))


def manager_from_params(geometry: Geometry, p: dict, safety: SafetyConfig | None = None,
                        **kw) -> ReplayManager:
    """The replay node's manager as its parameters (``p``, names as in replay.yaml) make it,
    with the safety node's limits (``safety``, default: read from ``p['safety_file']``); a
    ``reference_file`` is loaded (MeanTrajectoryError if it is unusable)."""
    manager = ReplayManager(
        geometry, replay_settings(p), teach_config(p),
        teach_max_samples=int(float(p['teach_max_duration_s']) / float(p['sample_period_s'])),
        limits=shaping_limits(p, safety), schedules=assist.load_schedules(p['gain_schedules_file']),
        assist_settings=assist_settings(p), **kw)
    if p.get('reference_file'):
        manager.install(phase.MeanTrajectory.load(str(p['reference_file'])))
    return manager
