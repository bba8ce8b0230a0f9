"""Analysis of session bags: the measures of Aoyagi et al. 2007, section IV (Figs. 3-8).

Per subject and condition (A-F, from the ``condition_start`` / ``condition_end`` events on
``/session/events``):

* mean trajectories of the nine axes over the normalized gait cycle (Fig. 3: five PAM axes; the
  four POGO joints too), cycles cut at the lateral minima;
* lateral pelvic trajectory, actual and desired (Fig. 4);
* lateral amplitude per cycle, mean and SD (Fig. 5), and across subjects a paired t test of the
  per-subject SDs, No-Synch (D) against Backdrive (B) and against Synch (C) (paper: p < 0.006);
* phase lag of the rightmost pelvic position relative to the right-footswitch rising edge, in %
  of the mean step period, per cycle (Fig. 6);
* amplitude gain (relative to the mean amplitude of the base condition, B) versus phase lag,
  per cycle (Fig. 7);
* cumulative work of PAM (cylinders 0-5) and POGO (6-9), W(t) = integral of sum_i F_i v_i dt with
  v_i the filtered numerical derivative of the measured lengths (Fig. 8, section IV.B). The
  paper's F_i is the force from the measured chamber pressures alone (``work_force='pressure'``,
  always reported as ``work_pressure_only_j``). By default (``'belt'``) F_i is that force minus
  the cylinder's modelled seal friction (geometry.yaml, :func:`pneumatics.seal_friction`): the
  force that reaches the belt. The difference matters once the controller compensates seal
  friction (controller ``friction_compensation``): the pressures then carry the compensation, and
  the pressure-only estimate reads positive in backdrive although the device, friction included,
  still dissipates;
* phase-estimation error T_est - true phase when ``/sim/ground_truth`` and ``/pam/gait_phase``
  are recorded.

Conventions (docs/ARCHITECTURE.md): REP 103, y is left-positive, so the paper's rightmost
position (the lateral maximum of its Fig. 6) is the minimum of y; gait cycles are cut at the
minima of y. Amplitude is half the peak-to-peak excursion of y within a cycle (the amplitude of
a sinusoid). Times are header stamps (sim time in lockstep).

Nothing here imports rclpy: bags are read with :mod:`pam_pogo_core.bag` and decoded with a
``rosbags`` typestore built from the bag's own schemas.
"""
from __future__ import annotations

import csv
import json
import math
import sys
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np
from scipy import signal, stats
from scipy.integrate import cumulative_trapezoid

from pam_pogo_core.bag import BagReader
from pam_pogo_core.errors import AnalysisError, BagError
from pam_pogo_core.geometry import N_CYL, N_PAM_CYL, TASK_AXIS_NAMES, TASK_AXIS_UNITS, Geometry, \
    load_geometry
from pam_pogo_core.pneumatics import net_force, seal_friction

# Topic names of the graph contract (mirrors pam_pogo_common.topics, which the core cannot import).
KINEMATIC_STATE = '/pam/kinematic_state'
CYLINDER_STATES = '/pam/cylinder_states'
FOOTSWITCHES = '/pam/footswitches'
REFERENCE = '/pam/reference'
GAIT_PHASE = '/pam/gait_phase'
GROUND_TRUTH = '/sim/ground_truth'
SESSION_EVENTS = '/session/events'
MODE = '/pam/mode'

MEASURES: dict[str, tuple[str, ...]] = {
    'mean_trajectory': (KINEMATIC_STATE,),
    'lateral': (KINEMATIC_STATE,),
    'amplitude': (KINEMATIC_STATE,),
    'phase_lag': (KINEMATIC_STATE, FOOTSWITCHES),
    'gain_vs_lag': (KINEMATIC_STATE, FOOTSWITCHES),
    'work': (CYLINDER_STATES,),
    'phase_error': (GROUND_TRUTH, GAIT_PHASE),
}
# Fields decoded per topic: (name in the message, name here).
_FIELDS: dict[str, tuple[str, ...]] = {
    KINEMATIC_STATE: ('position', 'valid'),
    CYLINDER_STATES: ('length_m', 'pressure_a_pa', 'pressure_b_pa'),
    FOOTSWITCHES: ('left', 'right'),
    REFERENCE: ('position', 'pam_active', 'pogo_active'),
    GAIT_PHASE: ('step', 't_est', 'replaying'),
    GROUND_TRUTH: ('step', 'gait_phase', 'robot_attached', 'pogo_attached'),
}
LATERAL_AXIS = 1
WORK_FORCES = ('belt', 'pressure')
_WORK_BASIS = {'belt': 'minus the modelled seal friction (the force on the belt)',
               'pressure': 'alone (the paper, section IV.B)'}
MEAN_CYCLE_SAMPLES = 100
CSV_RATE_HZ = 100.0


@dataclass(frozen=True)
class AnalysisOptions:
    """Tunables of the analysis, with the values used when none are given.

    Attributes:
        base_condition: condition whose mean amplitude is the unit gain (Fig. 7).
        min_period_s, max_period_s: band in which the gait period is searched [s].
        lateral_cutoff_ratio: low-pass cutoff of y for cycle detection, in multiples of the gait
            frequency (zero-phase, so extremum timing is not shifted).
        velocity_cutoff_hz: low-pass cutoff before differentiating cylinder lengths (Fig. 8).
        min_cycles: fewest complete cycles for per-cycle statistics.
        ttest_pairs: (larger, smaller) condition pairs of the across-subject SD t test.
        work_force: ``'belt'`` (pressure force minus modelled seal friction) or ``'pressure'``
            (the paper's pressure-only force) for ``work_j`` / ``mean_power_w`` and Fig. 8.
    """

    base_condition: str = 'B'
    min_period_s: float = 0.5
    max_period_s: float = 4.0
    lateral_cutoff_ratio: float = 4.0
    velocity_cutoff_hz: float = 10.0
    min_cycles: int = 2
    ttest_pairs: tuple[tuple[str, str], ...] = (('D', 'B'), ('D', 'C'))
    work_force: str = 'belt'

    def __post_init__(self) -> None:
        if self.work_force not in WORK_FORCES:
            raise ValueError(f'work_force must be one of {", ".join(WORK_FORCES)}, '
                             f'got {self.work_force!r}')


# --------------------------------------------------------------------------------------------
# Signal processing: pure functions on arrays
# --------------------------------------------------------------------------------------------
def uniform(t: np.ndarray, x: np.ndarray, dt: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Resample samples (t, x) onto a uniform grid (step: the median sample interval).

    Args:
        t: increasing sample times [s], shape (n,).
        x: samples, shape (n,) or (n, k).

    Returns:
        (tu, xu) on the uniform grid spanning [t[0], t[-1]].
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    if t.size < 2:
        return t.copy(), x.copy()
    step = float(np.median(np.diff(t))) if dt is None else float(dt)
    if not step > 0:
        raise AnalysisError('sample times are not increasing')
    n = int(math.floor((t[-1] - t[0]) / step + 1e-9)) + 1
    tu = t[0] + step * np.arange(n)
    if x.ndim == 1:
        return tu, np.interp(tu, t, x)
    return tu, np.column_stack([np.interp(tu, t, x[:, j]) for j in range(x.shape[1])])


def lowpass(x: np.ndarray, fs_hz: float, cutoff_hz: float, order: int = 4) -> np.ndarray:
    """Zero-phase Butterworth low-pass along axis 0 (no delay, so extrema keep their timing)."""
    x = np.asarray(x, dtype=float)
    nyq = 0.5 * fs_hz
    if cutoff_hz >= 0.95 * nyq:
        return x.copy()
    sos = signal.butter(order, cutoff_hz / nyq, output='sos')
    padlen = 3 * (2 * len(sos) + 1)
    if x.shape[0] <= padlen:
        return x.copy()
    return signal.sosfiltfilt(sos, x, axis=0)


def dominant_period(t: np.ndarray, y: np.ndarray, min_period_s: float,
                    max_period_s: float) -> float:
    """Period [s] of the strongest spectral line of uniformly sampled y within the band.

    Raises:
        AnalysisError: the record is shorter than two of the longest periods searched.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.size < 8 or t[-1] - t[0] < 2.0 * min_period_s:
        raise AnalysisError('record too short to find a gait period')
    dt = (t[-1] - t[0]) / (t.size - 1)
    n = 1 << int(math.ceil(math.log2(max(t.size, 2) * 4)))       # zero-pad: finer bins
    spec = np.abs(np.fft.rfft((y - y.mean()) * np.hanning(y.size), n))
    freq = np.fft.rfftfreq(n, dt)
    band = (freq >= 1.0 / max_period_s) & (freq <= 1.0 / min_period_s)
    if not band.any() or not np.any(spec[band] > 0):
        raise AnalysisError('no periodic lateral motion in the gait band')
    k = int(np.flatnonzero(band)[np.argmax(spec[band])])
    if 0 < k < spec.size - 1:                                    # parabolic peak refinement
        a, b, c = spec[k - 1], spec[k], spec[k + 1]
        den = a - 2 * b + c
        k_f = k + (0.5 * (a - c) / den if den != 0 else 0.0)
    else:
        k_f = float(k)
    return float(1.0 / (k_f * freq[1]))


@dataclass
class LateralCycles:
    """Gait cycles of one record, cut at the minima of the lateral position y."""

    t: np.ndarray            # uniform sample times [s]
    y: np.ndarray            # lateral position, low-passed [m]
    starts: np.ndarray       # indices of the minima of y (cycle starts)
    period_s: float          # dominant gait period [s]

    @property
    def start_times(self) -> np.ndarray:
        return self.t[self.starts]

    @property
    def count(self) -> int:
        return max(0, int(self.starts.size) - 1)


def lateral_cycles(t: np.ndarray, y: np.ndarray, *, min_period_s: float = 0.5,
                   max_period_s: float = 4.0, cutoff_ratio: float = 4.0) -> LateralCycles:
    """Find the gait cycles of a lateral trajectory (paper, section II.E: a cycle starts at the
    lateral minimum).

    y is resampled uniformly, its dominant period found in [min_period_s, max_period_s], it is
    low-passed at ``cutoff_ratio`` times the gait frequency (zero-phase), and its minima taken
    at least 0.6 periods apart with a prominence of a quarter of its robust range.

    Raises:
        AnalysisError: too short or not periodic.
    """
    tu, yu = uniform(t, y)
    period = dominant_period(tu, yu, min_period_s, max_period_s)
    fs = 1.0 / (tu[1] - tu[0])
    yf = lowpass(yu, fs, cutoff_ratio / period)
    lo, hi = np.percentile(yf, [5, 95])
    minima, _ = signal.find_peaks(-yf, distance=max(1, int(0.6 * period * fs)),
                                  prominence=0.25 * max(hi - lo, 1e-12))
    return LateralCycles(tu, yf, minima.astype(int), period)


def cycle_amplitudes(cycles: LateralCycles) -> np.ndarray:
    """Half the peak-to-peak excursion of y in each cycle [m] (a sinusoid's amplitude)."""
    s = cycles.starts
    if s.size < 2:
        return np.zeros(0)
    return np.array([0.5 * (cycles.y[a:b + 1].max() - cycles.y[a:b + 1].min())
                     for a, b in zip(s[:-1], s[1:])])


def rising_edges(t: np.ndarray, state: np.ndarray, *, min_interval_s: float = 0.0) -> np.ndarray:
    """Times [s] where a switch closes (False -> True), debounced by ``min_interval_s``.

    The closing happened between the last open and the first closed sample; the midpoint is
    the unbiased estimate (the first closed sample would be late by half a sample on average).
    """
    state = np.asarray(state, dtype=bool)
    t = np.asarray(t, dtype=float)
    idx = np.flatnonzero(~state[:-1] & state[1:]) + 1
    edges = 0.5 * (t[idx - 1] + t[idx])
    if min_interval_s <= 0 or edges.size < 2:
        return edges
    keep = [edges[0]]
    for e in edges[1:]:                 # a handful per second: a loop is clearest here
        if e - keep[-1] >= min_interval_s:
            keep.append(e)
    return np.asarray(keep)


def phase_lag_percent(t_rightmost: np.ndarray, t_edges: np.ndarray,
                      step_period_s: float) -> np.ndarray:
    """Phase lag of each rightmost pelvic position behind the right heel strike [% of period].

    Fig. 6: the time from the right-footswitch rising edge to the pelvis's rightmost position,
    normalized by the mean step period; positive when the pelvis follows the foot. The first lag
    is taken to the nearest edge (within +-50 %), later ones continue without jumps, so a lag
    that keeps growing (feet stepping faster than the pelvis) passes 100 % as in the paper.
    """
    t_r = np.asarray(t_rightmost, dtype=float)
    edges = np.sort(np.asarray(t_edges, dtype=float))
    if t_r.size == 0 or edges.size == 0 or not step_period_s > 0:
        return np.zeros(0)
    j = np.clip(np.searchsorted(edges, t_r), 1, max(edges.size - 1, 1))
    if edges.size == 1:
        nearest = np.full(t_r.shape, edges[0])
    else:
        before, after = edges[j - 1], edges[j]
        nearest = np.where(np.abs(t_r - before) <= np.abs(after - t_r), before, after)
    raw = (t_r - nearest) / step_period_s
    raw = (raw + 0.5) % 1.0 - 0.5
    return 100.0 * np.unwrap(raw, period=1.0)


def mean_cycle(t: np.ndarray, x: np.ndarray, boundaries_s: np.ndarray,
               samples: int = MEAN_CYCLE_SAMPLES) -> tuple[np.ndarray, np.ndarray]:
    """Mean and SD of x over cycles time-normalized to T in [0, 1) (Fig. 3).

    Args:
        t: sample times [s]; x: samples (n, k); boundaries_s: cycle start times [s].

    Returns:
        (mean, sd), each (samples, k).
    """
    x = np.asarray(x, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    b = np.asarray(boundaries_s, dtype=float)
    if b.size < 2:
        raise AnalysisError('need at least one complete cycle for a mean trajectory')
    phase = np.arange(samples) / samples
    grid = b[:-1, None] + phase[None, :] * np.diff(b)[:, None]          # (cycles, samples)
    stack = np.stack([np.interp(grid, t, x[:, j]) for j in range(x.shape[1])], axis=-1)
    sd = stack.std(axis=0, ddof=1) if stack.shape[0] > 1 else np.zeros_like(stack[0])
    return stack.mean(axis=0), sd


def filtered_derivative(t: np.ndarray, x: np.ndarray, cutoff_hz: float) -> np.ndarray:
    """d/dt of x after a zero-phase low-pass at ``cutoff_hz`` (x: (n,) or (n, k))."""
    t = np.asarray(t, dtype=float)
    fs = 1.0 / float(np.median(np.diff(t)))
    return np.gradient(lowpass(x, fs, cutoff_hz), t, axis=0)


def cylinder_power(t: np.ndarray, length_m: np.ndarray, force_n: np.ndarray,
                   cutoff_hz: float) -> np.ndarray:
    """Mechanical power F v of each cylinder [W], v the filtered derivative of the length."""
    return np.asarray(force_n, dtype=float) * filtered_derivative(t, length_m, cutoff_hz)


def measured_forces(geom: Geometry, p_a: np.ndarray, p_b: np.ndarray) -> np.ndarray:
    """Net piston forces [N] from measured absolute chamber pressures (pneumatics.net_force)."""
    return net_force(np.asarray(p_a, dtype=float), np.asarray(p_b, dtype=float),
                     geom.area_a_m2, geom.area_b_m2, geom.atmosphere_pa)


def belt_friction(geom: Geometry, velocity: np.ndarray) -> np.ndarray:
    """Modelled seal friction [N] of every cylinder at rod velocities (..., 10) [m/s]."""
    specs = [geom.cylinder_spec(i) for i in range(N_CYL)]
    return seal_friction(velocity, np.array([c.friction_n for c in specs]),
                         np.array([c.viscous_n_s_per_m for c in specs]))


def cumulative_work(t: np.ndarray, power_w: np.ndarray) -> np.ndarray:
    """W(t) = integral of P dt from t[0] (trapezoidal) [J]."""
    return cumulative_trapezoid(np.asarray(power_w, dtype=float), np.asarray(t, dtype=float),
                                initial=0.0, axis=0)


def wrap_phase(x: np.ndarray) -> np.ndarray:
    """Wrap a normalized phase difference to [-0.5, 0.5)."""
    return (np.asarray(x, dtype=float) + 0.5) % 1.0 - 0.5


def _stats(x: np.ndarray) -> dict[str, float | int | None]:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {'n': 0, 'mean': None, 'sd': None}
    return {'n': int(x.size), 'mean': float(x.mean()),
            'sd': float(x.std(ddof=1)) if x.size > 1 else 0.0}


def phase_error_stats(error: np.ndarray) -> dict[str, float | int | None]:
    """Statistics of a phase-estimation error already wrapped to [-0.5, 0.5) [fraction of cycle]."""
    e = np.asarray(error, dtype=float)
    out = _stats(e)
    if e.size:
        out.update(rms=float(np.sqrt(np.mean(e * e))), max_abs=float(np.max(np.abs(e))),
                   p95_abs=float(np.percentile(np.abs(e), 95)))
    return out


def paired_t_test(larger: Sequence[float], smaller: Sequence[float]) -> dict[str, Any]:
    """Paired t test across subjects (Fig. 5: SD of amplitude, D against B or C).

    Returns t, two-sided p and one-sided p (``larger`` > ``smaller``), or a reason when fewer
    than two subjects have both conditions.
    """
    a = np.asarray(larger, dtype=float)
    b = np.asarray(smaller, dtype=float)
    ok = np.isfinite(a) & np.isfinite(b)
    a, b = a[ok], b[ok]
    if a.size < 2:
        return {'n': int(a.size), 't': None, 'p': None, 'p_one_sided': None,
                'reason': 'needs at least two subjects with both conditions'}
    if np.allclose(a - b, (a - b)[0]):
        diff = float((a - b)[0])
        return {'n': int(a.size), 't': math.copysign(math.inf, diff) if diff else None,
                'p': 0.0 if diff else 1.0, 'p_one_sided': 0.0 if diff > 0 else 1.0,
                'mean_larger': float(a.mean()), 'mean_smaller': float(b.mean())}
    two = stats.ttest_rel(a, b)
    one = stats.ttest_rel(a, b, alternative='greater')
    return {'n': int(a.size), 't': float(two.statistic), 'p': float(two.pvalue),
            'p_one_sided': float(one.pvalue), 'mean_larger': float(a.mean()),
            'mean_smaller': float(b.mean())}


# --------------------------------------------------------------------------------------------
# Reading sessions
# --------------------------------------------------------------------------------------------
class Progress:
    """A one-line progress bar on a stream (stderr), redrawn at most 10 times a second."""

    def __init__(self, total: int, label: str, *, stream: TextIO | None = None,
                 enabled: bool = True) -> None:
        self.total = max(int(total), 1)
        self.label = label
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.done = 0
        self._last = 0.0

    def advance(self, n: int = 1) -> None:
        self.done += n
        if not self.enabled:
            return
        now = time.monotonic()
        if now - self._last >= 0.1 or self.done >= self.total:
            self._last = now
            frac = min(1.0, self.done / self.total)
            bar = '#' * int(30 * frac) + '.' * (30 - int(30 * frac))
            self.stream.write(f'\r{self.label} [{bar}] {100 * frac:5.1f}% '
                              f'({self.done}/{self.total} messages)')
            self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write('\n')
            self.stream.flush()


@dataclass
class Series:
    """Decoded samples of one topic, sorted by header stamp, duplicates removed."""

    t: np.ndarray
    fields: dict[str, np.ndarray]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.fields[name]

    def window(self, t0: float, t1: float) -> 'Series':
        """Samples in [t0, t1): consecutive conditions share no sample."""
        sel = (self.t >= t0) & (self.t < t1)
        return Series(self.t[sel], {k: v[sel] for k, v in self.fields.items()})


@dataclass
class Event:
    """A SessionEvent: kind, label, detail, time [s]."""

    t: float
    kind: str
    label: str
    detail: str


@dataclass
class Session:
    """The data of one bag needed by the measures."""

    path: Path
    subject: str
    custom_data: dict[str, str]
    topics: set[str]
    series: dict[str, Series] = field(default_factory=dict)
    events: list[Event] = field(default_factory=list)

    def has(self, topic: str) -> bool:
        return topic in self.series and self.series[topic].t.size > 0


def _stamp(msg: Any) -> float:
    st = msg.header.stamp
    return st.sec + 1e-9 * st.nanosec


def load_session(path: Path | str, *, topics: Iterable[str] | None = None,
                 progress: Progress | None = None) -> Session:
    """Decode the analysed topics of one bag into arrays.

    Raises:
        AnalysisError: the bag cannot be read (the message names it and says what to do).
    """
    try:
        reader = BagReader(path)
        store = reader.typestore()
    except BagError as exc:
        raise AnalysisError(str(exc)) from exc
    wanted = set(_FIELDS) | {SESSION_EVENTS}
    if topics is not None:
        wanted &= set(topics) | {SESSION_EVENTS}
    present = set(reader.topics)
    subject = reader.custom_data.get('subject') or Path(path).name
    session = Session(Path(path), subject, dict(reader.custom_data), present)
    rows: dict[str, dict[str, list]] = {t: {'t': []} | {f: [] for f in _FIELDS.get(t, ())}
                                        for t in wanted & present}
    for m in reader.messages(topics=sorted(wanted & present)):
        if progress is not None:
            progress.advance()
        msg = store.deserialize_cdr(m.data, m.type)
        if m.topic == SESSION_EVENTS:
            stamp = _stamp(msg)
            session.events.append(Event(stamp if stamp > 0 else m.log_time_ns * 1e-9,
                                        msg.kind, msg.label, msg.detail))
            continue
        r = rows[m.topic]
        r['t'].append(_stamp(msg))
        for f in _FIELDS[m.topic]:
            r[f].append(getattr(msg, f))
    for topic, r in rows.items():
        if topic == SESSION_EVENTS or not r['t']:
            continue
        t = np.asarray(r['t'], dtype=float)
        order = np.argsort(t, kind='stable')
        t = t[order]
        # The plant re-publishes a sample while the graph discovers itself: keep the last copy.
        keep = np.ones(t.size, dtype=bool)
        keep[:-1] = np.diff(t) > 0
        fields = {f: np.asarray(r[f])[order][keep] for f in _FIELDS[topic]}
        session.series[topic] = Series(t[keep], fields)
    session.events.sort(key=lambda e: e.t)
    return session


@dataclass
class Segment:
    """One condition of a session: label (A-F) and time span [s]."""

    label: str
    start_s: float
    end_s: float
    description: str = ''

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s


def condition_segments(session: Session) -> list[Segment]:
    """Conditions from ``condition_start`` / ``condition_end`` events.

    A condition without an end event ends at the next start or at the end of the data; a bag
    without condition events is one segment labelled by its ``condition`` custom data (or
    ``all``). A label seen twice gets ``#2``, ``#3``...
    """
    ends = [s.t[-1] for s in session.series.values() if s.t.size]
    starts = [s.t[0] for s in session.series.values() if s.t.size]
    t_end = max(ends) + 1e-6 if ends else 0.0      # just past the last sample: windows are [a, b)
    segs: list[Segment] = []
    open_seg: Segment | None = None
    for ev in session.events:
        if ev.kind == 'condition_start':
            if open_seg is not None:
                open_seg.end_s = ev.t
                segs.append(open_seg)
            desc = ''
            try:
                detail = json.loads(ev.detail) if ev.detail else {}
                desc = str(detail.get('label', '')) if isinstance(detail, dict) else ''
            except ValueError:
                desc = ev.detail
            open_seg = Segment(ev.label or '?', ev.t, t_end, desc)
        elif ev.kind == 'condition_end' and open_seg is not None and (
                not ev.label or ev.label == open_seg.label):
            open_seg.end_s = ev.t
            segs.append(open_seg)
            open_seg = None
    if open_seg is not None:
        segs.append(open_seg)
    if not segs and starts:
        segs = [Segment(session.custom_data.get('condition') or 'all', min(starts), t_end)]
    seen: dict[str, int] = {}
    for s in segs:
        seen[s.label] = seen.get(s.label, 0) + 1
        if seen[s.label] > 1:
            s.label = f'{s.label}#{seen[s.label]}'
    return [s for s in segs if s.end_s > s.start_s]


# --------------------------------------------------------------------------------------------
# Per-condition analysis
# --------------------------------------------------------------------------------------------
@dataclass
class ConditionResult:
    """Numbers and time series of one condition of one subject."""

    segment: Segment
    session_path: str = ''
    numbers: dict[str, Any] = field(default_factory=dict)
    skipped: dict[str, str] = field(default_factory=dict)
    lateral: dict[str, np.ndarray] | None = None
    cycles: dict[str, np.ndarray] | None = None
    mean_trajectory: tuple[np.ndarray, np.ndarray] | None = None
    work: dict[str, np.ndarray] | None = None
    phase_error: np.ndarray | None = None


def _attached_fraction(session: Session, seg: Segment, name: str) -> float | None:
    if not session.has(GROUND_TRUTH):
        return None
    gt = session.series[GROUND_TRUTH].window(seg.start_s, seg.end_s)
    if gt.t.size == 0:
        return None
    return float(np.mean(gt[name].astype(bool)))


def analyze_condition(session: Session, seg: Segment, geom: Geometry, opts: AnalysisOptions,
                      measures: set[str], power: dict[str, np.ndarray] | None) -> ConditionResult:
    """All requested measures of one condition; a measure that cannot be computed is skipped
    with a reason (recorded in the report), never guessed."""
    res = ConditionResult(seg, str(session.path))
    num = res.numbers
    num.update(label=seg.label, description=seg.description, start_s=seg.start_s,
               end_s=seg.end_s, duration_s=seg.duration_s)
    attached = _attached_fraction(session, seg, 'robot_attached')
    kin_measures = measures & {'mean_trajectory', 'lateral', 'amplitude', 'phase_lag',
                               'gain_vs_lag'}
    cyc: LateralCycles | None = None
    if kin_measures and attached is not None and attached < 0.5:
        for m in kin_measures:
            res.skipped[m] = 'PAM not attached to the walker (ground truth robot_attached)'
    elif kin_measures:
        ks = session.series[KINEMATIC_STATE].window(seg.start_s, seg.end_s)
        valid = ks['valid'].astype(bool)
        t, pos = ks.t[valid], ks['position'][valid]
        if t.size < 10:
            for m in kin_measures:
                res.skipped[m] = 'fewer than 10 valid kinematic states in the condition'
        else:
            y = pos[:, LATERAL_AXIS]
            lat: dict[str, np.ndarray] = {'t': t, 'y': y}
            if session.has(REFERENCE):
                ref = session.series[REFERENCE].window(seg.start_s, seg.end_s)
                yd = np.where(ref['pam_active'].astype(bool), ref['position'][:, LATERAL_AXIS],
                              np.nan)
                lat['y_desired'] = np.interp(t, ref.t, yd) if ref.t.size > 1 else np.full_like(
                    t, np.nan)
            else:
                lat['y_desired'] = np.full_like(t, np.nan)
            res.lateral = lat
            num['lateral_range_m'] = float(np.ptp(y))
            dy = lat['y_desired'] - y
            num['lateral_tracking_rms_m'] = (float(np.sqrt(np.nanmean(dy * dy)))
                                             if np.isfinite(dy).any() else None)
            try:
                cyc = lateral_cycles(t, y, min_period_s=opts.min_period_s,
                                     max_period_s=opts.max_period_s,
                                     cutoff_ratio=opts.lateral_cutoff_ratio)
            except AnalysisError as exc:
                cyc = None
                reason = str(exc)
            else:
                reason = (f'only {cyc.count} complete lateral cycles' if cyc.count <
                          opts.min_cycles else '')
            if cyc is None or reason:
                for m in kin_measures - {'lateral'}:
                    res.skipped[m] = reason
                cyc = None
    if cyc is not None:
        starts = cyc.start_times
        amps = cycle_amplitudes(cyc)
        periods = np.diff(starts)
        num['cycles'] = int(amps.size)
        num['cycle_start_s'] = [round(float(v), 4) for v in starts]
        num['cycle_period_s'] = _stats(periods)
        cycles = {'start_s': starts[:-1], 'period_s': periods, 'amplitude_m': amps}
        if 'amplitude' in measures or 'gain_vs_lag' in measures:
            num['lateral_amplitude_m'] = _stats(amps)
        if 'mean_trajectory' in measures:
            ks = session.series[KINEMATIC_STATE]
            res.mean_trajectory = mean_cycle(ks.t, ks['position'], starts)
            mean, sd = res.mean_trajectory
            num['mean_trajectory_range'] = {a: float(np.ptp(mean[:, i]))
                                            for i, a in enumerate(TASK_AXIS_NAMES)}
        if measures & {'phase_lag', 'gain_vs_lag'}:
            if not session.has(FOOTSWITCHES):
                for m in measures & {'phase_lag', 'gain_vs_lag'}:
                    res.skipped[m] = f'needs {FOOTSWITCHES}'
            else:
                fs = session.series[FOOTSWITCHES].window(seg.start_s - cyc.period_s, seg.end_s)
                edges = rising_edges(fs.t, fs['right'], min_interval_s=0.3 * cyc.period_s)
                inside = edges[edges >= seg.start_s]
                if inside.size < 2:
                    for m in measures & {'phase_lag', 'gain_vs_lag'}:
                        res.skipped[m] = 'fewer than two right heel strikes in the condition'
                else:
                    step_period = float(np.mean(np.diff(inside)))
                    lags = phase_lag_percent(starts, edges, step_period)
                    num['step_period_s'] = step_period
                    num['heel_strikes'] = int(inside.size)
                    num['phase_lag_pct'] = _stats(lags)
                    cycles['phase_lag_pct'] = lags[:-1]
                    num['phase_lag_pct']['per_cycle'] = [round(float(v), 3) for v in lags]
        res.cycles = cycles
        num['lateral_amplitude_per_cycle_m'] = [round(float(a), 6) for a in amps]
    if 'work' in measures and power is not None:
        sel = (power['t'] >= seg.start_s) & (power['t'] < seg.end_s)
        if sel.sum() < 2:
            res.skipped['work'] = f'fewer than two {CYLINDER_STATES} samples in the condition'
        else:
            tw = power['t'][sel]
            works = {k: cumulative_work(tw, power[k][sel]) for k in
                     ('pam', 'pogo', 'pam_pressure', 'pogo_pressure')}
            res.work = {'t': tw, 'pam': works['pam'], 'pogo': works['pogo']}
            dur = max(tw[-1] - tw[0], 1e-9)

            def slope(w: np.ndarray) -> float:
                # The slope of W(t) is the steady power delivery Fig. 8 is read for.
                return float(np.polyfit(tw - tw[0], w, 1)[0]) if tw.size > 2 else float(w[-1] / dur)

            num['work_force'] = opts.work_force
            num['work_j'] = {'pam': float(works['pam'][-1]), 'pogo': float(works['pogo'][-1])}
            num['mean_power_w'] = {'pam': slope(works['pam']), 'pogo': slope(works['pogo'])}
            num['work_pressure_only_j'] = {'pam': float(works['pam_pressure'][-1]),
                                           'pogo': float(works['pogo_pressure'][-1])}
            num['mean_power_pressure_only_w'] = {'pam': slope(works['pam_pressure']),
                                                 'pogo': slope(works['pogo_pressure'])}
    if 'phase_error' in measures:
        if not (session.has(GROUND_TRUTH) and session.has(GAIT_PHASE)):
            res.skipped['phase_error'] = f'needs {GROUND_TRUTH} and {GAIT_PHASE}'
        else:
            gp = session.series[GAIT_PHASE].window(seg.start_s, seg.end_s)
            gt = session.series[GROUND_TRUTH]
            rep = gp['replaying'].astype(bool)
            steps, i_gp, i_gt = np.intersect1d(gp['step'][rep].astype(np.int64),
                                               gt['step'].astype(np.int64), return_indices=True)
            if steps.size == 0:
                res.skipped['phase_error'] = 'no replaying gait-phase sample with ground truth'
            else:
                err = wrap_phase(gp['t_est'][rep][i_gp] - gt['gait_phase'][i_gt])
                res.phase_error = err
                num['phase_error'] = phase_error_stats(err)
    return res


def _power(session: Session, geom: Geometry, opts: AnalysisOptions) -> dict[str, np.ndarray]:
    cs = session.series[CYLINDER_STATES]
    if cs.t.size < 16:
        raise AnalysisError(f'{session.path}: too few {CYLINDER_STATES} samples for work')
    force = measured_forces(geom, cs['pressure_a_pa'], cs['pressure_b_pa'])
    v = filtered_derivative(cs.t, cs['length_m'], opts.velocity_cutoff_hz)
    p_pressure = force * v
    p_belt = (force - belt_friction(geom, v)) * v
    out = {'t': cs.t,
           'pam_pressure': p_pressure[:, :N_PAM_CYL].sum(axis=1),
           'pogo_pressure': p_pressure[:, N_PAM_CYL:].sum(axis=1),
           'pam_belt': p_belt[:, :N_PAM_CYL].sum(axis=1),
           'pogo_belt': p_belt[:, N_PAM_CYL:].sum(axis=1)}
    out['pam'], out['pogo'] = out[f'pam_{opts.work_force}'], out[f'pogo_{opts.work_force}']
    return out


# --------------------------------------------------------------------------------------------
# Whole analysis: bags -> report folder
# --------------------------------------------------------------------------------------------
def _json_safe(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(float(x)) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.ndarray):
        return _json_safe(x.tolist())
    return x


def _safe_name(text: str) -> str:
    return ''.join(c if c.isalnum() or c in '-_' else '_' for c in text)


def _write_csv(path: Path, header: Sequence[str], columns: Sequence[np.ndarray]) -> None:
    with open(path, 'w', newline='', encoding='utf-8') as f:
        w = csv.writer(f)
        w.writerow(header)
        cols = [np.asarray(c, dtype=float) for c in columns]
        for row in zip(*cols):
            w.writerow(['' if not math.isfinite(v) else f'{v:.9g}' for v in row])


def _decimate(t: np.ndarray, rate_hz: float) -> np.ndarray:
    """Indices that thin a series to about ``rate_hz`` for CSV output."""
    if t.size < 3:
        return np.arange(t.size)
    step = max(1, int(round(1.0 / (rate_hz * float(np.median(np.diff(t)))))))
    return np.arange(0, t.size, step)


def analyze(bags: Sequence[Path | str], out_dir: Path | str, *,
            measures: Iterable[str] | None = None, geometry: Geometry | None = None,
            options: AnalysisOptions | None = None, progress: bool | None = None,
            overwrite: bool = False, plots: bool = True) -> dict[str, Any]:
    """Analyse session bags and write a report folder.

    Writes ``report.json`` (every number), ``conditions.csv`` (one row per subject and
    condition), per condition ``<subject>_<cond>_{cycles,lateral,work,mean_trajectory}.csv`` and
    the figures ``fig3_mean_trajectories.png`` ... ``fig8_work.png``, ``phase_error.png``.

    Args:
        bags: bag directories (several subjects, or several bags of one subject).
        out_dir: report folder; created, and refused if it holds files unless ``overwrite``.
        measures: subset of :data:`MEASURES`; None computes every measure the bags allow and
            lists the others as skipped with the topic they lack.
        geometry: device geometry for the piston areas (default ``config/geometry.yaml``).
        progress: progress bar on stderr; None shows it when the bags are long.

    Returns:
        The report (also written as report.json).

    Raises:
        AnalysisError: unreadable bag, an explicitly requested measure whose topic a bag lacks
            (named), no measure computable at all, or an existing non-empty report folder.
    """
    opts = options or AnalysisOptions()
    if not bags:
        raise AnalysisError('no bag given')
    explicit = measures is not None
    wanted = set(MEASURES) if measures is None else set(measures)
    unknown = wanted - set(MEASURES)
    if unknown:
        raise AnalysisError(f'unknown measures {sorted(unknown)}; have {sorted(MEASURES)}')
    out = Path(out_dir)
    if out.exists() and any(out.iterdir()) and not overwrite:
        raise AnalysisError(f'report folder {out} exists and is not empty; choose another or '
                            'pass overwrite (--overwrite)')
    geom = geometry or load_geometry()
    readers = []
    for b in bags:
        try:
            readers.append(BagReader(b))
        except BagError as exc:
            raise AnalysisError(str(exc)) from exc
    needed_topics = set().union(*(MEASURES[m] for m in wanted)) | {REFERENCE}
    total = sum(sum(t.count for name, t in r.topics.items()
                    if name in needed_topics | {SESSION_EVENTS}) for r in readers)
    show = progress if progress is not None else total > 50_000
    bar = Progress(total, 'analyze', enabled=bool(show))
    sessions = []
    for b in bags:
        sessions.append(load_session(b, topics=needed_topics, progress=bar))
    bar.close()

    skipped: list[dict[str, str]] = []
    per_bag_measures: dict[Path, set[str]] = {}
    for s in sessions:
        avail = set()
        for m in sorted(wanted):
            lacking = [t for t in MEASURES[m] if not s.has(t)]
            if lacking:
                if explicit:
                    raise AnalysisError(f'{s.path}: measure {m!r} needs topic {lacking[0]}, '
                                        f'which the bag lacks (it has {sorted(s.topics)})')
                skipped.append({'bag': str(s.path), 'measure': m,
                                'reason': f'bag lacks {", ".join(lacking)}'})
            else:
                avail.add(m)
        per_bag_measures[s.path] = avail
    if not any(per_bag_measures.values()):
        lacking = sorted(set().union(*(MEASURES[m] for m in wanted)) -
                         set().union(*(set(s.series) for s in sessions)))
        raise AnalysisError(f'no measure can be computed: the bags lack {", ".join(lacking)}')

    results: dict[str, list[ConditionResult]] = {}
    bags_of: dict[str, list[str]] = {}
    for s in sessions:
        avail = per_bag_measures[s.path]
        power = _power(s, geom, opts) if 'work' in avail else None
        segs = condition_segments(s)
        if not segs:
            skipped.append({'bag': str(s.path), 'measure': '*', 'reason': 'no data'})
        taken = {c.segment.label for c in results.get(s.subject, [])}
        for seg in segs:
            # A condition repeated in another bag of the same subject is kept as 'C#2', ...
            base, n = seg.label, 2
            while seg.label in taken:
                seg.label = f'{base.split("#")[0]}#{n}'
                n += 1
            taken.add(seg.label)
            r = analyze_condition(s, seg, geom, opts, avail, power)
            results.setdefault(s.subject, []).append(r)
        bags_of.setdefault(s.subject, []).append(str(s.path))

    # Amplitude gain relative to the base condition's mean amplitude (Fig. 7), per subject.
    for subject, conds in results.items():
        base = [c for c in conds if c.segment.label.split('#')[0] == opts.base_condition
                and 'lateral_amplitude_m' in c.numbers and c.cycles is not None]
        base_amp = base[0].numbers['lateral_amplitude_m']['mean'] if base else None
        for c in conds:
            if c.cycles is None or 'phase_lag_pct' not in c.cycles or \
                    'gain_vs_lag' not in per_bag_measures[Path(c.session_path)]:
                continue            # the phase-lag step already recorded why
            if not base_amp:
                c.skipped['gain_vs_lag'] = (f'no base condition {opts.base_condition} with '
                                            'lateral cycles for this subject')
                continue
            gain = c.cycles['amplitude_m'] / base_amp
            c.cycles['gain'] = gain
            c.numbers['amplitude_gain'] = _stats(gain)
            c.numbers['amplitude_gain']['base_condition'] = opts.base_condition
            c.numbers['amplitude_gain']['base_amplitude_m'] = base_amp

    ttests: dict[str, Any] = {}
    for hi, lo in opts.ttest_pairs:
        sd_hi, sd_lo, subj = [], [], []
        for subject, conds in results.items():
            by = {c.segment.label: c for c in conds}
            a, b = by.get(hi), by.get(lo)
            if a is None or b is None or 'lateral_amplitude_m' not in a.numbers or \
                    'lateral_amplitude_m' not in b.numbers:
                continue
            sd_a, sd_b = a.numbers['lateral_amplitude_m']['sd'], b.numbers[
                'lateral_amplitude_m']['sd']
            if sd_a is None or sd_b is None:
                continue
            sd_hi.append(sd_a)
            sd_lo.append(sd_b)
            subj.append(subject)
        res = paired_t_test(sd_hi, sd_lo)
        res['subjects'] = subj
        res['measure'] = 'SD of lateral amplitude per subject'
        ttests[f'{hi}_vs_{lo}'] = res

    out.mkdir(parents=True, exist_ok=True)
    files = _write_tables(out, results)
    if plots:
        files += _write_plots(out, results, opts)
    report = {
        'generated_unix_s': round(time.time(), 3),
        'bags': [str(b) for b in bags],
        'options': {k: getattr(opts, k) for k in opts.__dataclass_fields__},
        'conventions': {
            'lateral_amplitude': 'half peak-to-peak of y within a cycle [m]',
            'cycle_start': 'minimum of y (REP 103, y left): the rightmost pelvic position',
            'phase_lag_pct': 'rightmost pelvic position minus right heel strike, % of the mean '
                             'step period; positive: pelvis after the foot',
            'work': f'integral of sum F v dt, F from measured pressures {_WORK_BASIS[opts.work_force]}'
                    ', v filtered d/dt of measured lengths; PAM cylinders 0-5, POGO 6-9 [J]; '
                    'work_pressure_only_j: the pressure force alone',
            'phase_error': 'T_est minus ground-truth phase, wrapped to [-0.5, 0.5) [cycle]',
        },
        'subjects': {
            subject: {
                'bags': bags_of[subject],
                'conditions': {c.segment.label: dict(c.numbers, skipped=c.skipped)
                               for c in conds},
            } for subject, conds in results.items()},
        't_tests': ttests,
        'skipped': skipped,
        'files': sorted(files + ['report.json']),
    }
    report = _json_safe(report)
    (out / 'report.json').write_text(json.dumps(report, indent=2), encoding='utf-8')
    return report


def _write_tables(out: Path, results: Mapping[str, list[ConditionResult]]) -> list[str]:
    files: list[str] = []
    rows = []
    for subject, conds in results.items():
        for c in conds:
            stem = f'{_safe_name(subject)}_{_safe_name(c.segment.label)}'
            n = c.numbers
            amp = n.get('lateral_amplitude_m') or {}
            lag = n.get('phase_lag_pct') or {}
            gain = n.get('amplitude_gain') or {}
            work = n.get('work_j') or {}
            perr = n.get('phase_error') or {}
            rows.append([subject, c.segment.label, n['start_s'], n['end_s'], n.get('cycles', ''),
                         amp.get('mean', ''), amp.get('sd', ''), lag.get('mean', ''),
                         lag.get('sd', ''), gain.get('mean', ''), gain.get('sd', ''),
                         work.get('pam', ''), work.get('pogo', ''), perr.get('rms', '')])
            if c.cycles is not None:
                cols = ['start_s', 'period_s', 'amplitude_m', 'phase_lag_pct', 'gain']
                k = c.cycles['amplitude_m'].size
                data = [c.cycles.get(name, np.full(k, np.nan))[:k] for name in cols]
                _write_csv(out / f'{stem}_cycles.csv', ['cycle'] + cols,
                           [np.arange(k)] + data)
                files.append(f'{stem}_cycles.csv')
            if c.lateral is not None:
                i = _decimate(c.lateral['t'], CSV_RATE_HZ)
                _write_csv(out / f'{stem}_lateral.csv', ['t_s', 'y_m', 'y_desired_m'],
                           [c.lateral['t'][i], c.lateral['y'][i], c.lateral['y_desired'][i]])
                files.append(f'{stem}_lateral.csv')
            if c.work is not None:
                i = _decimate(c.work['t'], CSV_RATE_HZ)
                _write_csv(out / f'{stem}_work.csv', ['t_s', 'work_pam_j', 'work_pogo_j'],
                           [c.work['t'][i], c.work['pam'][i], c.work['pogo'][i]])
                files.append(f'{stem}_work.csv')
            if c.mean_trajectory is not None:
                mean, sd = c.mean_trajectory
                header = ['T'] + [f'{a}_mean_{u}' for a, u in zip(TASK_AXIS_NAMES,
                                                                  TASK_AXIS_UNITS)] + \
                    [f'{a}_sd_{u}' for a, u in zip(TASK_AXIS_NAMES, TASK_AXIS_UNITS)]
                phase = np.arange(mean.shape[0]) / mean.shape[0]
                _write_csv(out / f'{stem}_mean_trajectory.csv', header,
                           [phase] + [mean[:, j] for j in range(mean.shape[1])] +
                           [sd[:, j] for j in range(sd.shape[1])])
                files.append(f'{stem}_mean_trajectory.csv')
    with open(out / 'conditions.csv', 'w', newline='', encoding='utf-8') as f:
        w = csv.writer(f)
        w.writerow(['subject', 'condition', 'start_s', 'end_s', 'cycles', 'amplitude_mean_m',
                    'amplitude_sd_m', 'phase_lag_mean_pct', 'phase_lag_sd_pct', 'gain_mean',
                    'gain_sd', 'work_pam_j', 'work_pogo_j', 'phase_error_rms'])
        for r in rows:
            w.writerow(['' if v is None else (f'{v:.9g}' if isinstance(v, float) else v)
                        for v in r])
    files.append('conditions.csv')
    return files


def _write_plots(out: Path, results: Mapping[str, list[ConditionResult]],
                 opts: AnalysisOptions) -> list[str]:
    # The object API with the Agg canvas: no pyplot state, no backend switch in the caller.
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    files: list[str] = []
    subjects = list(results)
    labels = sorted({c.segment.label for cs in results.values() for c in cs})

    def save(fig: Any, name: str) -> None:
        FigureCanvasAgg(fig)
        fig.tight_layout()
        fig.savefig(out / name, dpi=90)
        files.append(name)

    # Fig. 3: two cycles of the mean trajectory of each axis (zero mean), one column per subject.
    with_mean = {s: next((c for c in cs if c.mean_trajectory is not None and
                          c.segment.label.split('#')[0] == opts.base_condition),
                         next((c for c in cs if c.mean_trajectory is not None), None))
                 for s, cs in results.items()}
    with_mean = {s: c for s, c in with_mean.items() if c is not None}
    if with_mean:
        fig = Figure(figsize=(2.6 * len(with_mean) + 1, 12))
        axes = fig.subplots(len(TASK_AXIS_NAMES), len(with_mean), squeeze=False, sharex=True)
        for j, (s, c) in enumerate(with_mean.items()):
            mean, sd = c.mean_trajectory
            phase = np.arange(2 * mean.shape[0]) / mean.shape[0]
            for i, (name, unit) in enumerate(zip(TASK_AXIS_NAMES, TASK_AXIS_UNITS)):
                m = np.tile(mean[:, i] - mean[:, i].mean(), 2)
                d = np.tile(sd[:, i], 2)
                ax = axes[i, j]
                ax.plot(phase, m, 'k-', lw=1)
                ax.fill_between(phase, m - d, m + d, color='0.8')
                if j == 0:
                    ax.set_ylabel(f'{name} [{unit}]', fontsize=8)
                if i == 0:
                    ax.set_title(f'{s} ({c.segment.label})', fontsize=9)
            axes[-1, j].set_xlabel('gait cycle')
        fig.suptitle('Fig. 3: mean trajectories (zero mean, ±SD)')
        save(fig, 'fig3_mean_trajectories.png')

    # Fig. 4: lateral trajectory, desired and actual, one row per condition, one column per subject.
    # Only conditions with a lateral trajectory get a row (A, no robot, has none).
    rows = [lab for lab in labels if any(c.segment.label == lab and c.lateral is not None
                                         for cs in results.values() for c in cs)]
    if rows:
        fig = Figure(figsize=(5 * len(subjects), 1.8 * len(rows) + 1))
        axes = fig.subplots(len(rows), len(subjects), squeeze=False)
        for j, s in enumerate(subjects):
            by = {c.segment.label: c for c in results[s]}
            legend_done = False
            for i, lab in enumerate(rows):
                ax = axes[i, j]
                c = by.get(lab)
                if c is None or c.lateral is None:
                    ax.set_axis_off()
                    continue
                t = c.lateral['t'] - c.lateral['t'][0]
                y = c.lateral['y']
                off = float(np.mean(y))
                ax.plot(t, 1e3 * (y - off), 'k-', lw=0.8, label='actual')
                if np.isfinite(c.lateral['y_desired']).any():
                    ax.plot(t, 1e3 * (c.lateral['y_desired'] - off), 'b--', lw=0.8,
                            label='desired')
                    if not legend_done:
                        ax.legend(fontsize=7, loc='upper right')
                        legend_done = True
                ax.set_ylabel(f'{lab}: y [mm]', fontsize=8)
                if i == 0:
                    ax.set_title(s, fontsize=9)
            axes[-1, j].set_xlabel('time in condition [s]')
        fig.suptitle('Fig. 4: lateral pelvic trajectory (zero mean)')
        save(fig, 'fig4_lateral.png')

    # Fig. 5: mean amplitude with SD per subject and condition, plus the across-subject mean.
    amp = {(s, c.segment.label): c.numbers['lateral_amplitude_m'] for s, cs in results.items()
           for c in cs if c.numbers.get('lateral_amplitude_m', {}).get('mean') is not None}
    if amp:
        fig = Figure(figsize=(1.6 * (len(subjects) + 2) + 2, 4))
        ax = fig.subplots()
        groups = subjects + ['mean', 'mean SD']
        width = 0.8 / max(len(labels), 1)
        for k, lab in enumerate(labels):
            means = [amp.get((s, lab), {}).get('mean', np.nan) for s in subjects]
            sds = [amp.get((s, lab), {}).get('sd', np.nan) for s in subjects]
            means += [np.nanmean(means) if np.isfinite(means).any() else np.nan,
                      np.nanmean(sds) if np.isfinite(sds).any() else np.nan]
            errs = sds + [np.nanstd(sds) if np.isfinite(sds).any() else np.nan, 0.0]
            x = np.arange(len(groups)) + (k - (len(labels) - 1) / 2) * width
            ax.bar(x, 1e3 * np.asarray(means, float), width, yerr=1e3 * np.asarray(errs, float),
                   label=lab, capsize=2)
        ax.set_xticks(np.arange(len(groups)), groups)
        ax.set_ylabel('lateral amplitude [mm]')
        ax.legend(fontsize=8, ncol=len(labels))
        ax.set_title('Fig. 5: lateral amplitude, mean ± SD over cycles')
        save(fig, 'fig5_amplitude.png')

    # Fig. 6: phase lag per cycle.
    if any(c.cycles is not None and 'phase_lag_pct' in c.cycles for cs in results.values()
           for c in cs):
        fig = Figure(figsize=(4 * len(subjects), 3.5))
        axes = fig.subplots(1, len(subjects), squeeze=False)[0]
        for ax, s in zip(axes, subjects):
            for c in results[s]:
                if c.cycles is not None and 'phase_lag_pct' in c.cycles:
                    lag = c.numbers['phase_lag_pct']['per_cycle']
                    ax.plot(np.arange(len(lag)), lag, '.-', label=c.segment.label)
            ax.axhline(0.0, color='0.6', lw=0.5)
            ax.set_title(s, fontsize=9)
            ax.set_xlabel('cycle')
            ax.legend(fontsize=7)
        axes[0].set_ylabel('phase lag [% step period]')
        fig.suptitle('Fig. 6: phase lag of the rightmost pelvis position behind right heel strike')
        save(fig, 'fig6_phase_lag.png')

    # Fig. 7: amplitude gain versus phase lag, one column per condition.
    gain_labels = [lab for lab in labels if any(
        c.segment.label == lab and c.cycles is not None and 'gain' in c.cycles
        for cs in results.values() for c in cs)]
    if gain_labels:
        fig = Figure(figsize=(3.5 * len(gain_labels), 3.5))
        axes = fig.subplots(1, len(gain_labels), squeeze=False, sharey=True)[0]
        for ax, lab in zip(axes, gain_labels):
            for s in subjects:
                for c in results[s]:
                    if c.segment.label == lab and c.cycles is not None and 'gain' in c.cycles:
                        ax.plot(c.cycles['phase_lag_pct'], c.cycles['gain'], 'o', ms=3, label=s)
            ax.axhline(1.0, color='0.6', lw=0.5)
            ax.set_title(lab, fontsize=9)
            ax.set_xlabel('phase lag [%]')
            ax.legend(fontsize=7)
        axes[0].set_ylabel(f'amplitude gain (vs {opts.base_condition})')
        fig.suptitle('Fig. 7: lateral amplitude gain versus phase lag')
        save(fig, 'fig7_gain_vs_lag.png')

    # Fig. 8: cumulative work of PAM and POGO, one column per condition.
    work_labels = [lab for lab in labels if any(c.segment.label == lab and c.work is not None
                                                for cs in results.values() for c in cs)]
    if work_labels:
        fig = Figure(figsize=(3.5 * len(work_labels), 3.5))
        axes = fig.subplots(1, len(work_labels), squeeze=False)[0]
        for ax, lab in zip(axes, work_labels):
            for s in subjects:
                for c in results[s]:
                    if c.segment.label == lab and c.work is not None:
                        t = c.work['t'] - c.work['t'][0]
                        line, = ax.plot(t, c.work['pam'], '-', lw=1, label=f'{s} PAM')
                        ax.plot(t, c.work['pogo'], '--', lw=1, color=line.get_color(),
                                label=f'{s} POGO')
            ax.axhline(0.0, color='0.6', lw=0.5)
            ax.set_title(lab, fontsize=9)
            ax.set_xlabel('time [s]')
            ax.legend(fontsize=6)
        axes[0].set_ylabel('cumulative work [J]')
        basis = ('pressure force minus seal friction' if opts.work_force == 'belt'
                 else 'pressure force')
        fig.suptitle(f'Fig. 8: cumulative work of PAM (solid) and POGO (dashed), {basis}')
        save(fig, 'fig8_work.png')

    errs = [(s, c) for s, cs in results.items() for c in cs if c.phase_error is not None]
    if errs:
        fig = Figure(figsize=(6, 3.5))
        ax = fig.subplots()
        for s, c in errs:
            ax.hist(100 * c.phase_error, bins=60, histtype='step',
                    label=f'{s} {c.segment.label}')
        ax.set_xlabel('T_est - true phase [% cycle]')
        ax.set_ylabel('samples')
        ax.legend(fontsize=7)
        ax.set_title('Phase-estimation error')
        save(fig, 'phase_error.png')
    return files


def _fmt(v: Any, scale: float = 1.0, digits: int = 1) -> str:
    return '-' if v is None else f'{v * scale:.{digits}f}'


def format_summary(report: Mapping[str, Any]) -> str:
    """A short text summary of a report (one line per subject and condition, then t tests)."""
    lines = []
    for subject, data in report.get('subjects', {}).items():
        lines.append(f'{subject}:')
        for label, n in data.get('conditions', {}).items():
            amp = n.get('lateral_amplitude_m') or {}
            lag = n.get('phase_lag_pct') or {}
            gain = n.get('amplitude_gain') or {}
            work = n.get('work_j') or {}
            perr = n.get('phase_error') or {}
            parts = [f'  {label:<4} {n.get("duration_s", 0.0):6.1f} s',
                     f'{n.get("cycles", 0):3d} cycles']
            if amp.get('mean') is not None:
                parts.append(f'amplitude {_fmt(amp["mean"], 1e3)} ± {_fmt(amp["sd"], 1e3)} mm')
            if lag.get('mean') is not None:
                parts.append(f'lag {_fmt(lag["mean"])} ± {_fmt(lag["sd"])} %')
            if gain.get('mean') is not None:
                parts.append(f'gain {_fmt(gain["mean"], 1, 2)}')
            if work:
                parts.append(f'work PAM {_fmt(work.get("pam"), 1, 2)} J, '
                             f'POGO {_fmt(work.get("pogo"), 1, 2)} J')
            if perr.get('rms') is not None:
                parts.append(f'phase error rms {_fmt(perr["rms"], 100)} %')
            skipped = n.get('skipped') or {}
            if skipped:
                parts.append('skipped: ' + ', '.join(sorted(skipped)))
            lines.append(' | '.join(parts))
    for name, t in report.get('t_tests', {}).items():
        if t.get('p') is None:
            lines.append(f't test SD of amplitude {name}: {t.get("reason", "n/a")} '
                         f'(n={t.get("n", 0)})')
        else:
            lines.append(f't test SD of amplitude {name}: t={_fmt(t["t"], 1, 2)}, '
                         f'p={t["p"]:.3g} (one-sided {t["p_one_sided"]:.3g}), n={t["n"]}')
    for s in report.get('skipped', []):
        lines.append(f'skipped {s["measure"]} for {s["bag"]}: {s["reason"]}')
    return '\n'.join(lines)


__all__ = [
    'AnalysisOptions', 'ConditionResult', 'Event', 'LateralCycles', 'MEASURES', 'Progress',
    'Segment', 'Series', 'Session', 'analyze', 'analyze_condition', 'condition_segments',
    'belt_friction', 'cumulative_work', 'cycle_amplitudes', 'cylinder_power', 'dominant_period',
    'filtered_derivative', 'format_summary', 'lateral_cycles', 'load_session', 'lowpass',
    'mean_cycle', 'measured_forces', 'paired_t_test', 'phase_error_stats', 'phase_lag_percent',
    'rising_edges', 'uniform', 'wrap_phase',
]
