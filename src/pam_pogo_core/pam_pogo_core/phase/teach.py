"""Teach: record the backdriven walk and average it into the mean trajectory (section II.D).

* :class:`TeachBuffer` records the 18-D state (the nine task axes of ``geometry.TASK_AXIS_NAMES``
  and their velocities) while the device backdrives, plus the right-heel rising edges.
* :func:`compute_mean_trajectory` segments the recording into gait cycles at the minimum of the
  lateral position y (REP 103, y left: the paper's "leftmost" point; only consistency matters,
  section II.E) with the one detector of :mod:`pam_pogo_core.gait_cycles`, normalizes each
  cycle's time to T in [0, 1), and averages the cycles into the mean reference
  :class:`~pam_pogo_core.phase.mean_trajectory.MeanTrajectory` with period T0 (section II.D). Too
  short or irregular teaches raise :class:`~pam_pogo_core.errors.TeachError` with the reason.

:meth:`TeachBuffer.append` runs in the replay node's 500 Hz loop: it allocates nothing per call.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pam_pogo_core.errors import TeachError
from pam_pogo_core.gait_cycles import GaitCycleError, find_gait_cycles
from pam_pogo_core.geometry import LATERAL_AXIS, N_TASK
from pam_pogo_core.phase.mean_trajectory import (_MIN_POSITION_AMPLITUDE, MIN_SAMPLES, N_STATE,
                                                 MeanTrajectory)


def _circular_mean(phases: np.ndarray) -> float:
    ang = 2.0 * np.pi * np.asarray(phases, dtype=float)
    return float((np.arctan2(np.sin(ang).mean(), np.cos(ang).mean()) / (2.0 * np.pi)) % 1.0)



class TeachBuffer:
    """Growable recording of (t, position, velocity) and right-heel rising-edge times.

    Storage doubles as needed (amortized O(1) append, no per-sample allocation) up to
    ``max_samples``; beyond that samples are dropped and :attr:`overflowed` is set.
    """

    def __init__(self, max_samples: int = 300_000, initial_samples: int = 16_384) -> None:
        if max_samples < MIN_SAMPLES:
            raise ValueError(f'max_samples must be at least {MIN_SAMPLES}')
        self.max_samples = int(max_samples)
        self._data = np.empty((min(initial_samples, self.max_samples), 1 + N_STATE))
        self._n = 0
        self._edges: list[float] = []
        self.overflowed = False

    def clear(self) -> None:
        self._n = 0
        self._edges.clear()
        self.overflowed = False

    def __len__(self) -> int:
        return self._n

    def append(self, t: float, position: np.ndarray, velocity: np.ndarray) -> bool:
        """Record one sample; return False (and set :attr:`overflowed`) when full."""
        if self._n == self._data.shape[0]:
            if self._n >= self.max_samples:
                self.overflowed = True
                return False
            grown = np.empty((min(2 * self._n, self.max_samples), self._data.shape[1]))
            grown[:self._n] = self._data[:self._n]
            self._data = grown
        row = self._data[self._n]
        row[0] = t
        row[1:1 + N_TASK] = position
        row[1 + N_TASK:] = velocity
        self._n += 1
        return True

    def add_heel_strike(self, t: float) -> None:
        """Record a right-heel rising edge at time ``t`` [s]."""
        if not self.overflowed:
            self._edges.append(float(t))

    @property
    def duration_s(self) -> float:
        return float(self._data[self._n - 1, 0] - self._data[0, 0]) if self._n > 1 else 0.0

    @property
    def t(self) -> np.ndarray:
        return self._data[:self._n, 0]

    @property
    def position(self) -> np.ndarray:
        return self._data[:self._n, 1:1 + N_TASK]

    @property
    def velocity(self) -> np.ndarray:
        return self._data[:self._n, 1 + N_TASK:]

    @property
    def heel_strikes(self) -> np.ndarray:
        return np.asarray(self._edges, dtype=float)


@dataclass(frozen=True)
class TeachConfig:
    """Limits of a usable teach (section II.D: identify cycles, normalize, average).

    Attributes:
        samples: N, samples of the mean cycle.
        min_cycles: fewest complete, regular cycles to average.
        min_period_s, max_period_s: plausible gait-cycle period.
        max_period_cv: largest coefficient of variation of the kept cycles' periods.
        period_outlier: a cycle whose period differs from the median by more than this fraction
            is dropped (a stumble).
        max_shape_error: a cycle whose RMS deviation from the mean shape (each position signal
            relative to its half-range, cycle mean removed) exceeds this is dropped.
        max_outlier_fraction: more dropped cycles than this fraction: the teach is irregular.
        min_lateral_amplitude_m: smallest half-range of y that is a gait.
    """

    samples: int = 1000
    min_cycles: int = 5
    min_period_s: float = 0.5
    max_period_s: float = 3.0
    max_period_cv: float = 0.15
    period_outlier: float = 0.3
    max_shape_error: float = 0.5
    max_outlier_fraction: float = 0.34
    min_lateral_amplitude_m: float = 0.003

    def __post_init__(self) -> None:
        if self.samples < MIN_SAMPLES:
            raise ValueError(f'samples must be at least {MIN_SAMPLES}')
        if self.min_cycles < 2:
            raise ValueError('min_cycles must be at least 2')
        if not 0 < self.min_period_s < self.max_period_s:
            raise ValueError('need 0 < min_period_s < max_period_s')
        for name in ('max_period_cv', 'period_outlier', 'max_shape_error',
                     'max_outlier_fraction', 'min_lateral_amplitude_m'):
            if not getattr(self, name) > 0:
                raise ValueError(f'{name} must be positive')


@dataclass(frozen=True)
class TeachReport:
    """What a teach gave: counts, the period statistics and the cycles dropped (and why)."""

    cycles_found: int
    cycles_used: int
    period_mean_s: float
    period_sd_s: float
    shape_error: float
    dropped: tuple[tuple[int, str], ...]

    def summary(self) -> str:
        return (f'{self.cycles_used} of {self.cycles_found} cycles averaged, '
                f'T0 = {self.period_mean_s:.3f} s (SD {self.period_sd_s * 1000:.0f} ms), '
                f'shape error {100 * self.shape_error:.0f}%')



def find_lateral_minima(t: np.ndarray, lateral: np.ndarray, *, min_period_s: float = 0.5,
                        max_period_s: float = 3.0,
                        min_amplitude_m: float = 0.003) -> np.ndarray:
    """Times of the lateral minima (cycle starts, section II.E), sub-sample refined.

    The teach's use of the one gait-cycle detector,
    :func:`pam_pogo_core.gait_cycles.find_gait_cycles` (the algorithm and why it is that one are
    in its module): the teach's band of plausible periods, and at least ``min_amplitude_m`` of
    lateral half-range for a gait.

    Raises:
        TeachError: too few samples, non-increasing time, or no gait-like lateral motion (the
            detector's reason).
    """
    try:
        cycles = find_gait_cycles(t, lateral, min_period_s=min_period_s,
                                  max_period_s=max_period_s, min_amplitude_m=min_amplitude_m,
                                  name='teach')
    except GaitCycleError as exc:
        raise TeachError(str(exc)) from exc
    return cycles.start_times


def _resample_cycles(t: np.ndarray, data: np.ndarray, starts: np.ndarray,
                     periods: np.ndarray, samples: int) -> tuple[np.ndarray, np.ndarray]:
    """Each cycle at T = k / samples, and each cycle's end sample (T = 1), by linear interpolation.

    Returns (C, samples, D) and (C, D).
    """
    frac = np.arange(samples + 1) / samples
    tq = starts[:, None] + periods[:, None] * frac[None, :]
    flat = tq.ravel()
    hi = np.clip(np.searchsorted(t, flat), 1, t.size - 1)
    lo = hi - 1
    w = ((flat - t[lo]) / (t[hi] - t[lo]))[:, None]
    out = (data[lo] * (1.0 - w) + data[hi] * w).reshape(starts.size, samples + 1, data.shape[1])
    return out[:, :samples], out[:, samples]


def compute_mean_trajectory(t: np.ndarray, position: np.ndarray, velocity: np.ndarray, *,
                            heel_strikes: np.ndarray | None = None, has_pogo: bool = False,
                            config: TeachConfig = TeachConfig(),
                            source: str = 'teach') -> tuple[MeanTrajectory, TeachReport]:
    """Mean gait cycle of a teach (section II.D): segment, normalize time, average.

    Cycles run from one lateral minimum to the next (:func:`find_lateral_minima`). Cycles with an
    outlying period (a stumble) or shape are dropped; the rest are resampled at T = k / N and
    averaged. Velocities are averaged as d/dT (each cycle's velocity times its own period) and
    returned at the nominal speed 1/T0, so cycles of different length weigh equally. The mean
    per-cycle drift (the walker wandering on the treadmill, mostly in x) is removed linearly so
    that x_d(1) = x_d(0) and the replayed reference has no jump at the wrap.

    Args:
        t: (M,) sample times [s], strictly increasing.
        position, velocity: (M, 9) task state.
        heel_strikes: right-heel rising-edge times [s], for the footswitch baseline.
        has_pogo: the POGO axes were attached and are part of the teach.

    Returns:
        The mean trajectory and a report.

    Raises:
        TeachError: too short, no gait, or too irregular, with the reason.
    """
    t = np.asarray(t, dtype=float)
    pos = np.asarray(position, dtype=float)
    vel = np.asarray(velocity, dtype=float)
    if pos.shape != (t.size, N_TASK) or vel.shape != pos.shape:
        raise TeachError(f'teach arrays must be (M, {N_TASK}) with M = {t.size}')
    if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(vel))):
        raise TeachError('teach contains non-finite samples')
    minima = find_lateral_minima(t, pos[:, LATERAL_AXIS], min_period_s=config.min_period_s,
                                 max_period_s=config.max_period_s,
                                 min_amplitude_m=config.min_lateral_amplitude_m)
    found = max(minima.size - 1, 0)
    if found < config.min_cycles:
        raise TeachError(f'teach too short: {found} complete gait cycles found, need '
                         f'{config.min_cycles} (teach for at least '
                         f'{(config.min_cycles + 1.5) * (np.median(np.diff(minima)) if minima.size > 1 else 1.0):.0f} s)')
    starts = minima[:-1]
    periods = np.diff(minima)
    dropped: list[tuple[int, str]] = []
    median = float(np.median(periods))
    period_ok = np.abs(periods / median - 1.0) <= config.period_outlier
    period_ok &= (periods >= config.min_period_s) & (periods <= config.max_period_s)
    for i in np.flatnonzero(~period_ok):
        dropped.append((int(i), f'period {periods[i]:.2f} s vs median {median:.2f} s'))
    data = np.hstack([pos, vel])
    cyc, ends = _resample_cycles(t, data, starts, periods, config.samples)
    # Shape: position signals of the taught axes, each cycle's own mean removed (the treadmill
    # drift in x is not irregularity), relative to the signal's half-range.
    taught = np.arange(N_TASK) if has_pogo else np.arange(5)
    keep = period_ok.copy()
    shapes = cyc[:, :, taught]
    ref_shape = np.median(shapes[keep] - shapes[keep].mean(axis=1, keepdims=True), axis=0) \
        if np.any(keep) else np.zeros(shapes.shape[1:])
    half = 0.5 * (ref_shape.max(axis=0) - ref_shape.min(axis=0))
    valid_axes = half > _MIN_POSITION_AMPLITUDE
    dev = (shapes - shapes.mean(axis=1, keepdims=True) - ref_shape)[:, :, valid_axes]
    shape_err = np.sqrt(np.mean((dev / half[valid_axes]) ** 2, axis=(1, 2))) \
        if np.any(valid_axes) else np.zeros(starts.size)
    for i in np.flatnonzero(keep & (shape_err > config.max_shape_error)):
        dropped.append((int(i), f'shape error {100 * shape_err[i]:.0f}%'))
    keep &= shape_err <= config.max_shape_error
    n_keep = int(keep.sum())
    if found - n_keep > config.max_outlier_fraction * found:
        raise TeachError(f'teach too irregular: {found - n_keep} of {found} cycles are outliers '
                         f'({"; ".join(r for _, r in dropped[:3])})')
    if n_keep < config.min_cycles:
        raise TeachError(f'teach too short: only {n_keep} regular gait cycles, need '
                         f'{config.min_cycles}')
    kp = periods[keep]
    cv = float(kp.std() / kp.mean())
    if cv > config.max_period_cv:
        raise TeachError(f'teach too irregular: cycle period varies by {100 * cv:.0f}% (CV), '
                         f'limit {100 * config.max_period_cv:.0f}%')
    t0 = float(kp.mean())
    k_cyc = cyc[keep]
    mean_pos = k_cyc[:, :, :N_TASK].mean(axis=0)
    # d/dT of each cycle is its velocity times its own period; average, then back to d/dt at f0.
    mean_vel = (k_cyc[:, :, N_TASK:] * kp[:, None, None]).mean(axis=0) / t0
    drift = (ends[keep, :N_TASK] - k_cyc[:, 0, :N_TASK]).mean(axis=0)
    frac = (np.arange(config.samples) / config.samples)[:, None]
    mean_pos -= drift * (frac - 0.5)
    mean_vel -= drift / t0
    hs = float('nan')
    if heel_strikes is not None and len(heel_strikes):
        e = np.asarray(heel_strikes, dtype=float)
        ci = np.searchsorted(starts, e, side='right') - 1
        inside = (ci >= 0) & (ci < starts.size)
        inside[inside] &= keep[ci[inside]] & (e[inside] < starts[ci[inside]] + periods[ci[inside]])
        if np.any(inside):
            hs = _circular_mean((e[inside] - starts[ci[inside]]) / periods[ci[inside]])
    report = TeachReport(cycles_found=found, cycles_used=n_keep, period_mean_s=t0,
                         period_sd_s=float(kp.std()),
                         shape_error=float(np.median(shape_err[keep])),
                         dropped=tuple(dropped))
    traj = MeanTrajectory(mean_pos, mean_vel, t0, cycles=n_keep, has_pogo=has_pogo,
                          source=source, heel_strike_phase=hs)
    return traj, report

