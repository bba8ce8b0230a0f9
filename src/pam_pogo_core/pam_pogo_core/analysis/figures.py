"""The figures of a report (Aoyagi et al. 2007, Figs. 3-8, and the phase-estimation error).

Matplotlib's object API with the Agg canvas: no pyplot state, no backend switch in the caller.
"""
from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
import math
from typing import Any

import numpy as np

from pam_pogo_core.analysis.measures import AnalysisOptions, ConditionResult
from pam_pogo_core.geometry import TASK_AXIS_NAMES, TASK_AXIS_UNITS


def write_plots(out: Path, results: Mapping[str, list[ConditionResult]],
                 opts: AnalysisOptions, *, emg_comparison: Mapping[str, Any] | None = None
                 ) -> list[str]:
    """Every figure the results allow; ``emg_comparison`` (``report.compare_emg``) adds the
    across-subject EMG ratios. Returns the file names written into ``out``."""
    # The object API with the Agg canvas: no pyplot state, no backend switch in the caller.
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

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

    # Foot placement (walker.py, Lateral balance): the half step width and the device stiffness
    # the walker learned, per condition (IJmker et al. 2013: the stiffer, the narrower).
    balance = {s: [(c.segment.label, c.numbers['lateral_balance']) for c in cs
                   if c.numbers.get('lateral_balance')] for s, cs in results.items()}
    balance = {s: v for s, v in balance.items() if v}
    if balance:
        fig = Figure(figsize=(10, 3.6))
        ax_w, ax_k = fig.subplots(1, 2)
        for s, entries in balance.items():
            x = np.arange(len(entries))
            width = [100 * b['step_half_width_m'] for _, b in entries]
            line, = ax_w.plot(x, width, 'o-', lw=1, ms=4, label=s)
            ax_k.plot(x, [b['learned_device_stiffness_end_n_per_m'] for _, b in entries], 'o-',
                      lw=1, ms=4, color=line.get_color(), label=s)
            for ax in (ax_w, ax_k):
                ax.set_xticks(x, [lab for lab, _ in entries], fontsize=8)
        ax_w.set_ylabel('stance foot from midline, mean [cm]')
        ax_k.set_ylabel('learned device stiffness, at the end [N/m]')
        ax_w.legend(fontsize=7)
        fig.suptitle('Foot placement: half step width and the device stiffness the walker '
                     'learned, per condition')
        save(fig, 'lateral_balance.png')

    # Assistance (pam_pogo_core.assist): level per replay cycle beside the work per cycle.
    for s, cs in results.items():
        with_assist = [c for c in cs if c.assist is not None]
        if not with_assist:
            continue
        fig = Figure(figsize=(max(4.0, 3.2 * len(with_assist)), 5.0))
        axes = fig.subplots(2, len(with_assist), squeeze=False, sharex='col')
        for j, c in enumerate(with_assist):
            a = c.assist
            n = np.arange(a['t'].size)
            top, bottom = axes[0, j], axes[1, j]
            top.plot(n, a['level'], '-o', ms=2, lw=1, color='C0', label='level')
            top.set_ylim(bottom=0.0)
            err = top.twinx()
            err.plot(n, a['pattern_error'], '-', lw=0.8, color='C3', label='shape error')
            err.set_ylim(bottom=0.0)
            if j == len(with_assist) - 1:
                err.set_ylabel('shape error [rel.]', fontsize=8, color='C3')
            modes = '/'.join(c.numbers['assist']['modes'])
            sched = '/'.join(c.numbers['assist']['schedules'])
            top.set_title(f'{c.segment.label}: {modes}, {sched}', fontsize=8)
            if 'work_pam_j' in a:
                bottom.bar(n - 0.2, a['work_pam_j'], width=0.4, label='PAM')
                bottom.bar(n + 0.2, a['work_pogo_j'], width=0.4, label='POGO')
                bottom.axhline(0.0, color='0.6', lw=0.5)
            bottom.set_xlabel('replay cycle')
            bottom.xaxis.set_major_locator(MaxNLocator(integer=True))
        axes[0, 0].set_ylabel('assistance level [x gains]')
        axes[1, 0].set_ylabel('work per cycle [J]')
        axes[1, 0].legend(fontsize=7)
        fig.suptitle(f'Assistance per replay cycle and the work delivered in it, {s}')
        save(fig, f'assist_{_file_part(s)}.png')

    # Figs. 9-10: raw EMG with the right heel strikes, and the mean RMS pattern per muscle.
    fig9_channels = ('right_TA', 'right_SL', 'right_MH', 'right_VL')
    for s, cs in results.items():
        with_emg = [c for c in cs if c.emg is not None]
        if not with_emg:
            continue
        shown = [c for c in with_emg if c.segment.label.split('#')[0] in FIG10_CONDITIONS] \
            or with_emg
        fig = Figure(figsize=(12, 1.6 * len(fig9_channels) + 1))
        axes = fig.subplots(len(fig9_channels), len(shown), squeeze=False, sharex='col')
        for j, c in enumerate(shown):
            t, x, edges = c.emg_raw
            for i, ch in enumerate(fig9_channels):
                ax = axes[i, j]
                if ch in c.emg_channels:
                    ax.plot(t - t[0], 1e3 * x[:, c.emg_channels.index(ch)], lw=0.3, color='k')
                for e in edges:
                    ax.axvline(e - t[0], color='C3', lw=0.6)
                if j == 0:
                    ax.set_ylabel(f'{ch} [mV]', fontsize=8)
                if i == 0:
                    ax.set_title(f'{s} ({c.segment.label})', fontsize=9)
            axes[-1, j].set_xlabel('time [s]')
        fig.suptitle('Fig. 9: raw EMG, right heel strikes (red)')
        save(fig, f'fig9_emg_raw_{_file_part(s)}.png')

        names = with_emg[0].emg_channels
        n_col = 6 if len(names) % 6 == 0 else len(names)
        fig = Figure(figsize=(2.2 * n_col + 1, 2.4 * math.ceil(len(names) / n_col) + 1))
        axes = fig.subplots(math.ceil(len(names) / n_col), n_col, squeeze=False)
        for k, ch in enumerate(names):
            ax = axes.flat[k]
            for c in shown:
                if ch in c.emg_channels:
                    u = np.arange(c.emg.mean.shape[0]) / c.emg.mean.shape[0]
                    ax.plot(100 * u, 1e6 * c.emg.mean[:, c.emg_channels.index(ch)], lw=1,
                            label=c.segment.label)
            ax.set_title(ch, fontsize=9)
            ax.set_xlabel('% cycle from right heel strike', fontsize=7)
            if k % n_col == 0:
                ax.set_ylabel('RMS EMG [uV]', fontsize=8)
        axes.flat[0].legend(fontsize=7)
        fig.suptitle(f'Fig. 10: mean RMS EMG per muscle, {s}')
        save(fig, f'fig10_emg_{_file_part(s)}.png')

    # Across subjects: each muscle's mean RMS EMG in one condition over another's, per subject.
    if emg_comparison:
        pairs = list(emg_comparison.items())
        fig = Figure(figsize=(11, 3.2 * len(pairs) + 0.6))
        axes = fig.subplots(len(pairs), 1, squeeze=False)
        for ax, (pair, entry) in zip(axes[:, 0], pairs):
            chans = list(entry['channels'])
            x = np.arange(len(chans))
            for k, subject in enumerate(entry['subjects']):
                r = [entry['channels'][ch]['ratio_per_subject'][k] for ch in chans]
                ax.plot(x + 0.5 * (k / max(1, len(entry['subjects']) - 1) - 0.25), r, 'o',
                        ms=4, label=subject)
            ax.bar(x, [entry['channels'][ch]['ratio_mean'] for ch in chans], width=0.7,
                   color='0.85', zorder=0)
            ax.axhline(1.0, color='0.4', lw=0.8)
            ax.set_xticks(x, chans, fontsize=8)
            cond, against = pair.split('_vs_')
            ax.set_ylabel(f'RMS EMG {cond} / {against}', fontsize=9)
        axes[0, 0].legend(fontsize=7, ncol=min(8, len(pairs[0][1]['subjects'])))
        fig.suptitle('Muscle activity with the robot against the trainers: mean per muscle '
                     '(bars) and per subject')
        save(fig, 'emg_comparison.png')
    return files


#: The conditions Fig. 10 compares (the paper's: trainers A, trainers with the robot attached E,
#: the robot's replay F); others are shown when a session has none of them.
FIG10_CONDITIONS = ('A', 'E', 'F')


def _file_part(text: str) -> str:
    return ''.join(ch if ch.isalnum() or ch in '-_' else '_' for ch in text)

