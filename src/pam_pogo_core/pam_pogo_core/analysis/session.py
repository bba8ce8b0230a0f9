"""Reading session bags: the analysed topics as arrays, and the conditions (A-F) of a session.

Conditions come from the ``condition_start`` / ``condition_end`` events on ``/session/events``.
Times are header stamps (sim time in lockstep). Bags are read with :mod:`pam_pogo_core.bag` and
decoded with a ``rosbags`` typestore built from the bag's own schemas (nothing here imports
rclpy).
"""
from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from pam_pogo_core.bag import BagReader
from pam_pogo_core.errors import AnalysisError, BagError
from pam_pogo_core.timing import stamp_s
from pam_pogo_core.topics import (ASSIST, CYLINDER_STATES, EMG, FOOTSWITCHES, GAIT_PHASE,
                                  GROUND_TRUTH, KINEMATIC_STATE, REFERENCE, SESSION_EVENTS)

# Fields decoded per topic: (name in the message, name here).
_FIELDS: dict[str, tuple[str, ...]] = {
    KINEMATIC_STATE: ('position', 'valid'),
    CYLINDER_STATES: ('length_m', 'pressure_a_pa', 'pressure_b_pa'),
    FOOTSWITCHES: ('left', 'right'),
    REFERENCE: ('position', 'pam_active', 'pogo_active'),
    GAIT_PHASE: ('step', 't_est', 't_rep', 'replaying', 'sync', 'error', 'speed', 'nominal_speed'),
    GROUND_TRUTH: ('step', 'gait_phase', 'robot_attached', 'pogo_attached', 'walker_effort',
                   'trainer_share', 'step_half_width_m', 'learned_device_stiffness_n_per_m'),
    EMG: ('data', 'samples_per_channel', 'sample_rate_hz', 'channel_names'),
    ASSIST: ('cycle', 'samples', 'assist', 'mean_level', 'pattern_error', 'gain_schedule'),
}
# Fields whose per-message length may vary (a DAQ's blocks): kept as object arrays.
_RAGGED = {(EMG, 'data'), (EMG, 'channel_names')}
# Fields that sessions recorded before them do not have: left out of the series there.
_OPTIONAL = {(GROUND_TRUTH, 'walker_effort'), (GROUND_TRUTH, 'trainer_share'),
             (GROUND_TRUTH, 'step_half_width_m'),
             (GROUND_TRUTH, 'learned_device_stiffness_n_per_m')}


class ProgressSink(Protocol):
    """What the analysis reports its progress to (e.g. the CLI's bar,
    ``pam_pogo_control.progress.Progress``): ``start`` once with the number of messages to
    decode (may be missing: :func:`~.report.analyze` calls it only if there), ``advance`` per
    message decoded, ``close`` at the end."""

    def start(self, total: int) -> None: ...

    def advance(self, n: int = 1) -> None: ...

    def close(self) -> None: ...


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


def _column(values: list, ragged: bool) -> np.ndarray:
    if not ragged:
        return np.asarray(values)
    out = np.empty(len(values), dtype=object)
    for i, v in enumerate(values):
        out[i] = v
    return out


def _stamp(msg: Any) -> float:
    return stamp_s(msg.header.stamp)


def load_session(path: Path | str, *, topics: Iterable[str] | None = None,
                 progress: ProgressSink | None = None) -> Session:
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
            r[f].append(getattr(msg, f, None))
    for topic, r in rows.items():
        if topic == SESSION_EVENTS or not r['t']:
            continue
        t = np.asarray(r['t'], dtype=float)
        order = np.argsort(t, kind='stable')
        t = t[order]
        # The plant re-publishes a sample while the graph discovers itself: keep the last copy.
        keep = np.ones(t.size, dtype=bool)
        keep[:-1] = np.diff(t) > 0
        fields = {f: _column(r[f], (topic, f) in _RAGGED)[order][keep] for f in _FIELDS[topic]
                  if not ((topic, f) in _OPTIONAL and any(v is None for v in r[f]))}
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


#: The label suffix of a condition whose teach was refused and taught again.
REFUSED_SUFFIX = '-refused'


def condition_segments(session: Session) -> list[Segment]:
    """Conditions from ``condition_start`` / ``condition_end`` events.

    A condition without an end event ends at the next start or at the end of the data; a bag
    without condition events is one segment labelled by its ``condition`` custom data (or
    ``all``). A condition a ``condition_refused`` event follows (a teach refused and taught
    again, :data:`REFUSED_SUFFIX`) is labelled ``<label>-refused``, so that the label itself
    names the attempt that counted. A label seen twice gets ``#2``, ``#3``...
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
        elif ev.kind == 'condition_refused':
            done = [s for s in segs if s.label == ev.label]
            if done:
                done[-1].label += REFUSED_SUFFIX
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

