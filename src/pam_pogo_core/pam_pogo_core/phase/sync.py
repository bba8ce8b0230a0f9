"""Synchronization: the phase estimate, eq. (2), the replay timer, eqs. (3)-(6), and the
footswitch baseline of section II.D (Aoyagi et al. 2007, sections II.D-E).

* :class:`PhaseEstimator` is eq. (2): the state normalized by the reference's midrange and
  amplitude, a weighted norm against every reference sample, arg-min = T_est.
* :class:`ReplayTimer` is eqs. (3)-(6): a variable-speed integrator wrapping at 1 whose input is
  u = f0 + K e, saturated so it never runs backwards nor too fast; sync off gives u = f0.
* :class:`FootswitchSync` is the legacy algorithm of section II.D (step period between right-heel
  rising edges plus a small lead/lag constant), kept as a selectable baseline.
* :class:`HeelAnchor` is an extension (not in the paper): the walker's phase from their own
  right heel strikes, for walkers whose body the robot moves (eq. (2) then reads the robot).

The per-sample methods (``estimate``, ``step``, ``update``) run in the replay node's 500 Hz
loop: they allocate nothing per call beyond numpy scalars.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Sequence

import numpy as np

from pam_pogo_core.geometry import N_TASK
from pam_pogo_core.phase.mean_trajectory import N_STATE, MeanTrajectory


# ---------------------------------------------------------------------------------------------
# Phase estimate, eq. (2)
# ---------------------------------------------------------------------------------------------
class PhaseEstimator:
    """Gait-phase estimate by state comparison, eq. (2).

    The measured 18-D state x(t) and every reference sample x_d(T) are normalized by the
    reference's midrange m and amplitude a (section II.E, unit-free); with the diagonal weight
    W, ``T_est = argmin_T || W (x(t) - x_d(T)) / a ||``. The squared norm is expanded as
    ``|r_T|^2 - 2 r_T . s + |s|^2`` with r_T and s the weighted normalized reference and state,
    so one (N x 18) matrix-vector product gives every distance; a parabola through the three
    distances around the arg-min refines T_est below one sample.
    """

    def __init__(self, mean: MeanTrajectory, weights: Sequence[float] | np.ndarray | None = None):
        w = np.ones(N_STATE) if weights is None else np.asarray(weights, dtype=float).copy()
        if w.shape != (N_STATE,) or not np.all(np.isfinite(w)) or np.any(w < 0):
            raise ValueError(f'weights must be {N_STATE} finite non-negative values')
        mask = mean.signal_mask()
        w[~mask] = 0.0
        if not np.any(w > 0):
            raise ValueError('no signal with a positive weight carries a reference')
        self.samples = mean.samples
        self.weights = w
        amp = mean.amplitude
        self._mid = mean.midrange
        self._gain = np.where(w > 0, w / np.where(amp > 0, amp, 1.0), 0.0)
        self._ref = np.ascontiguousarray((mean.state - self._mid) * self._gain)
        self._ref_sq = np.einsum('ij,ij->i', self._ref, self._ref)
        self._s = np.empty(N_STATE)
        self._d = np.empty(self.samples)

    def distances(self, position: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        """Squared weighted norm of eq. (2) against every reference sample (a view, reused)."""
        s = self._s
        s[:N_TASK] = position
        s[N_TASK:] = velocity
        np.subtract(s, self._mid, out=s)
        np.multiply(s, self._gain, out=s)
        np.dot(self._ref, s, out=self._d)
        np.multiply(self._d, -2.0, out=self._d)
        np.add(self._d, self._ref_sq, out=self._d)
        self._d += float(np.dot(s, s))
        return self._d

    def estimate(self, position: np.ndarray, velocity: np.ndarray) -> tuple[float, float]:
        """Return (T_est in [0, 1), minimum weighted normalized distance) for the state."""
        d = self.distances(position, velocity)
        k = int(np.argmin(d))
        n = self.samples
        d0, d1, d2 = d[k - 1], d[k], d[(k + 1) % n]
        den = d0 - 2.0 * d1 + d2
        off = 0.5 * (d0 - d2) / den if den > 0 else 0.0
        off = -0.5 if off < -0.5 else 0.5 if off > 0.5 else off
        dist = math.sqrt(max(float(d1) - 0.25 * (d0 - d2) * off, 0.0))
        return ((k + off) / n) % 1.0, dist


# ---------------------------------------------------------------------------------------------
# Replay timer, eqs. (3)-(6)
# ---------------------------------------------------------------------------------------------
def timing_error(t_est: float, t_rep: float) -> float:
    """e of eq. (3) with the wraparound of eqs. (4)-(6): in [-0.5, 0.5].

    Replay leading or lagging by more than half a cycle "skips" a cycle (section II.E).
    """
    e = t_est - t_rep                      # in (-1, 1)
    if e < -0.5:
        return e + 1.0                     # eq. (4)
    if e > 0.5:
        return e - 1.0                     # eq. (6)
    return e                               # eq. (5)


class ReplayTimer:
    """Variable-speed replay timer T_rep in [0, 1) (section II.E, Fig. 2).

    Args:
        nominal_speed: f0 = 1 / T0 [1/s].
        gain: K of eqs. (4)-(6) [1/s per unit phase]; the paper's 2.5.
        min_speed_ratio, max_speed_ratio: saturation of u as fractions of f0; the lower bound is
            at least 0 so the timer never runs backwards, the upper keeps it from racing.
    """

    def __init__(self, nominal_speed: float, *, gain: float = 2.5, min_speed_ratio: float = 0.0,
                 max_speed_ratio: float = 2.0) -> None:
        check = timer_problem(nominal_speed, gain, min_speed_ratio, max_speed_ratio)
        if check:
            raise ValueError(check)
        self.nominal_speed = float(nominal_speed)
        self.gain = float(gain)
        self.u_min = float(min_speed_ratio) * self.nominal_speed
        self.u_max = float(max_speed_ratio) * self.nominal_speed
        self.t_rep = 0.0

    def reset(self, t_rep: float = 0.0) -> None:
        self.t_rep = float(t_rep) % 1.0

    def speed(self, error: float, sync: bool = True) -> float:
        """u = f0 + K e saturated to [u_min, u_max] (sync), or f0 (sync off, condition D)."""
        if not sync:
            return self.nominal_speed
        u = self.nominal_speed + self.gain * error
        return self.u_min if u < self.u_min else self.u_max if u > self.u_max else u

    def advance(self, speed: float, dt: float) -> float:
        """Integrate T_rep by speed * dt, wrapping at 1 (the sandglass flip); return T_rep."""
        t = self.t_rep + speed * dt
        if t >= 1.0:
            t -= math.floor(t)
        self.t_rep = t
        return t

    def step(self, t_est: float, dt: float, sync: bool = True) -> tuple[float, float]:
        """One control step: return (e, u) at the current T_rep, then advance T_rep by dt."""
        e = timing_error(t_est, self.t_rep)
        u = self.speed(e, sync)
        self.advance(u, dt)
        return e, u


def timer_problem(nominal_speed: float, gain: float, min_speed_ratio: float,
                  max_speed_ratio: float) -> str | None:
    """Why these replay-timer settings are unusable, or None."""
    vals = (nominal_speed, gain, min_speed_ratio, max_speed_ratio)
    if not all(math.isfinite(float(v)) for v in vals):
        return 'replay timer settings must be finite'
    if nominal_speed <= 0:
        return 'nominal speed must be positive'
    if gain < 0:
        return 'feedback gain K must be non-negative'
    if not 0.0 <= min_speed_ratio < 1.0 < max_speed_ratio:
        return 'need 0 <= min_speed_ratio < 1 < max_speed_ratio (never backwards, f0 reachable)'
    return None


# ---------------------------------------------------------------------------------------------
# Footswitch baseline, section II.D
# ---------------------------------------------------------------------------------------------
class FootswitchSync:
    """The legacy footswitch synchronization of section II.D (Aoyagi et al. 2005), a baseline.

    At each right-heel rising edge the stride period P since the previous edge gives the walker's
    speed 1/P; the replay speed moves toward it by ``gain`` (1: set to it), and a small constant
    ``lead_lag`` is added when the heel strike came before the replay timer reached the
    reference's heel-strike point (walker leading) or subtracted when after (lagging). Between
    edges the speed is constant: the discrete, once-a-stride operation the paper replaced.
    Periods outside ``period_window`` x T0 are ignored as implausible. Its phase estimate
    extrapolates from the last edge: T_fs = T_hs + (t - t_edge) / P.

    Args:
        nominal_speed: f0 [1/s].
        heel_strike_phase: T_hs, the reference's mean phase of the right heel strike [1].
        gain: fraction of the speed difference corrected per stride.
        lead_lag: the lead/lag constant as a fraction of f0.
        period_window: (low, high) plausible stride period as multiples of T0.
        min_speed_ratio, max_speed_ratio: saturation as for :class:`ReplayTimer`.
    """

    def __init__(self, nominal_speed: float, heel_strike_phase: float, *, gain: float = 1.0,
                 lead_lag: float = 0.05, period_window: tuple[float, float] = (0.5, 2.0),
                 min_speed_ratio: float = 0.0, max_speed_ratio: float = 2.0) -> None:
        if not math.isfinite(heel_strike_phase) or not 0 <= heel_strike_phase < 1:
            raise ValueError('the reference has no heel-strike phase (taught without footswitches?)')
        if not 0 < gain <= 1 or not 0 <= lead_lag < 1:
            raise ValueError('need 0 < gain <= 1 and 0 <= lead_lag < 1')
        if not 0 < period_window[0] < 1 < period_window[1]:
            raise ValueError('need 0 < period_window[0] < 1 < period_window[1]')
        self.nominal_speed = float(nominal_speed)
        self.heel_strike_phase = float(heel_strike_phase)
        self.gain = float(gain)
        self.lead_lag = float(lead_lag) * self.nominal_speed
        self.period_lo = period_window[0] / self.nominal_speed
        self.period_hi = period_window[1] / self.nominal_speed
        self.u_min = min_speed_ratio * self.nominal_speed
        self.u_max = max_speed_ratio * self.nominal_speed
        self.reset()

    def reset(self) -> None:
        self._closed = False
        self._last_edge = float('nan')
        self._period = float('nan')
        self._base = self.nominal_speed
        self.speed = self.nominal_speed
        self.edges = 0

    def update(self, t: float, right_closed: bool, t_rep: float) -> bool:
        """Feed one footswitch sample at time ``t``; return True on a rising edge."""
        rising = bool(right_closed) and not self._closed
        self._closed = bool(right_closed)
        if not rising:
            return False
        self.edges += 1
        if math.isfinite(self._last_edge):
            p = t - self._last_edge
            if self.period_lo <= p <= self.period_hi:
                self._period = p
                self._base += self.gain * (1.0 / p - self._base)
        self._last_edge = t
        lead = timing_error(self.heel_strike_phase, t_rep)
        u = self._base + (self.lead_lag if lead > 0 else -self.lead_lag if lead < 0 else 0.0)
        self.speed = self.u_min if u < self.u_min else self.u_max if u > self.u_max else u
        return True

    def phase(self, t: float) -> float:
        """Phase estimate from the last heel strike, NaN before the first stride period."""
        if not math.isfinite(self._period):
            return float('nan')
        return (self.heel_strike_phase + (t - self._last_edge) / self._period) % 1.0



# ---------------------------------------------------------------------------------------------
# The walker's own heel strikes (an extension)
# ---------------------------------------------------------------------------------------------
@dataclass
class HeelRecord:
    """What a :class:`HeelAnchor` has seen of the walker: the stride period and strikes so far
    and the switch's recent history (handed on whole when the settings change)."""

    period_s: float                  # stride period P [s]
    strikes: int = 0
    strike_t: float = math.nan       # last confirmed heel strike [s]
    closed: bool | None = None       # the switch at the last sample; unknown before the first
    opened_at: float = math.nan      # last falling edge [s]
    edge_t: float = math.nan         # pending rising edge [s]
    pending: bool = False            # that edge may still be a strike
    trusted: bool = False            # eq. (2) within the window at the last two strikes
    inside: bool = True              # eq. (2) within the window at the last strike (True
                                     # before the first: the first strike is judged alone)
    judged: int = 0                  # the strike judged last (0: none since a reset); a stride
                                     # begun before the estimator was chosen: at its first sample


class HeelAnchor:
    """The walker's phase from their own right heel strikes, for the replay timer of eqs. 3-6.

    Eq. (2) compares the body's state with the reference. When the robot moves the body (a weak
    walker under a replay), that state is the robot's own motion: eq. (2) then reads the robot,
    and a timer fed with it chases the robot's own shadow while the person drifts. What the
    person alone still decides is when they put their heel down. So the estimate is anchored at
    each confirmed right heel strike (the reference's heel-strike phase T_hs) and advances
    between strikes at the walker's own stride rate, ``T = T_hs + (t - t_strike) / P``, with P
    the stride period (each plausible period between consecutive strikes moves P by ``gain``;
    P starts at the reference's T0). Until the first strike it is eq. (2)'s estimate. Unlike the
    footswitch baseline of section II.D (a speed set once a stride plus a lead/lag constant),
    the timer runs eqs. 3-6 on it, continuously.

    A rising edge counts as a heel strike when the switch was open for at least ``debounce_s``
    before it and stays closed for ``debounce_s`` after it: a switch that chatters for a few tens
    of milliseconds in swing or stance (glitches) moves nothing. A missed strike leaves the
    estimate running on; the period across it (about 2P) is not taken.

    ``lead`` and ``trail`` keep eq. (2) where it still sees the walker. The heel-anchored phase
    is the walker's own at a strike; after it, it is dead reckoning, off by the walker's
    stride-to-stride variability by the stride's end. So eq. (2) is judged where the anchor is
    right, at each confirmed strike: if its lean on the heel there is within ``trail`` behind
    and ``lead`` ahead, and was at the strike before, the stride's estimate is eq. (2)'s own;
    if not, for that stride it is eq. (2)'s kept within the window about the heel-anchored
    phase (clipped to the edge beyond). While the person's own motion dominates their body,
    eq. (2) is ahead of the heel timing by its bias (the body's state pulled towards the
    replay's, which leads: +2 to +3.5 % of a cycle for SCI2-5 in (C)): a lead of 0.1 passes
    that. A walker whose body the robot moves has eq. (2) read the robot's motion, which comes
    after the robot's command (the belt's compliance, the body's inertia): eq. (2) falls behind,
    the timer fed with it slows and the replay with it, and eq. (2) falls further behind (a lost
    lock: its error SD 20-27 % of a cycle for the weakest). Such a drift is one-sided, so
    ``trail`` 0 (the default) never lets such a stride's estimate behind the heel. It lasts as
    long as the robot moves the body, and eq. (2)'s lean, wandering behind, crosses the window
    on its way (SCI1 in (C), seed 4: -1.8, +1.3, -8.8 % of a cycle at three strikes in a row;
    the stride trusted on the +1.3 % fell 10 % behind him before its end): one strike within
    the window after one beyond it is a crossing, not the lock regained, as one closure of the
    switch is not yet a strike. Hence two strikes in a row. Clipping at every sample instead
    (this option's first rule) takes the later of the two estimates whenever they disagree,
    and the anchor's own error after a strike then moves a held walker's estimate ahead, the
    unimpaired's most (their eq. (2) is right): ARCHITECTURE "The anchor window". New bounds
    (:meth:`continue_from`) judge from the next strike.
    ``lead`` = ``trail`` = 0: the heel-anchored phase alone.

    Args:
        heel_strike_phase: T_hs, the reference's mean phase of the right heel strike [1].
        period_s: the reference's T0 [s], the first stride period assumed.
        gain: fraction of a new stride period taken into P, (0, 1].
        debounce_s: shortest open time before and closed time after a heel strike [s].
        period_ratio: a period between strikes off P by more than this factor (either way) is
            not taken (a missed strike, a stumble).
        lead: how far ahead of the heel-anchored phase eq. (2)'s estimate may be [1 cycle],
            [0, 0.5).
        trail: how far behind it eq. (2)'s estimate may be [1 cycle], [0, 0.5).
    """

    def __init__(self, heel_strike_phase: float, period_s: float, *, gain: float = 1.0,
                 debounce_s: float = 0.08, period_ratio: float = 1.5,
                 lead: float = 0.0, trail: float = 0.0) -> None:
        if not math.isfinite(heel_strike_phase) or not 0 <= heel_strike_phase < 1:
            raise ValueError('the reference has no heel-strike phase (taught without footswitches?)')
        check = anchor_problem(gain, debounce_s, lead, trail)
        if check:
            raise ValueError(check)
        if not (math.isfinite(period_s) and period_s > 0 and period_ratio > 1):
            raise ValueError('need a positive reference period and a period ratio above 1')
        self.heel_strike_phase = float(heel_strike_phase)
        self.nominal_period_s = float(period_s)
        self.gain = float(gain)
        self.debounce_s = float(debounce_s)
        self.period_ratio = float(period_ratio)
        self.lead = float(lead)
        self.trail = float(trail)
        self.reset()

    @property
    def period_s(self) -> float:
        """The stride period P now [s]."""
        return self.record.period_s

    @property
    def strikes(self) -> int:
        """Heel strikes confirmed since the last :meth:`reset`."""
        return self.record.strikes

    def reset(self) -> None:
        """Forget the strikes and the switch's history (eq. (2) until the next strike)."""
        self.record = HeelRecord(self.nominal_period_s)

    def continue_from(self, other: 'HeelAnchor') -> None:
        """Take over another anchor's strikes and switch history (the same walker, new
        settings)."""
        self.record = replace(other.record)

    def update(self, t: float, right_closed: bool) -> bool:
        """Feed one right-footswitch sample at time ``t``; True when a heel strike is
        confirmed (``debounce_s`` after its rising edge)."""
        r = self.record
        closed = bool(right_closed)
        was = r.closed
        r.closed = closed
        if was is None or closed == was:
            if closed and r.pending and t - r.edge_t >= self.debounce_s:
                r.pending = False
                edge = r.edge_t
                if r.strikes:
                    p = edge - r.strike_t
                    if r.period_s / self.period_ratio <= p <= r.period_s * self.period_ratio:
                        r.period_s += self.gain * (p - r.period_s)
                r.strike_t = edge
                r.strikes += 1
                return True
            return False
        if closed:          # rising edge: a strike if the switch was open long enough
            r.pending = t - r.opened_at >= self.debounce_s   # False while NaN
            r.edge_t = t
        else:               # falling edge: a closure shorter than the debounce was no strike
            r.pending = False
            r.opened_at = t
        return False

    def phase(self, t: float, t_state: float) -> float:
        """The walker's phase at time ``t`` in [0, 1): heel-anchored (:attr:`lead` and
        :attr:`trail` 0), or eq. (2)'s ``t_state``, kept within the window about the heel when
        it was outside it at the last strike; ``t_state`` before the first strike."""
        r = self.record
        if not r.strikes:
            return t_state
        anchored = (self.heel_strike_phase + (t - r.strike_t) / r.period_s) % 1.0
        if self.lead <= 0.0 and self.trail <= 0.0:
            return anchored
        lean = timing_error(t_state, anchored)
        if r.judged != r.strikes:           # the first sample since a strike was confirmed
            r.judged = r.strikes
            inside = -self.trail <= lean <= self.lead
            r.trusted = inside and r.inside
            r.inside = inside
        if r.trusted:
            return t_state
        return (anchored + min(max(lean, -self.trail), self.lead)) % 1.0


#: Longest heel debounce [s]: a switch must close and open within a stride (over 0.5 Hz).
MAX_HEEL_DEBOUNCE_S = 1.0
#: The bound (open) of an anchor's lead and trail [cycle]: half a cycle is no bound at all.
MAX_ANCHOR_LEAN = 0.5


def anchor_problem(gain: float, debounce_s: float, lead: float = 0.0,
                   trail: float = 0.0) -> str | None:
    """Why these heel-anchor settings are unusable, or None (the replay node's parameter rules
    use the same bounds)."""
    if not (math.isfinite(gain) and 0.0 < gain <= 1.0):
        return f'anchor gain must be in (0, 1], got {gain}'
    if not (math.isfinite(debounce_s) and 0.0 <= debounce_s <= MAX_HEEL_DEBOUNCE_S):
        return f'heel debounce must be in [0, {MAX_HEEL_DEBOUNCE_S:g}] s, got {debounce_s}'
    for name, value in (('lead', lead), ('trail', trail)):
        if not (math.isfinite(value) and 0.0 <= value < MAX_ANCHOR_LEAN):
            return f'anchor {name} must be in [0, {MAX_ANCHOR_LEAN:g}) of a cycle, got {value}'
    return None
