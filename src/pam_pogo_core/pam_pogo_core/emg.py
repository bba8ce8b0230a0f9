"""Surface EMG: a simulated twelve-channel recording from the walker, and the paper's processing.

The paper (Aoyagi et al. 2007, section III, Figs. 9-10) recorded the soleus (SL), medial
gastrocnemius (MG), tibialis anterior (TA), medial hamstrings (MH), vastus lateralis (VL) and
rectus femoris (RF) of both legs at 1 kHz with the footswitches. This module is both ends of
that: :class:`EmgModel` makes the channels from what the simulated person's own muscles do, and
:func:`moving_rms` and :func:`cycle_patterns` are the paper's processing
(RMS over a 100 ms moving window, sectioned at the right footswitch's rising edges, time
normalized to the mean step period, mean over the cycles).

Model (``config/emg.yaml``; population constants). Per leg and muscle m, activation

    a_m = w_m(phi_leg) * sum_j share_mj ([sign_mj tau_j]_+ + kappa [-sign_mj tau_j]_+) / tau_full_j

clipped to [0, 1]: ``tau_j`` the torque the person's own muscles produce at hip, knee and ankle
(the walker's muscle force, not the trainer's), split into agonist and antagonist by its sign
(``kappa`` the co-contraction), ``tau_full_j`` the torque at which the group is fully active
(per N of body weight and direction: the dorsiflexors are the weak group), ``w_m`` the muscle's timing in normal gait (periodic windows from the
same leg's heel strike). The walker model has no ankle joint: its ankle torque is the normative
ankle moment of walking carried by the unloaded weight, times strength and times the leg's
effort (the walker's slacking, ``walker.py`` Effort: the push-off and the swing's dorsiflexion
drive the same stride the leg's effort does). So a weaker person has less activity; the timing
stays. Help from a trainer or the robot lowers it as far as it lowers the person's own force:
the feedback part (the body nearer its pattern) and the feed-forward drive, of which the person
lets out less while something else supplies part of it.
The signal is unit-variance band-limited noise (20-450 Hz) times ``a_m`` times the full-
activation RMS, plus white electrode noise and mains hum, from its own seeded generator.

Per step: table lookups and two small products on preallocated buffers; the noise is made ahead
in chunks (one band-pass filter call per chunk), no loop over samples.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pam_pogo_core.config import load_yaml, require
from pam_pogo_core.errors import AnalysisError, ConfigError

MUSCLES = ('SL', 'MG', 'TA', 'MH', 'VL', 'RF')
SIDES = ('right', 'left')
#: Channel order of every EMG block: right leg's six muscles, then the left leg's.
CHANNELS = tuple(f'{side}_{m}' for side in SIDES for m in MUSCLES)
N_CHANNELS = len(CHANNELS)
JOINTS = ('hip', 'knee', 'ankle')


@dataclass(frozen=True)
class EmgSettings:
    """``config/emg.yaml``."""

    sample_rate_hz: float
    timing: dict[str, tuple[tuple[float, float], ...]]
    torques: dict[str, tuple[tuple[str, float, float], ...]]
    cocontraction: float
    full_activation_torque_m: dict[str, tuple[float, float]]   # [positive, negative torque]
    ankle_moment_lever_m: float
    ankle_moment_profile: tuple[tuple[float, float, float], ...]
    full_activation_rms_v: float
    band_hz: tuple[float, float]
    electrode_noise_rms_v: float
    mains_hz: float
    mains_rms_v: float


def _float(value: object, where: str, lo: float | None = None, hi: float | None = None) -> float:
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise ConfigError(f'{where}: expected a number, got {value!r}') from exc
    if not math.isfinite(v) or (lo is not None and v < lo) or (hi is not None and v > hi):
        raise ConfigError(f'{where}: {value!r} outside [{lo}, {hi}]')
    return v


def _pair(value: object, where: str) -> tuple[float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise ConfigError(f'{where}: expected [positive torque, negative torque]')
    return (_float(value[0], where, 1e-4), _float(value[1], where, 1e-4))


def load_emg_settings(path: Path | str = 'emg.yaml') -> EmgSettings:
    """Read and validate the EMG model's constants.

    Raises:
        ConfigError: a missing or invalid value, naming it.
    """
    d = load_yaml(path)
    fs = _float(require(d, 'sample_rate_hz', str(path)), 'sample_rate_hz', 100.0)
    timing, torques = {}, {}
    t_in, q_in = require(d, 'timing', str(path)), require(d, 'torques', str(path))
    for m in MUSCLES:
        windows = require(t_in, m, 'timing')
        timing[m] = tuple((_float(c, f'timing.{m} centre', 0.0, 1.0),
                           _float(w, f'timing.{m} SD', 1e-3, 0.5)) for c, w in windows)
        if not timing[m]:
            raise ConfigError(f'timing.{m}: needs at least one window')
        rows = []
        for joint, sign, share in require(q_in, m, 'torques'):
            if joint not in JOINTS or sign not in (1, -1):
                raise ConfigError(f'torques.{m}: [{joint}, {sign}, ...] needs a joint of '
                                  f'{JOINTS} and a sign of 1 or -1')
            rows.append((str(joint), float(sign), _float(share, f'torques.{m} share', 0.0)))
        torques[m] = tuple(rows)
    full = require(d, 'full_activation_torque_m', str(path))
    band = tuple(_float(b, 'band_hz', 0.1) for b in require(d, 'band_hz', str(path)))
    if len(band) != 2 or not band[0] < band[1] < 0.5 * fs:
        raise ConfigError(f'band_hz must be [low, high] below half the sample rate {0.5 * fs}')
    return EmgSettings(
        sample_rate_hz=fs, timing=timing, torques=torques,
        cocontraction=_float(require(d, 'cocontraction', str(path)), 'cocontraction', 0.0, 1.0),
        full_activation_torque_m={j: _pair(require(full, j, 'full_activation_torque_m'),
                                           f'full_activation_torque_m.{j}')
                                  for j in JOINTS},
        ankle_moment_lever_m=_float(require(d, 'ankle_moment_lever_m', str(path)),
                                    'ankle_moment_lever_m', 0.0),
        ankle_moment_profile=tuple((_float(c, 'ankle_moment_profile centre', 0.0, 1.0),
                                    _float(w, 'ankle_moment_profile SD', 1e-3, 0.5),
                                    _float(h, 'ankle_moment_profile height'))
                                   for c, w, h in require(d, 'ankle_moment_profile', str(path))),
        full_activation_rms_v=_float(require(d, 'full_activation_rms_v', str(path)),
                                     'full_activation_rms_v', 0.0),
        band_hz=band,  # type: ignore[arg-type]
        electrode_noise_rms_v=_float(require(d, 'electrode_noise_rms_v', str(path)),
                                     'electrode_noise_rms_v', 0.0),
        mains_hz=_float(require(d, 'mains_hz', str(path)), 'mains_hz', 0.0, 0.5 * fs),
        mains_rms_v=_float(require(d, 'mains_rms_v', str(path)), 'mains_rms_v', 0.0))


def _periodic_bumps(phase: np.ndarray | float, bumps: np.ndarray) -> np.ndarray:
    """sum_k h_k exp(-0.5 (wrap(phase - c_k) / s_k)^2) for bumps (k, 3) rows (c, s, h)."""
    ph = np.asarray(phase, dtype=float)[..., None]
    d = (ph - bumps[:, 0] + 0.5) % 1.0 - 0.5
    return np.sum(bumps[:, 2] * np.exp(-0.5 * (d / bumps[:, 1]) ** 2), axis=-1)


class EmgModel:
    """The twelve channels from the person's own joint torques (module docstring).

    Per step the cost is a table lookup of the timing and ankle profile at the two legs'
    phases, two (2, 3) x (3, 6) products and a slice of noise made ahead in chunks (the band-
    pass filter runs once per chunk, its state carried on): about 25 us here.

    Args:
        settings: ``config/emg.yaml``.
        body_weight_n, bws_fraction, strength: the person (walker ``Subject``).
        rng: the EMG's own generator (its draws change no other stream).
        samples_per_step: EMG samples per plant step (1 kHz on a 2 ms step: 2).
        chunk_steps: steps of noise made at once.
    """

    _TABLE = 2000          # phase bins of the timing and ankle tables (0.05 % of a cycle)

    def __init__(self, settings: EmgSettings, *, body_weight_n: float, bws_fraction: float,
                 strength: float, rng: np.random.Generator, samples_per_step: int = 2,
                 chunk_steps: int = 250) -> None:
        from scipy.signal import butter, lfilter

        self.s = settings
        self.rng = rng
        self.n = int(samples_per_step)
        self.dt = 1.0 / settings.sample_rate_hz
        self._unloaded = (1.0 - bws_fraction, float(body_weight_n), settings.ankle_moment_lever_m)
        full = np.array([settings.full_activation_torque_m[j] for j in JOINTS]) * body_weight_n
        self.full_torque = full                                    # (3 joints, +/- torque)
        timing = [np.array([(c, w, 1.0) for c, w in settings.timing[m]]) for m in MUSCLES]
        # Agonist / antagonist weights over the joints' positive and negative torques, each
        # divided by its full-activation torque: drive = [tau]_+ @ pos + [-tau]_+ @ neg.
        self._pos = np.zeros((len(JOINTS), len(MUSCLES)))
        self._neg = np.zeros((len(JOINTS), len(MUSCLES)))
        k = settings.cocontraction
        for i, m in enumerate(MUSCLES):
            for joint, sign, share in settings.torques[m]:
                j = JOINTS.index(joint)
                agonist, antagonist = (self._pos, self._neg) if sign > 0 else (self._neg,
                                                                              self._pos)
                agonist[j, i] += share
                antagonist[j, i] += k * share
        self._pos /= full[:, 0:1]
        self._neg /= full[:, 1:2]
        grid = np.arange(self._TABLE) / self._TABLE
        self._timing_table = np.stack([_periodic_bumps(grid, w) for w in timing], axis=1)
        self._ankle_profile = _periodic_bumps(
            grid, np.array(settings.ankle_moment_profile, dtype=float))
        self._ankle_table = np.empty(self._TABLE)
        self.set_strength(strength)
        self._b, self._a = butter(2, settings.band_hz, btype='band', fs=settings.sample_rate_hz)
        impulse = np.zeros(4096)
        impulse[0] = 1.0
        self._lfilter = lfilter
        # Unit variance out of unit white noise in.
        self._gain = 1.0 / math.sqrt(float(np.sum(lfilter(self._b, self._a, impulse) ** 2)))
        self._zi = np.zeros((len(self._a) - 1, N_CHANNELS))
        self._mains_phase = rng.uniform(0.0, 2.0 * math.pi, N_CHANNELS)
        self._chunk = int(chunk_steps) * self.n
        self._carrier = np.empty((self._chunk, N_CHANNELS))
        self._floor = np.empty((self._chunk, N_CHANNELS))
        self._next = self._chunk          # the first step makes the first chunk
        self._t = 0.0                     # time of the next chunk's first sample
        self._tau = np.zeros((2, len(JOINTS)))
        self._split = np.zeros((2, len(JOINTS)))
        self._drive = np.zeros((2, len(MUSCLES)))
        self._idx = np.zeros(2, dtype=np.intp)
        self.activation = np.zeros(N_CHANNELS)
        self._act2 = self.activation.reshape(2, len(MUSCLES))
        self.block = np.zeros((self.n, N_CHANNELS))

    def set_strength(self, strength: float) -> None:
        """The person's strength now (a fatigue changes it; the plant follows the walker's):
        it scales the ankle moment the person produces (the hip and knee torques come from the
        walker's own muscles, which follow it already)."""
        self.strength = float(strength)
        unloaded, weight, lever = self._unloaded
        self.ankle_scale = self.strength * unloaded * weight * lever
        np.multiply(self._ankle_profile, self.ankle_scale, out=self._ankle_table)

    def activations(self, leg_phase: np.ndarray, hip: np.ndarray, knee: np.ndarray,
                    leg_effort: np.ndarray | None = None) -> np.ndarray:
        """Activations (2 legs, 6 muscles) for leg phases (2,) and own hip, knee torques (2,)
        [N m] (legs in :data:`SIDES` order), the ankle moment times ``leg_effort`` (2,) (the
        walker's effort of each leg; default 1); a view of an internal buffer."""
        idx = self._idx
        np.multiply(leg_phase, self._TABLE, out=idx, casting='unsafe')
        np.clip(idx, 0, self._TABLE - 1, out=idx)
        tau = self._tau
        tau[:, 0] = hip
        tau[:, 1] = knee
        tau[:, 2] = self._ankle_table[idx]
        if leg_effort is not None:
            tau[:, 2] *= leg_effort
        split = self._split
        np.maximum(tau, 0.0, out=split)
        np.matmul(split, self._pos, out=self._drive)
        np.maximum(-tau, 0.0, out=split)
        self._drive += split @ self._neg
        act = self._act2
        np.multiply(self._timing_table[idx], self._drive, out=act)
        np.clip(act, 0.0, 1.0, out=act)
        return act

    def _make_chunk(self) -> None:
        s = self.s
        white = self.rng.standard_normal((self._chunk, N_CHANNELS))
        band, self._zi = self._lfilter(self._b, self._a, white, axis=0, zi=self._zi)
        np.multiply(band, self._gain * s.full_activation_rms_v, out=self._carrier)
        np.multiply(self.rng.standard_normal((self._chunk, N_CHANNELS)),
                    s.electrode_noise_rms_v, out=self._floor)
        if s.mains_rms_v > 0:
            t = self._t + np.arange(self._chunk) * self.dt
            self._floor += (math.sqrt(2.0) * s.mains_rms_v) * np.sin(
                2.0 * math.pi * s.mains_hz * t[:, None] + self._mains_phase)
        self._t += self._chunk * self.dt
        self._next = 0

    def step(self, leg_phase: np.ndarray, hip: np.ndarray, knee: np.ndarray,
             leg_effort: np.ndarray | None = None) -> np.ndarray:
        """The next block (samples_per_step, 12) [V] for one plant step (arguments as
        :meth:`activations`); a view of an internal buffer, valid until the next call."""
        self.activations(leg_phase, hip, knee, leg_effort)
        if self._next >= self._chunk:
            self._make_chunk()
        i = self._next
        out = self.block
        np.multiply(self._carrier[i:i + self.n], self.activation, out=out)
        out += self._floor[i:i + self.n]
        self._next = i + self.n
        return out


# -- the paper's processing --------------------------------------------------------------------
def moving_rms(x: np.ndarray, sample_rate_hz: float, window_s: float = 0.1) -> np.ndarray:
    """RMS over a centred moving window (the paper: 100 ms), same length as ``x`` (n, c); the
    window shrinks at the ends."""
    x = np.asarray(x, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    n = x.shape[0]
    half = max(1, int(round(0.5 * window_s * sample_rate_hz)))
    csum = np.vstack([np.zeros((1, x.shape[1])), np.cumsum(x * x, axis=0)])
    lo = np.clip(np.arange(n) - half, 0, n)
    hi = np.clip(np.arange(n) + half + 1, 0, n)
    return np.sqrt((csum[hi] - csum[lo]) / (hi - lo)[:, None])


@dataclass
class CyclePatterns:
    """Per channel, the condition's cycles time-normalized to the mean step period."""

    period_s: float            # mean period of the cycles used
    time_s: np.ndarray         # (points,) 0 .. period_s
    cycles: np.ndarray         # (n_cycles, points, channels) RMS EMG of each cycle
    mean: np.ndarray           # (points, channels) mean over the cycles

    @property
    def mean_rms(self) -> np.ndarray:
        """(channels,) the mean RMS over the normalized cycle."""
        return self.mean.mean(axis=0)


def cycle_patterns(t: np.ndarray, rms: np.ndarray, edges: np.ndarray, points: int = 100,
                   max_period_ratio: float = 1.5) -> CyclePatterns:
    """Section ``rms`` (n, c) at the heel strikes ``edges`` (the right footswitch's rising
    edges, ``analysis.signals.rising_edges``) and time-normalize each cycle.

    Cycles longer or shorter than ``max_period_ratio`` times the median (a missed or doubled
    footswitch edge) are left out.

    Raises:
        AnalysisError: fewer than two complete cycles.
    """
    t = np.asarray(t, dtype=float)
    rms = np.asarray(rms, dtype=float)
    if rms.ndim == 1:
        rms = rms[:, None]
    edges = np.asarray(edges, dtype=float)
    edges = edges[(edges >= t[0]) & (edges <= t[-1])]
    if edges.size < 3:
        raise AnalysisError(f'need at least two complete cycles (three heel strikes), got '
                            f'{max(edges.size - 1, 0)}')
    periods = np.diff(edges)
    med = float(np.median(periods))
    keep = (periods < max_period_ratio * med) & (periods > med / max_period_ratio)
    if np.count_nonzero(keep) < 2:
        raise AnalysisError('fewer than two cycles of a regular length')
    u = np.linspace(0.0, 1.0, points, endpoint=False)
    out = np.empty((int(np.count_nonzero(keep)), points, rms.shape[1]))
    for i, (t0, p) in enumerate(zip(edges[:-1][keep], periods[keep])):
        at = t0 + u * p
        for c in range(rms.shape[1]):
            out[i, :, c] = np.interp(at, t, rms[:, c])
    period = float(periods[keep].mean())
    return CyclePatterns(period, u * period, out, out.mean(axis=0))


def pattern_correlation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pearson correlation per channel of two cycle patterns (points, c)."""
    a = np.asarray(a, dtype=float) - np.mean(a, axis=0)
    b = np.asarray(b, dtype=float) - np.mean(b, axis=0)
    den = np.sqrt(np.sum(a * a, axis=0) * np.sum(b * b, axis=0))
    with np.errstate(invalid='ignore', divide='ignore'):
        return np.where(den > 0, np.sum(a * b, axis=0) / den, np.nan)
