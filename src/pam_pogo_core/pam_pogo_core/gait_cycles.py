"""Gait cycles of a lateral pelvic record: the one detector of teach, replay and analysis.

The paper's one definition of a gait cycle (Aoyagi et al. 2007, section II.E): a cycle starts at
the lateral minimum of the pelvis: the minimum of y here (REP 103, y left; docs/ARCHITECTURE.md
"Lateral sign"; only consistency matters).
The teach cuts its recording into cycles here before averaging them (section II.D), and the
analysis cuts each condition here for the per-cycle amplitudes, periods and phase lags (Figs.
3-7), so a "cycle" is the same thing in the reference and in its measures.

:func:`find_gait_cycles`, in four steps:

1. **Period.** y is resampled onto a uniform grid (the median sample interval), its linear trend
   removed (a walker wandering sideways on the belt), Hann-windowed and zero-padded to at least
   8x its length; the strongest spectral line within the band of plausible periods, refined by a
   parabola through the three bins around it, is the stride frequency f.
2. **Smoother.** A zero-phase Butterworth low-pass: 4th order run forwards and backwards, gain
   1 / (1 + (f' / f_c)^8) at frequency f', half at f_c = ``smoothing_ratio`` x f. The record is
   extended by odd reflection over three cutoff periods at each end (no false extremum there).
3. **Minima.** Local minima of the smoothed y, taken deepest first, each at least 0.6 stride from
   those already taken (``scipy.signal.find_peaks``: the greedy deepest-first selection in C, no
   per-sample Python loop), and kept if their prominence is at least ``prominence`` x the 5-95 %
   range of the smoothed y. The prominence is measured on the record extended by odd
   reflection over one stride at each end: a minimum 0.2 s from an end would otherwise count
   only the rise the record holds and be dropped (measured: the first cycle of a SCI2 teach,
   the last of two UNI1 conditions).
4. **Refinement.** Each minimum's time is refined below one sample by a parabola through the
   smoothed y at its three samples.

Why these, over the two detectors this module replaced (teach: Gaussian smoothing with half gain
at 10 f, minima in the lower two thirds of the range; analysis: Butterworth at 4 f, prominence,
no refinement):

* The Butterworth's passband is flat (at the stride frequency its gain is 1 - 1.5e-5 for a cutoff
  at 4 f, and the 2nd and 3rd harmonics keep 99.6 % and 91 %), then it falls steeply. The
  analysis measures amplitudes on the smoothed y; a Gaussian cutting the noise at the same 4 f
  takes 4 % off the fundamental and 16 % off the 2nd harmonic, and one at 10 f lets 2.5 times
  the noise bandwidth through. Zero-phase either way: a minimum's timing is not delayed.
* Prominence is local: a minimum counts if it stands out from its own surroundings, whatever
  the level. A threshold on the level (the lower two thirds of the record's range) misses the
  minima on the high side of a lateral drift larger than the gait amplitude (a weak walker
  wandering on the belt) and keeps noise dips that happen to lie low; prominence rejects those
  dips and keeps the drifted minima.
* The parabolic refinement of the period and of the minima costs nothing and matters at the
  lower sample rates of decimated bags (10 ms at 100 Hz is 1 % of a cycle).
* The detrend before the spectrum keeps a drift's low-frequency power out of the period band.

Measured (``find_gait_cycles`` against the teach's old detector on the synthetic walker of
test/test_phase.py, 30 s at 0.9 Hz, six seeds, cycle-start error against the true phase-0
times): 0.3 mm noise 1.0 ms RMS (old teach 2.8 ms), 2 mm noise 4.8 ms (16.2 ms), 4 mm noise and
10 % cadence variability 9.5 ms (22.2 ms), a 40 mm lateral drift 13.3 ms with no cycle missed
(the old teach missed 8 of 150), 100 Hz samples 5.1 ms (16.6 ms); the analysis's old
detector: 1.2, 5.0, 9.5, 13.3 (1 missed), 5.7 ms. The same detector with the
cutoff at 10 f instead of 4 f is as bad as the old teach on noise (2.5, 15.9, 25.0 ms): the
cutoff, not the kernel, was its weakness, so both callers use 4 f.

What may differ between callers are parameters: the period band, the smoothing cutoff
(``smoothing_ratio``, the analysis's ``lateral_cutoff_ratio``), the smallest lateral amplitude
that is a gait (teach: 3 mm; the analysis reports whatever amplitude there is), and the word
naming the record in messages. Errors are :class:`GaitCycleError`; the teach
re-raises them as :class:`~pam_pogo_core.errors.TeachError`, the analysis as
:class:`~pam_pogo_core.errors.AnalysisError`, with the same message.

Also here: :func:`wrap_phase`, the one wraparound of a phase difference (eqs. (4)-(6)), and the
signal pieces the detector is built from (:func:`uniform`, :func:`lowpass`,
:func:`dominant_period`), which the analysis uses too.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal

from pam_pogo_core.errors import PamPogoError

MIN_SAMPLES = 50
MIN_SPACING = 0.6          # fraction of the stride period between two cycle starts
_PAD_CUTOFF_PERIODS = 3.0  # odd extension of the smoothed record, in cutoff periods
_ZERO_PAD = 8              # spectrum of at least 8x the record length (finer bins)


class GaitCycleError(PamPogoError):
    """A lateral record in which no gait cycles can be found (too short, not a gait)."""


def wrap_phase(e: np.ndarray | float) -> np.ndarray | float:
    """Wrap a phase difference into [-0.5, 0.5) (the wraparound of eqs. (4)-(6)), vectorized."""
    return (np.asarray(e, dtype=float) + 0.5) % 1.0 - 0.5


def uniform(t: np.ndarray, x: np.ndarray, dt: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Resample samples (t, x) onto a uniform grid (step: the median sample interval).

    Args:
        t: increasing sample times [s], shape (n,).
        x: samples, shape (n,) or (n, k).

    Returns:
        (tu, xu) on the uniform grid spanning [t[0], t[-1]].

    Raises:
        GaitCycleError: the step is not positive.
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    if t.size < 2:
        return t.copy(), x.copy()
    step = float(np.median(np.diff(t))) if dt is None else float(dt)
    if not step > 0:
        raise GaitCycleError('sample times are not increasing')
    n = int(math.floor((t[-1] - t[0]) / step + 1e-9)) + 1
    tu = t[0] + step * np.arange(n)
    if x.ndim == 1:
        return tu, np.interp(tu, t, x)
    return tu, np.column_stack([np.interp(tu, t, x[:, j]) for j in range(x.shape[1])])


def lowpass(x: np.ndarray, fs_hz: float, cutoff_hz: float, order: int = 4,
            padlen: int | None = None) -> np.ndarray:
    """Zero-phase Butterworth low-pass along axis 0 (no delay, so extrema keep their timing).

    Run forwards and backwards: the gain is 1 / (1 + (f / cutoff)^(2 order)), half at the
    cutoff. ``padlen``: samples of odd extension at each end (None: scipy's default, 3 (2
    sections + 1)). A cutoff near Nyquist, or a record too short to pad, is returned unfiltered.
    """
    x = np.asarray(x, dtype=float)
    nyq = 0.5 * fs_hz
    if cutoff_hz >= 0.95 * nyq:
        return x.copy()
    sos = signal.butter(order, cutoff_hz / nyq, output='sos')
    if padlen is None:
        padlen = 3 * (2 * len(sos) + 1)
        if x.shape[0] <= padlen:
            return x.copy()
    padlen = min(int(padlen), x.shape[0] - 1)
    return signal.sosfiltfilt(sos, x, axis=0, padlen=padlen)


def dominant_period(t: np.ndarray, y: np.ndarray, min_period_s: float,
                    max_period_s: float, *, name: str = 'record') -> float:
    """Period [s] of the strongest spectral line of uniformly sampled y within the band.

    y's linear trend is removed, the rest Hann-windowed and zero-padded to at least 8x its
    length; the peak bin is refined by a parabola through its neighbours.

    Raises:
        GaitCycleError: the record is shorter than two of the shortest periods searched, or has
            no spectral power in the band.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.size < 8 or t[-1] - t[0] < 2.0 * min_period_s:
        raise GaitCycleError(f'{name} too short to find a gait period')
    dt = (t[-1] - t[0]) / (t.size - 1)
    x = t - t[0]
    detr = y - np.polyval(np.polyfit(x, y, 1), x)
    n = 1 << int(math.ceil(math.log2(_ZERO_PAD * t.size)))
    spec = np.abs(np.fft.rfft(detr * np.hanning(y.size), n))
    freq = np.fft.rfftfreq(n, dt)
    band = (freq >= 1.0 / max_period_s) & (freq <= 1.0 / min_period_s)
    if not band.any() or not np.any(spec[band] > 0):
        raise GaitCycleError('no periodic lateral motion in the gait band')
    k = int(np.flatnonzero(band)[np.argmax(spec[band])])
    k_f = float(k)
    if 0 < k < spec.size - 1:                                    # parabolic peak refinement
        a, b, c = spec[k - 1], spec[k], spec[k + 1]
        den = a - 2.0 * b + c
        if den < 0:
            k_f += float(np.clip(0.5 * (a - c) / den, -0.5, 0.5))
    return float(1.0 / (k_f * freq[1]))


@dataclass(frozen=True)
class GaitCycles:
    """Gait cycles of one lateral record, cut at the minima of y.

    Attributes:
        t: uniform sample times [s].
        y: the lateral position on ``t``, smoothed [m] (per-cycle amplitudes are read on it).
        starts: sample indices of the minima (cycle starts), increasing.
        start_times: the minima's times refined below one sample [s], one per ``starts``.
        period_s: the spectral stride period [s].
    """

    t: np.ndarray
    y: np.ndarray
    starts: np.ndarray
    start_times: np.ndarray
    period_s: float

    @property
    def count(self) -> int:
        """Complete cycles (one fewer than the minima)."""
        return max(0, int(self.starts.size) - 1)

    @property
    def periods(self) -> np.ndarray:
        """Each complete cycle's duration [s]."""
        return np.diff(self.start_times)

    def amplitudes(self) -> np.ndarray:
        """Half the peak-to-peak excursion of the smoothed y in each cycle [m]."""
        s = self.starts
        if s.size < 2:
            return np.zeros(0)
        # A few cycles: one slice each (the samples themselves are reduced by numpy).
        return np.array([0.5 * float(np.ptp(self.y[a:b + 1])) for a, b in zip(s[:-1], s[1:])])


def find_gait_cycles(t: np.ndarray, y: np.ndarray, *, min_period_s: float, max_period_s: float,
                     smoothing_ratio: float = 4.0, min_amplitude_m: float = 0.0,
                     prominence: float = 0.25, name: str = 'record') -> GaitCycles:
    """The gait cycles of a lateral trajectory (the algorithm of the module docstring).

    Args:
        t: sample times [s], strictly increasing; y: lateral position [m], same shape.
        min_period_s, max_period_s: band of plausible stride periods [s].
        smoothing_ratio: half-gain frequency of the smoother, in multiples of the stride
            frequency.
        min_amplitude_m: smallest half-range of y (2.5-97.5 percentiles) that is a gait; 0: no
            check.
        prominence: smallest prominence of a cycle start, as a fraction of the 5-95 % range of
            the smoothed y.
        name: what the record is called in error messages ("teach", "record").

    Raises:
        GaitCycleError: mismatched or non-1-D arrays, fewer than 50 samples, time not strictly
            increasing, non-finite y, no gait-like lateral motion, or too short for a period.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.shape != y.shape or t.ndim != 1:
        raise GaitCycleError('time and lateral position must be 1-D arrays of the same length')
    if t.size < MIN_SAMPLES:
        raise GaitCycleError(f'{name} too short: only {t.size} samples recorded')
    if not np.all(np.diff(t) > 0):
        raise GaitCycleError(f'{name} time stamps are not strictly increasing')
    if not np.all(np.isfinite(y)):
        raise GaitCycleError(f'{name} contains non-finite lateral positions')
    tu, yu = uniform(t, y)
    if min_amplitude_m > 0:
        lo, hi = np.percentile(yu, [2.5, 97.5])
        half_range = 0.5 * float(hi - lo)
        if half_range < min_amplitude_m:
            raise GaitCycleError(f'no gait in the {name}: lateral half-range '
                                 f'{1000 * half_range:.1f} mm < {1000 * min_amplitude_m:.1f} mm')
    period = dominant_period(tu, yu, min_period_s, max_period_s, name=name)
    dt = float(tu[1] - tu[0])
    cutoff = smoothing_ratio / period
    ys = lowpass(yu, 1.0 / dt, cutoff, padlen=int(math.ceil(_PAD_CUTOFF_PERIODS / (cutoff * dt))))
    lo, hi = np.percentile(ys, [5, 95])
    idx, _ = signal.find_peaks(-ys, distance=max(1, int(MIN_SPACING * period / dt)))
    # Prominence on the record extended by odd reflection over one period at each end: a
    # minimum near an end keeps the rise it would have had, not only what the record holds.
    pad = min(ys.size - 1, int(round(period / dt)))
    ext = np.concatenate([2.0 * ys[0] - ys[pad:0:-1], ys, 2.0 * ys[-1] - ys[-2:-pad - 2:-1]])
    prom = signal.peak_prominences(-ext, idx + pad)[0]
    idx = idx[prom >= prominence * max(float(hi - lo), 1e-12)].astype(int)
    y0, y1, y2 = ys[idx - 1], ys[idx], ys[idx + 1]
    den = y0 - 2.0 * y1 + y2
    off = np.where(den > 0, 0.5 * (y0 - y2) / np.where(den > 0, den, 1.0), 0.0)
    times = tu[idx] + np.clip(off, -0.5, 0.5) * dt
    return GaitCycles(tu, ys, idx, times, period)


__all__ = ['GaitCycleError', 'GaitCycles', 'MIN_SAMPLES', 'MIN_SPACING', 'dominant_period',
           'find_gait_cycles', 'lowpass', 'uniform', 'wrap_phase']
