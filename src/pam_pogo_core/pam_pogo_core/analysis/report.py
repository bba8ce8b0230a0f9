"""The whole analysis: bags -> report folder (report.json, CSV tables, figures), and its summary.
"""
from __future__ import annotations

import csv
import json
import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pam_pogo_core.analysis.figures import write_plots
from pam_pogo_core.analysis.measures import (MEASURES, AnalysisOptions, ConditionResult,
                                             analyze_condition, session_power)
from pam_pogo_core.analysis.session import (REFERENCE, SESSION_EVENTS, ProgressSink,
                                            condition_segments, load_session)
from pam_pogo_core.analysis.signals import paired_t_test, summary_stats
from pam_pogo_core.bag import BagReader
from pam_pogo_core.emg import pattern_correlation
from pam_pogo_core.errors import AnalysisError, BagError
from pam_pogo_core.geometry import TASK_AXIS_NAMES, TASK_AXIS_UNITS, Geometry, load_geometry

_WORK_BASIS = {'belt': 'minus the modelled seal friction (the force on the belt)',
               'pressure': 'alone (the paper, section IV.B)'}
CSV_RATE_HZ = 100.0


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


class _Callback:
    """A ``(done, total)`` callback as a :class:`~.session.ProgressSink`."""

    def __init__(self, fn: Callable[[int, int], None]) -> None:
        self.fn = fn
        self.total = 0
        self.done = 0

    def start(self, total: int) -> None:
        self.total = int(total)
        self.done = 0

    def advance(self, n: int = 1) -> None:
        self.done += n
        self.fn(self.done, self.total)

    def close(self) -> None:
        pass


def _progress_sink(progress: Any) -> ProgressSink | None:
    if progress is None or progress is False:
        return None
    if progress is True:
        raise TypeError('analyze(progress=True): the core draws no bar; pass one, e.g. '
                        'pam_pogo_control.progress.analyze_bar()')
    if not hasattr(progress, 'advance') and callable(progress):
        return _Callback(progress)
    return progress


def analyze(bags: Sequence[Path | str], out_dir: Path | str, *,
            measures: Iterable[str] | None = None, geometry: Geometry | None = None,
            options: AnalysisOptions | None = None,
            progress: ProgressSink | Callable[[int, int], None] | None = None,
            overwrite: bool = False, plots: bool = True) -> dict[str, Any]:
    """Analyse session bags and write a report folder.

    Writes ``report.json`` (every number), ``conditions.csv`` (one row per subject and
    condition), per condition ``<subject>_<cond>_{cycles,lateral,work,mean_trajectory}.csv``
    (``_assist.csv`` where the replay published its assistance, ``_emg_pattern.csv`` with EMG),
    the figures (``assist_<subject>.png``: assistance level and work per replay cycle)
    ``fig3_mean_trajectories.png`` ... ``fig8_work.png``, ``phase_error.png``,
    ``lateral_balance.png`` for a walker who balances by foot placement.

    Args:
        bags: bag directories (several subjects, or several bags of one subject).
        out_dir: report folder; created, and refused if it holds files unless ``overwrite``.
        measures: subset of :data:`MEASURES`; None computes every measure the bags allow and
            lists the others as skipped with the topic they lack.
        geometry: device geometry for the piston areas (default ``config/geometry.yaml``).
        progress: where the decoding reports its progress: an object with ``start(total)``
            (optional), ``advance(n)`` and ``close()`` (:class:`~.session.ProgressSink`, e.g.
            the CLI's ``pam_pogo_control.progress.Progress``), or a callback ``(done, total)``;
            None (or False): none. The core draws nothing itself.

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
    sink = _progress_sink(progress)
    if sink is not None and hasattr(sink, 'start'):
        sink.start(total)
    sessions = []
    for b in bags:
        sessions.append(load_session(b, topics=needed_topics, progress=sink))
    if sink is not None:
        sink.close()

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
        power = session_power(s, geom, opts) if avail & {'work', 'assist'} else None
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
            c.numbers['amplitude_gain'] = summary_stats(gain)
            c.numbers['amplitude_gain']['base_condition'] = opts.base_condition
            c.numbers['amplitude_gain']['base_amplitude_m'] = base_amp

    # EMG: each condition's cycle pattern against condition A's, per muscle (the paper: "EMG
    # patterns are similar whether the assistance was given by trainers or the robot").
    for subject, conds in results.items():
        ref = next((c for c in conds if c.segment.label == opts.emg_reference_condition
                    and c.emg is not None), None)
        for c in conds:
            if c.emg is None:
                continue
            if ref is None or ref.emg_channels != c.emg_channels:
                c.numbers['emg']['correlation_with_reference'] = None
            else:
                corr = pattern_correlation(c.emg.mean, ref.emg.mean)
                c.numbers['emg']['correlation_with_reference'] = dict(
                    zip(c.emg_channels, corr.tolist()))
            c.numbers['emg']['reference_condition'] = opts.emg_reference_condition

    emg_comparison = compare_emg(results, opts.emg_comparison_pairs)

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
    files = write_tables(out, results)
    if emg_comparison:
        files.append(_write_emg_comparison(out, emg_comparison))
    if plots:
        files += write_plots(out, results, opts, emg_comparison=emg_comparison)
    report = {
        'generated_unix_s': round(time.time(), 3),
        'bags': [str(b) for b in bags],
        'options': {k: getattr(opts, k) for k in opts.__dataclass_fields__},
        'conventions': {
            'lateral_amplitude': 'half peak-to-peak of y within a cycle [m]',
            'cycle_start': 'minimum of y (REP 103, y left): the rightmost pelvic position',
            'phase_lag_pct': 'rightmost pelvic position minus right heel strike, % of the mean '
                             'step period; positive: pelvis after the foot; heel strikes '
                             'cleaned of footswitch glitches (states shorter than 0.1 s), '
                             'a missed strike put back (heel_strikes_filled)',
            'work': f'integral of sum F v dt, F from measured pressures {_WORK_BASIS[opts.work_force]}'
                    ', v filtered d/dt of measured lengths; PAM cylinders 0-5, POGO 6-9 [J]; '
                    'work_pressure_only_j: the pressure force alone',
            'phase_error': 'T_est minus ground-truth phase, wrapped to [-0.5, 0.5) [cycle]',
            'replay_lag': 'T_rep minus ground-truth phase, wrapped to [-0.5, 0.5) [cycle]: '
                          'the replay against the walker',
            'replay_timing': 'from /pam/gait_phase: taught_period_s = 1 / f0; lead = mean of '
                             '-e (T_rep minus T_est) while synchronized [cycle]; '
                             'cadence_vs_taught = T0 over the mean right heel-strike interval '
                             '(the walker\'s stride; without footswitches the mean lateral '
                             'cycle: cadence_source), above 1: quicker than taught; '
                             'lateral_cycle_vs_taught = T0 over the mean lateral cycle (the '
                             'pelvis, which follows the device without sync)',
        },
        'subjects': {
            subject: {
                'bags': bags_of[subject],
                'conditions': {c.segment.label: dict(c.numbers, skipped=c.skipped)
                               for c in conds},
            } for subject, conds in results.items()},
        't_tests': ttests,
        'emg_comparison': emg_comparison,
        'skipped': skipped,
        'files': sorted(files + ['report.json']),
    }
    report = _json_safe(report)
    (out / 'report.json').write_text(json.dumps(report, indent=2), encoding='utf-8')
    return report


def compare_emg(results: Mapping[str, list[ConditionResult]],
                pairs: Sequence[tuple[str, str]]) -> dict[str, Any]:
    """Across subjects, per pair (condition, against) and channel: the ratio of the mean RMS
    EMG (condition / against) of each subject with both, its mean, range and how many
    subjects' muscle did less, and the mean correlation of the condition's cycle pattern with
    the reference condition's (the shape). Empty when no subject has a pair."""
    out: dict[str, Any] = {}
    for cond, against in pairs:
        ratios: dict[str, list[float]] = {}
        corrs: dict[str, list[float]] = {}
        subjects = []
        for subject, conds in results.items():
            by = {c.segment.label: c for c in conds}
            a, b = by.get(cond), by.get(against)
            if a is None or b is None or a.emg is None or b.emg is None or \
                    a.emg_channels != b.emg_channels:
                continue
            subjects.append(subject)
            corr = a.numbers['emg'].get('correlation_with_reference') or {}
            for ch, va, vb in zip(a.emg_channels, a.emg.mean_rms, b.emg.mean_rms):
                ratios.setdefault(ch, []).append(float(va / vb) if vb > 0 else float('nan'))
                if corr.get(ch) is not None:
                    corrs.setdefault(ch, []).append(float(corr[ch]))
        if not subjects:
            continue
        out[f'{cond}_vs_{against}'] = {
            'subjects': subjects,
            'channels': {ch: {'ratio_per_subject': r, 'ratio_mean': float(np.nanmean(r)),
                              'ratio_min': float(np.nanmin(r)), 'ratio_max': float(np.nanmax(r)),
                              'subjects_lower': int(np.sum(np.asarray(r) < 1.0)),
                              'correlation_with_reference_mean':
                                  float(np.mean(corrs[ch])) if corrs.get(ch) else None}
                         for ch, r in ratios.items()}}
    return out


def _write_emg_comparison(out: Path, comparison: Mapping[str, Any]) -> str:
    name = 'emg_comparison.csv'
    with open(out / name, 'w', newline='', encoding='utf-8') as f:
        w = csv.writer(f)
        w.writerow(['pair', 'channel', 'subjects', 'ratio_mean', 'ratio_min', 'ratio_max',
                    'subjects_lower', 'correlation_with_reference_mean'])
        for pair, entry in comparison.items():
            for ch, e in entry['channels'].items():
                w.writerow([pair, ch, len(entry['subjects']), e['ratio_mean'], e['ratio_min'],
                            e['ratio_max'], e['subjects_lower'],
                            e['correlation_with_reference_mean']])
    return name


def write_tables(out: Path, results: Mapping[str, list[ConditionResult]]) -> list[str]:
    files: list[str] = []
    rows = []
    emg_rows: list[list[Any]] = []
    for subject, conds in results.items():
        for c in conds:
            stem = f'{_safe_name(subject)}_{_safe_name(c.segment.label)}'
            n = c.numbers
            amp = n.get('lateral_amplitude_m') or {}
            lag = n.get('phase_lag_pct') or {}
            gain = n.get('amplitude_gain') or {}
            work = n.get('work_j') or {}
            perr = n.get('phase_error') or {}
            rlag = n.get('replay_lag') or {}
            reversals = (n.get('power_flow') or {}).get('reversals') or {}
            timing = n.get('replay_timing') or {}
            vs_ref = n.get('lateral_vs_reference') or {}
            balance = n.get('lateral_balance') or {}
            rows.append([subject, c.segment.label, n['start_s'], n['end_s'], n.get('cycles', ''),
                         amp.get('mean', ''), amp.get('sd', ''), lag.get('mean', ''),
                         lag.get('sd', ''), gain.get('mean', ''), gain.get('sd', ''),
                         work.get('pam', ''), work.get('pogo', ''), perr.get('rms', ''),
                         perr.get('sd', ''), rlag.get('mean', ''), rlag.get('sd', ''),
                         reversals.get('pam', ''), reversals.get('pogo', ''),
                         timing.get('cadence_vs_taught', ''), timing.get('lead', ''),
                         vs_ref.get('sd_ratio', ''), vs_ref.get('reference_lead', ''),
                         balance.get('step_half_width_m', ''),
                         balance.get('learned_device_stiffness_end_n_per_m', '')])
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
            if c.assist is not None:
                a = c.assist
                nan = np.full(a['t'].size, np.nan)
                _write_csv(out / f'{stem}_assist.csv',
                           ['cycle_start_s', 'level', 'pattern_error', 'work_pam_j',
                            'work_pogo_j'],
                           [a['t'], a['level'], a['pattern_error'], a.get('work_pam_j', nan),
                            a.get('work_pogo_j', nan)])
                files.append(f'{stem}_assist.csv')
            if c.emg is not None:
                _write_csv(out / f'{stem}_emg_pattern.csv',
                           ['t_s'] + [f'{ch}_rms_v' for ch in c.emg_channels],
                           [c.emg.time_s] + [c.emg.mean[:, j] for j in range(c.emg.mean.shape[1])])
                files.append(f'{stem}_emg_pattern.csv')
                e = c.numbers['emg']
                corr = e.get('correlation_with_reference') or {}
                for ch in c.emg_channels:
                    emg_rows.append([subject, c.segment.label, ch, e['cycles'],
                                     e['mean_rms_v'][ch], e['peak_phase'][ch],
                                     corr.get(ch, '')])
    with open(out / 'conditions.csv', 'w', newline='', encoding='utf-8') as f:
        w = csv.writer(f)
        w.writerow(['subject', 'condition', 'start_s', 'end_s', 'cycles', 'amplitude_mean_m',
                    'amplitude_sd_m', 'phase_lag_mean_pct', 'phase_lag_sd_pct', 'gain_mean',
                    'gain_sd', 'work_pam_j', 'work_pogo_j', 'phase_error_rms', 'phase_error_sd',
                    'replay_lag_mean', 'replay_lag_sd', 'power_reversals_pam',
                    'power_reversals_pogo', 'cadence_vs_taught', 'replay_lead',
                    'lateral_sd_vs_reference', 'reference_lead_lateral', 'step_half_width_m',
                    'learned_device_stiffness_end_n_per_m'])
        for r in rows:
            w.writerow(['' if v is None else (f'{v:.9g}' if isinstance(v, float) else v)
                        for v in r])
    files.append('conditions.csv')
    if emg_rows:
        with open(out / 'emg.csv', 'w', newline='', encoding='utf-8') as f:
            w = csv.writer(f)
            w.writerow(['subject', 'condition', 'channel', 'cycles', 'mean_rms_v',
                        'peak_phase', 'correlation_with_reference'])
            for r in emg_rows:
                w.writerow(['' if v is None else (f'{v:.9g}' if isinstance(v, float) else v)
                            for v in r])
        files.append('emg.csv')
    return files


def _fmt(v: Any, scale: float = 1.0, digits: int = 1) -> str:
    return '-' if v is None else f'{v * scale:.{digits}f}'


def format_summary(report: Mapping[str, Any]) -> str:
    """A short text summary of a report (one line per subject and condition, then t tests).

    A subject's labels are padded to its longest, at least 4 characters (``E#2``,
    ``E-refused``), so each subject's columns line up.
    """
    lines = []
    for subject, data in report.get('subjects', {}).items():
        lines.append(f'{subject}:')
        conditions = data.get('conditions', {})
        width = max([4, *map(len, conditions)])
        for label, n in conditions.items():
            amp = n.get('lateral_amplitude_m') or {}
            lag = n.get('phase_lag_pct') or {}
            gain = n.get('amplitude_gain') or {}
            work = n.get('work_j') or {}
            perr = n.get('phase_error') or {}
            parts = [f'  {label:<{width}} {n.get("duration_s", 0.0):6.1f} s',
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

