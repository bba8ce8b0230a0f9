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

Everything here is ROS-free numpy. The per-sample methods (``estimate``, ``step``, ``update``,
``evaluate``, ``append``) run in the replay node's 500 Hz loop: they allocate nothing per call
beyond numpy scalars.
"""
from __future__ import annotations

import math
import os
import tempfile
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from pam_pogo_core.errors import ConfigError, TeachError
from pam_pogo_core.geometry import (N_TASK, POGO_AXES, TASK_AXIS_NAMES, TASK_AXIS_UNITS,
                                    Geometry, pam_lengths)

N_STATE = 2 * N_TASK
STATE_NAMES = TASK_AXIS_NAMES + tuple(f'{n}_velocity' for n in TASK_AXIS_NAMES)
FORMAT_VERSION = 1
LATERAL_AXIS = 1
ROTATION_AXIS = 3
OBLIQUITY_AXIS = 4
PAM_STATE = np.r_[0:5, 9:14]
POGO_STATE = np.r_[5:9, 14:18]
MIN_SAMPLES = 20
# Signals whose half-range is below these are constant for eq. (2): dividing by their amplitude
# would only amplify sensor noise, so they get zero weight (per unit: m, rad, m/s, rad/s).
_MIN_POSITION_AMPLITUDE = 1e-4
_MIN_VELOCITY_AMPLITUDE = 1e-3
_PERIOD_LIMITS_S = (0.2, 10.0)


class MeanTrajectoryError(ConfigError):
    """A mean-trajectory file or array that is not a usable reference."""


def wrap_phase(e: np.ndarray | float) -> np.ndarray | float:
    """Wrap a phase difference into [-0.5, 0.5) (the wraparound of eqs. (4)-(6)), vectorized."""
    return (np.asarray(e, dtype=float) + 0.5) % 1.0 - 0.5


def _circular_mean(phases: np.ndarray) -> float:
    ang = 2.0 * np.pi * np.asarray(phases, dtype=float)
    return float((np.arctan2(np.sin(ang).mean(), np.cos(ang).mean()) / (2.0 * np.pi)) % 1.0)


# ---------------------------------------------------------------------------------------------
# Mean trajectory
# ---------------------------------------------------------------------------------------------
@dataclass
class MeanTrajectory:
    """The mean gait cycle x_d(T), uniformly sampled in normalized time T = k / N, k < N.

    Attributes:
        position: (N, 9) mean task position, axes of ``TASK_AXIS_NAMES`` [m or rad].
        velocity: (N, 9) d/dt of the mean position at the nominal speed 1/T0 [m/s or rad/s].
        period_s: T0, the mean cycle period [s].
        cycles: number of gait cycles averaged (0 for a planned pattern).
        has_pogo: axes 5..8 were taught with POGO attached (else they are not a reference).
        source: "teach", the file it was loaded from, or "planner".
        heel_strike_phase: mean T of the right-heel rising edge (for the footswitch baseline),
            NaN when unknown (planned patterns, teaches without footswitches) [1].
        created: ISO-8601 UTC time it was computed.
    """

    position: np.ndarray
    velocity: np.ndarray
    period_s: float
    cycles: int = 0
    has_pogo: bool = False
    source: str = 'teach'
    heel_strike_phase: float = float('nan')
    created: str = field(default_factory=lambda: time.strftime('%Y-%m-%dT%H:%M:%SZ',
                                                               time.gmtime()))

    def __post_init__(self) -> None:
        self.position = np.array(self.position, dtype=float)
        self.velocity = np.array(self.velocity, dtype=float)
        n = self.position.shape[0] if self.position.ndim == 2 else 0
        if self.position.ndim != 2 or self.position.shape[1] != N_TASK:
            raise MeanTrajectoryError(f'position must be (N, {N_TASK}), got {self.position.shape}')
        if self.velocity.shape != self.position.shape:
            raise MeanTrajectoryError(f'velocity must have the shape of position {self.position.shape},'
                                      f' got {self.velocity.shape}')
        if n < MIN_SAMPLES:
            raise MeanTrajectoryError(f'need at least {MIN_SAMPLES} samples per cycle, got {n}')
        if not (np.all(np.isfinite(self.position)) and np.all(np.isfinite(self.velocity))):
            raise MeanTrajectoryError('position and velocity must be finite')
        self.period_s = float(self.period_s)
        lo, hi = _PERIOD_LIMITS_S
        if not (math.isfinite(self.period_s) and lo <= self.period_s <= hi):
            raise MeanTrajectoryError(f'period_s={self.period_s} outside [{lo}, {hi}] s')
        self.cycles = int(self.cycles)
        if self.cycles < 0:
            raise MeanTrajectoryError('cycles must be non-negative')
        self.has_pogo = bool(self.has_pogo)
        self.source = str(self.source)
        self.heel_strike_phase = float(self.heel_strike_phase)
        if math.isfinite(self.heel_strike_phase) and not 0.0 <= self.heel_strike_phase < 1.0:
            raise MeanTrajectoryError(f'heel_strike_phase={self.heel_strike_phase} not in [0, 1)')

    # -- derived quantities --
    @property
    def samples(self) -> int:
        return int(self.position.shape[0])

    @property
    def nominal_speed(self) -> float:
        """f0 = 1 / T0 [1/s]."""
        return 1.0 / self.period_s

    @property
    def state(self) -> np.ndarray:
        """(N, 18) positions followed by velocities: x_d(T) of eq. (2)."""
        return np.hstack([self.position, self.velocity])

    @property
    def midrange(self) -> np.ndarray:
        """(18,) (max + min) / 2 of each signal: the offset of the normalized state (II.E)."""
        s = self.state
        return 0.5 * (s.max(axis=0) + s.min(axis=0))

    @property
    def amplitude(self) -> np.ndarray:
        """(18,) (max - min) / 2 of each signal: the scale of the normalized state (II.E)."""
        s = self.state
        return 0.5 * (s.max(axis=0) - s.min(axis=0))

    def signal_mask(self) -> np.ndarray:
        """(18,) signals that carry a reference: not constant, and POGO only if taught."""
        amp = self.amplitude
        mask = np.concatenate([amp[:N_TASK] > _MIN_POSITION_AMPLITUDE,
                               amp[N_TASK:] > _MIN_VELOCITY_AMPLITUDE])
        if not self.has_pogo:
            mask[POGO_STATE] = False
        return mask

    # -- constructors --
    @classmethod
    def from_positions(cls, position: np.ndarray, period_s: float, *, source: str = 'planner',
                       has_pogo: bool = False, cycles: int = 0,
                       heel_strike_phase: float = float('nan')) -> 'MeanTrajectory':
        """Build a reference from one periodic cycle of positions (a planned pattern).

        The velocity is the periodic central difference of the positions at the nominal speed.

        Args:
            position: (N, 9) one cycle, uniformly sampled in T = k / N (the sample at T = 1 is
                not repeated).
            period_s: T0 [s].
        """
        p = np.asarray(position, dtype=float)
        if p.ndim != 2 or p.shape[1] != N_TASK or p.shape[0] < MIN_SAMPLES:
            raise MeanTrajectoryError(f'position must be (N >= {MIN_SAMPLES}, {N_TASK}), got {p.shape}')
        n = p.shape[0]
        vel = (np.roll(p, -1, axis=0) - np.roll(p, 1, axis=0)) * (0.5 * n / float(period_s))
        return cls(p, vel, period_s, cycles=cycles, has_pogo=has_pogo, source=source,
                   heel_strike_phase=heel_strike_phase)

    def resampled(self, samples: int) -> 'MeanTrajectory':
        """The same cycle at another number of samples (periodic linear interpolation)."""
        pos = _periodic_resample(self.position, samples)
        vel = _periodic_resample(self.velocity, samples)
        return MeanTrajectory(pos, vel, self.period_s, self.cycles, self.has_pogo, self.source,
                              self.heel_strike_phase, self.created)

    def with_pogo_from(self, other: 'MeanTrajectory') -> 'MeanTrajectory':
        """This trajectory's PAM axes with ``other``'s taught POGO axes (a PAM-only re-teach).

        Both start at their lateral minimum, so the normalized time of the two agrees; the POGO
        velocities are rescaled from ``other``'s period to this one.
        """
        if not other.has_pogo:
            raise MeanTrajectoryError('the other trajectory has no taught POGO axes')
        o = other.resampled(self.samples) if other.samples != self.samples else other
        pos = self.position.copy()
        vel = self.velocity.copy()
        pos[:, POGO_AXES] = o.position[:, POGO_AXES]
        vel[:, POGO_AXES] = o.velocity[:, POGO_AXES] * (other.period_s / self.period_s)
        return MeanTrajectory(pos, vel, self.period_s, self.cycles, True, self.source,
                              self.heel_strike_phase, self.created)

    # -- files --
    def save(self, path: Path | str, *, overwrite: bool = False) -> Path:
        """Write the trajectory to ``path`` as a NumPy ``.npz`` (no pickles).

        Stored: ``version``, ``position``, ``velocity``, ``period_s``, ``cycles``, ``has_pogo``,
        ``source``, ``heel_strike_phase``, ``created``, ``axis_names``, ``axis_units``. The file
        appears atomically (a crash leaves no half-written file).

        Raises:
            MeanTrajectoryError: the file exists (and not ``overwrite``) or cannot be written.
        """
        p = Path(path).expanduser()
        if p.suffix != '.npz':
            raise MeanTrajectoryError(f'{p}: a mean-trajectory file must end in .npz')
        if p.exists() and not overwrite:
            raise MeanTrajectoryError(f'{p} exists; refusing to overwrite it (choose another name)')
        if not p.parent.is_dir():
            raise MeanTrajectoryError(f'{p.parent} is not a directory')
        try:
            fd, tmp = tempfile.mkstemp(prefix='.' + p.name, suffix='.tmp', dir=p.parent)
        except OSError as exc:
            raise MeanTrajectoryError(f'cannot write in {p.parent}: {exc}') from exc
        try:
            with os.fdopen(fd, 'wb') as f:
                np.savez(f, version=np.int64(FORMAT_VERSION), position=self.position,
                         velocity=self.velocity, period_s=np.float64(self.period_s),
                         cycles=np.int64(self.cycles), has_pogo=np.bool_(self.has_pogo),
                         source=np.str_(self.source),
                         heel_strike_phase=np.float64(self.heel_strike_phase),
                         created=np.str_(self.created),
                         axis_names=np.array(TASK_AXIS_NAMES), axis_units=np.array(TASK_AXIS_UNITS))
                f.flush()
                os.fsync(f.fileno())
            if overwrite:
                os.replace(tmp, p)
            else:
                os.link(tmp, p)   # fails if someone created p meanwhile: never clobber
                os.unlink(tmp)
        except FileExistsError as exc:
            os.unlink(tmp)
            raise MeanTrajectoryError(f'{p} exists; refusing to overwrite it') from exc
        except OSError as exc:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise MeanTrajectoryError(f'cannot write {p}: {exc}') from exc
        return p

    @classmethod
    def load(cls, path: Path | str) -> 'MeanTrajectory':
        """Read and validate a file written by :meth:`save`.

        Raises:
            MeanTrajectoryError: missing file, not an .npz, missing or malformed fields, a newer
                format version, axes that are not ``TASK_AXIS_NAMES`` / ``TASK_AXIS_UNITS``.
        """
        p = Path(path).expanduser()
        if not p.is_file():
            raise MeanTrajectoryError(f'{p}: no such file')
        try:
            with np.load(p, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
            raise MeanTrajectoryError(f'{p}: not a mean-trajectory .npz file ({exc})') from exc
        required = ('version', 'position', 'velocity', 'period_s', 'axis_names', 'axis_units')
        missing = [k for k in required if k not in data]
        if missing:
            raise MeanTrajectoryError(f'{p}: missing fields {missing}')
        try:
            version = int(data['version'])
        except (TypeError, ValueError) as exc:
            raise MeanTrajectoryError(f'{p}: bad version field') from exc
        if version > FORMAT_VERSION or version < 1:
            raise MeanTrajectoryError(f'{p}: format version {version} not supported '
                                      f'(this software reads 1..{FORMAT_VERSION})')
        names = tuple(str(s) for s in np.atleast_1d(data['axis_names']))
        units = tuple(str(s) for s in np.atleast_1d(data['axis_units']))
        if names != TASK_AXIS_NAMES:
            raise MeanTrajectoryError(f'{p}: axes {names} are not the workcell axes {TASK_AXIS_NAMES}')
        if units != TASK_AXIS_UNITS:
            raise MeanTrajectoryError(f'{p}: axis units {units} are not {TASK_AXIS_UNITS}')
        try:
            traj = cls(data['position'], data['velocity'], float(data['period_s']),
                       cycles=int(data.get('cycles', 0)),
                       has_pogo=bool(data.get('has_pogo', False)),
                       source=str(p),
                       heel_strike_phase=float(data.get('heel_strike_phase', float('nan'))),
                       created=str(data.get('created', '')))
        except MeanTrajectoryError as exc:
            raise MeanTrajectoryError(f'{p}: {exc}') from exc
        except (TypeError, ValueError) as exc:
            raise MeanTrajectoryError(f'{p}: malformed field ({exc})') from exc
        return traj


def _periodic_resample(x: np.ndarray, samples: int) -> np.ndarray:
    n = x.shape[0]
    q = np.arange(samples) * (n / samples)
    i0 = np.floor(q).astype(int) % n
    w = (q - np.floor(q))[:, None]
    return x[i0] * (1.0 - w) + x[(i0 + 1) % n] * w


# ---------------------------------------------------------------------------------------------
# Teach
# ---------------------------------------------------------------------------------------------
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

    The dominant stride frequency f of y is found from its spectrum in the band of plausible
    periods. y is smoothed without phase shift (a symmetric Gaussian kernel, half gain at 10 f: the
    waveform's harmonics stay, sensor noise goes). Minima are taken deepest first, each at least
    0.6 stride from those already taken and in the lower third of the range; each is refined by
    a parabola through its three samples.

    Raises:
        TeachError: too few samples, non-increasing time, or no gait-like lateral motion.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(lateral, dtype=float)
    if t.shape != y.shape or t.ndim != 1:
        raise TeachError('time and lateral position must be 1-D arrays of the same length')
    if t.size < 50:
        raise TeachError(f'teach too short: only {t.size} samples recorded')
    dts = np.diff(t)
    if not np.all(dts > 0):
        raise TeachError('teach time stamps are not strictly increasing')
    if not np.all(np.isfinite(y)):
        raise TeachError('teach contains non-finite lateral positions')
    dt = float(np.median(dts))
    tu = np.arange(t[0], t[-1], dt)
    yu = np.interp(tu, t, y)
    lo_y, hi_y = np.percentile(yu, [2.5, 97.5])
    half_range = 0.5 * float(hi_y - lo_y)
    if half_range < min_amplitude_m:
        raise TeachError(f'no gait in the teach: lateral half-range {1000 * half_range:.1f} mm '
                         f'< {1000 * min_amplitude_m:.1f} mm')
    if tu[-1] - tu[0] < 2.0 * min_period_s:
        raise TeachError(f'teach too short: {tu[-1] - tu[0]:.1f} s recorded')
    detr = yu - np.polyval(np.polyfit(tu - tu[0], yu, 1), tu - tu[0])
    nfft = 1 << int(np.ceil(np.log2(8 * detr.size)))
    spec = np.abs(np.fft.rfft(detr * np.hanning(detr.size), nfft))
    freqs = np.fft.rfftfreq(nfft, dt)
    band = (freqs >= 1.0 / max_period_s) & (freqs <= 1.0 / min_period_s)
    if not np.any(band):
        raise TeachError('teach too short to resolve a gait period')
    f_dom = float(freqs[band][np.argmax(spec[band])])
    # Gaussian of SD sigma: gain exp(-(2 pi f sigma)^2 / 2), half amplitude at f = 0.1874 / sigma.
    sigma = 0.1874 / (10.0 * f_dom * dt)
    half = max(1, int(math.ceil(3.0 * sigma)))
    if yu.size <= 2 * half + 2:
        raise TeachError('teach too short to smooth')
    kern = np.exp(-0.5 * (np.arange(-half, half + 1) / sigma) ** 2)
    kern /= kern.sum()
    ys = np.convolve(np.pad(yu, half, mode='reflect'), kern, mode='valid')
    cand = np.flatnonzero((ys[1:-1] < ys[:-2]) & (ys[1:-1] <= ys[2:])) + 1
    cand = cand[ys[cand] < lo_y + (2.0 / 3.0) * (hi_y - lo_y)]
    spacing = 0.6 / (f_dom * dt)
    taken: list[int] = []
    for i in cand[np.argsort(ys[cand], kind='stable')]:
        if all(abs(i - j) >= spacing for j in taken):
            taken.append(int(i))
    idx = np.sort(np.asarray(taken, dtype=int))
    y0, y1, y2 = ys[idx - 1], ys[idx], ys[idx + 1]
    den = y0 - 2.0 * y1 + y2
    off = np.where(den > 0, 0.5 * (y0 - y2) / np.where(den > 0, den, 1.0), 0.0)
    return tu[idx] + np.clip(off, -0.5, 0.5) * dt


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
                    geometry: Geometry | None = None) -> str | None:
    """Why an amplitude scale / offset is refused, or None (checked before anything changes).

    Each value must be finite, the scale in [0, max_scale] (negative would invert the pattern),
    the offset within ``max_offset`` per axis. With ``geometry`` and ``mean``, the shaped reference of the
    axes to be replayed (PAM, and POGO if ``pogo``) must stay within the device: rotation and
    obliquity inside the hard stops, every PAM cylinder and POGO knee cylinder inside its stroke,
    hip angles inside their range.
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
    stops = ((ROTATION_AXIS, geometry.rotation_limit_rad), (OBLIQUITY_AXIS,
                                                           geometry.obliquity_limit_rad))
    for axis, lim in stops:
        peak = float(np.max(np.abs(pos[:, axis])))
        if peak > lim:
            return (f'shaped reference reaches {TASK_AXIS_NAMES[axis]} {np.degrees(peak):.1f} deg, '
                    f'beyond the +-{np.degrees(lim):.0f} deg hard stop')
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


# ---------------------------------------------------------------------------------------------
# One replay step: estimator + timer + footswitch baseline + output (the node's hot path)
# ---------------------------------------------------------------------------------------------
ESTIMATORS = ('state', 'footswitch')


@dataclass(frozen=True)
class ReplaySettings:
    """Tunables of the replay loop (ROS parameters of the replay node).

    Attributes:
        step_period_s: plant step [s]; the timer integrates one step ahead.
        gain: K of eqs. (4)-(6).
        min_speed_ratio, max_speed_ratio: saturation of u, fractions of f0.
        weights: W of eq. (2), 18 values (positions then velocities).
        footswitch_gain, footswitch_lead_lag, footswitch_period_window: see FootswitchSync.
    """

    step_period_s: float = 0.002
    gain: float = 2.5
    min_speed_ratio: float = 0.0
    max_speed_ratio: float = 2.0
    weights: tuple[float, ...] = (1.0,) * N_STATE
    footswitch_gain: float = 1.0
    footswitch_lead_lag: float = 0.05
    footswitch_period_window: tuple[float, float] = (0.5, 2.0)


class ReplayEngine:
    """The per-sample replay computation for one reference (sections II.D-E, Fig. 2).

    Call :meth:`footswitch_sample` for each footswitch sample and :meth:`step` for each state
    sample k; afterwards :attr:`t_est`, :attr:`t_rep`, :attr:`error`, :attr:`speed` describe step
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
        self.output = ReferenceOutput(mean)
        self.t_est = 0.0
        self.distance = 0.0
        self.t_rep = 0.0
        self.error = 0.0
        self.speed = 0.0
        self._align = True

    def footswitch_sample(self, t: float, right_closed: bool) -> bool:
        """Feed the right heel switch; True on a rising edge."""
        if self.footswitch is None:
            return False
        return self.footswitch.update(t, right_closed, self.timer.t_rep)

    def continue_from(self, other: 'ReplayEngine') -> None:
        """Carry the timer and last estimate over from the engine this one replaces (new settings)."""
        self.timer.reset(other.timer.t_rep)
        self._align = other._align
        self.t_est, self.distance = other.t_est, other.distance
        self.t_rep, self.error, self.speed = other.t_rep, other.error, other.speed

    def realign(self) -> None:
        """Start the next replay step in phase with the estimate (no initial jolt)."""
        self._align = True

    def catch_up(self, steps: int) -> None:
        """Advance the timer over ``steps`` missed samples at the last speed."""
        if steps > 0 and self.speed > 0:
            self.timer.advance(self.speed, steps * self.settings.step_period_s)

    def step(self, t: float, position: np.ndarray, velocity: np.ndarray, *, valid: bool = True,
             replaying: bool, sync: bool, estimator: str = 'state') -> None:
        """Process state sample k at time ``t`` and advance the replay timer to step k + 1."""
        if valid:
            self.t_est, self.distance = self.estimator.estimate(position, velocity)
        if not replaying:
            self._align = True
            self.t_rep = self.error = self.speed = 0.0
            return
        use_fs = estimator == 'footswitch' and self.footswitch is not None
        t_phase = self.t_est
        if use_fs:
            p = self.footswitch.phase(t)
            t_phase = p if math.isfinite(p) else self.t_est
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
