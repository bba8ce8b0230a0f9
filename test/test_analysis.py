"""Analysis (pam_pogo_core.analysis) on synthetic signals and bags with known answers."""
from __future__ import annotations

import csv
import json
import math
import shutil
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import trapezoid
from rclpy.serialization import serialize_message

from pam_pogo_control.progress import Progress
from pam_pogo_core import analysis, bag
from pam_pogo_core import topics as names
from pam_pogo_core.errors import AnalysisError
from pam_pogo_core.geometry import load_geometry


# --------------------------------------------------------------------------------------------
# Pure functions
# --------------------------------------------------------------------------------------------
def test_lateral_cycles_and_amplitude_of_a_noisy_sine() -> None:
    rng = np.random.default_rng(0)
    t = np.arange(0.0, 30.0, 0.002)
    amp, period = 0.021, 1.13
    y = 0.004 + amp * np.sin(2 * np.pi * t / period + 0.4) + rng.normal(0, 0.0005, t.size)
    cyc = analysis.lateral_cycles(t, y)
    assert cyc.period_s == pytest.approx(period, rel=0.01)
    # Minima of A sin(wt + 0.4) are at wt + 0.4 = -pi/2 + 2 pi k.
    expected = ((-np.pi / 2 - 0.4) % (2 * np.pi)) * period / (2 * np.pi) + period * np.arange(30)
    expected = expected[expected < t[-1]]
    assert cyc.start_times.size == expected.size
    assert np.max(np.abs(cyc.start_times - expected)) < 0.01
    amps = analysis.cycle_amplitudes(cyc)
    assert amps.size == expected.size - 1
    assert np.mean(amps) == pytest.approx(amp, rel=0.01)
    assert np.std(amps) < 0.02 * amp


def test_phase_lag_constant_and_growing_past_100_percent() -> None:
    period = 1.0
    edges = np.arange(0.0, 40.0, period)                    # right heel strikes
    rightmost = edges[2:30] + 0.25 * period                 # pelvis 25 % after the foot
    lag = analysis.phase_lag_percent(rightmost, edges, period)
    assert np.allclose(lag, 25.0)
    lead = analysis.phase_lag_percent(edges[2:30] - 0.1, edges, period)
    assert np.allclose(lead, -10.0)
    # Feet step faster than the pelvis: lag grows 8 % per cycle and passes 100 % (paper, UNI1).
    growing = edges[2:30] + period * (0.1 + 0.08 * np.arange(28))
    lag = analysis.phase_lag_percent(growing, edges, period)
    assert np.allclose(lag, 100 * (0.1 + 0.08 * np.arange(28)))
    assert lag[-1] > 200.0


def test_power_flow_reversals_count_the_direction_changes_of_the_work() -> None:
    """A flow that turns every 10 s under a stride's two-way exchange (the paper's (D)), read
    over windows of five whole 1 s strides: + + - - + + - : three reversals. A steady flow
    under the same exchange at 0.9 Hz: none over whole strides, while fixed 5 s windows, cutting
    strides, read the exchange as turns. Windows that hardly exchange anything carry no
    direction."""
    t = np.arange(0.0, 40.0, 0.002)

    def work(power):
        return analysis.cumulative_work(t, power)

    edges, per_window = analysis.flow_windows(t, 5.0, np.arange(0.0, 40.0, 1.0))
    assert per_window == 5 and edges.size == 8
    turning = 4.0 * np.sign(np.sin(2 * np.pi * t / 20.0)) + 30.0 * np.sin(2 * np.pi * t)
    windows, reversals = analysis.power_flow_reversals(t, work(turning), edges)
    assert windows.size == 7 and reversals == 3, windows
    steady = 1.5 + 30.0 * np.sin(2 * np.pi * 0.9 * t)
    edges, per_window = analysis.flow_windows(t, 5.0, np.arange(0.0, 40.0, 1 / 0.9))
    assert per_window in (4, 5)                 # 4.5 strides: either is whole
    windows, reversals = analysis.power_flow_reversals(t, work(steady), edges)
    assert reversals == 0 and np.all(windows > 0), windows
    fixed, per_window = analysis.flow_windows(t, 5.0)
    assert per_window == 0 and fixed.size == 8
    assert analysis.power_flow_reversals(t, work(steady), fixed)[1] > 0
    quiet = np.where(t < 20.0, 2.0, 0.0) + 1e-3 * np.sin(2 * np.pi * t)   # then (nearly) none
    assert analysis.power_flow_reversals(t, work(quiet), fixed)[1] == 0
    with pytest.raises(ValueError, match='window_s'):
        analysis.flow_windows(t, 0.0)
    with pytest.raises(ValueError, match='power_window_s'):
        analysis.AnalysisOptions(power_window_s=-1.0)


def test_cumulative_work_of_known_force_and_velocity() -> None:
    geom = load_geometry()
    t = np.arange(0.0, 12.0, 0.002)
    w = 2 * np.pi * 0.9
    a = 0.03
    length = 0.6 + a * np.sin(w * t)
    v = a * w * np.cos(w * t)
    c = 120.0                                     # F = c v: a damper run backwards [N s/m]
    atm = geom.atmosphere_pa
    area_a, area_b = geom.area_a_m2[0], geom.area_b_m2[0]
    p_a = atm + c * v / area_a
    p_b = np.full_like(t, atm)
    force = analysis.measured_forces(geom, np.tile(p_a[:, None], 10),
                                     np.tile(p_b[:, None], 10))[:, 0]
    assert np.allclose(force, c * v * (area_a / area_a) + atm * 0, atol=1e-6)
    power = analysis.cylinder_power(t, length, force, cutoff_hz=10.0)
    work = analysis.cumulative_work(t, power)
    exact = c * a * a * w * w * (t / 2 + np.sin(2 * w * t) / (4 * w))
    assert work[-1] == pytest.approx(exact[-1], rel=0.005)
    assert np.max(np.abs(work - exact)) < 0.01 * exact[-1]
    assert area_b < area_a


def test_mean_cycle_reproduces_the_waveform() -> None:
    t = np.arange(0.0, 10.0, 0.002)
    period = 1.25
    x = np.column_stack([np.sin(2 * np.pi * t / period), np.cos(4 * np.pi * t / period)])
    starts = np.arange(0.0, 10.0, period)
    mean, sd = analysis.mean_cycle(t, x, starts, samples=50)
    phase = np.arange(50) / 50
    assert np.allclose(mean[:, 0], np.sin(2 * np.pi * phase), atol=1e-3)
    assert np.allclose(mean[:, 1], np.cos(4 * np.pi * phase), atol=1e-3)
    assert np.max(sd) < 1e-3


def test_paired_t_test_matches_the_textbook_formula() -> None:
    a = [3.1, 4.0, 2.7, 5.2, 3.9]
    b = [1.2, 1.9, 1.4, 2.0, 2.6]
    d = np.subtract(a, b)
    t_expected = d.mean() / (d.std(ddof=1) / math.sqrt(d.size))
    res = analysis.paired_t_test(a, b)
    assert res['t'] == pytest.approx(t_expected)
    assert res['p'] < 0.01 and res['p_one_sided'] == pytest.approx(res['p'] / 2)
    assert analysis.paired_t_test([1.0], [0.5])['p'] is None


def test_rising_edges_debounced() -> None:
    t = np.arange(0.0, 3.0, 0.01)
    state = (t % 1.0) < 0.6
    state[np.searchsorted(t, 1.05)] = False            # a bounce just after the strike at 1.0
    assert np.allclose(analysis.rising_edges(t, state, min_interval_s=0.3), [0.995, 1.995])


def test_heel_strikes_pass_over_footswitch_glitches_and_put_a_missed_strike_back() -> None:
    """The plant's footswitch faults (pam_pogo_sim.sensors: toggles of 10-60 ms, a stance the
    switch stays open through): the strikes come out as the walker made them, the missed one
    put back between its neighbours, so the phase lag of that cycle is not off by a stride."""
    t = np.arange(0.0, 12.0, 0.002)
    strikes = 0.3 + 1.1 * np.arange(11)
    since = (t[:, None] - strikes[None, :])
    closed = np.any((since >= 0.0) & (since < 0.66), axis=1)     # stance 60 % of 1.1 s
    state = closed.copy()
    state[(t > 2.2) & (t < 2.23)] = True          # a spurious closing in swing
    state[(t > 3.9) & (t < 3.94)] = False         # a spurious opening in stance
    state[(t >= strikes[6]) & (t < strikes[6] + 0.66)] = False   # strike 7 missed
    raw = analysis.rising_edges(t, state, min_interval_s=0.33)   # the edges alone
    assert raw.size != strikes.size or not np.allclose(raw, strikes, atol=0.01)
    edges, filled = analysis.heel_strikes(t, state, 1.1)
    assert filled == 1 and edges.size == strikes.size
    assert np.allclose(edges, strikes, atol=0.002)
    clean, none = analysis.heel_strikes(t, closed, 1.1)
    assert none == 0 and np.allclose(clean, strikes, atol=0.002)
    lags = analysis.phase_lag_percent(strikes + 0.25, edges, 1.1)
    assert np.allclose(lags, 100 * 0.25 / 1.1, atol=0.3)


def test_switch_closings_pass_over_glitches_without_guessing_a_missed_strike() -> None:
    """The EMG's sectioning edges (Fig. 10): a spurious closing late in swing, 0.25 s before
    the strike, is passed over where debouncing alone keeps it and drops the strike, and a missed
    strike stays missing (cycle_patterns then drops the double cycle rather than cut at a
    guess); the period, when not given, is the median interval of the closings."""
    t = np.arange(0.0, 12.0, 0.002)
    strikes = 0.3 + 1.1 * np.arange(11)
    since = (t[:, None] - strikes[None, :])
    state = np.any((since >= 0.0) & (since < 0.66), axis=1)
    state[(t > strikes[3] - 0.25) & (t < strikes[3] - 0.22)] = True   # late-swing glitch
    state[(t >= strikes[6]) & (t < strikes[6] + 0.66)] = False          # strike 7 missed
    debounced = analysis.rising_edges(t, state, min_interval_s=0.55)  # half the median
    assert not np.any(np.isclose(debounced, strikes[3], atol=0.01))
    closings = analysis.switch_closings(t, state)
    expected = np.delete(strikes, 6)
    assert closings.size == expected.size and np.allclose(closings, expected, atol=0.002)
    assert np.allclose(analysis.switch_closings(t, state, 1.1), closings)
    edges, filled = analysis.fill_missed_strikes(closings)
    assert filled == 1 and np.allclose(edges, strikes, atol=0.002)
    assert analysis.switch_closings(t[:1], state[:1]).size == 0


def test_stride_period_survives_a_missed_and_a_spurious_heel_strike() -> None:
    """Footswitches miss strikes and close when they should not (paper II.D): the stride period
    counts each interval as the strides it spans, where the plain mean of the intervals grows."""
    rng = np.random.default_rng(3)
    strikes = 1.1 * np.arange(30) + 0.01 * rng.standard_normal(30)
    true = float(np.mean(np.diff(strikes)))
    faulty = np.sort(np.r_[np.delete(strikes, [7, 19]), strikes[12] + 0.4])  # 2 missed, 1 extra
    assert float(np.mean(np.diff(faulty))) > 1.03 * true
    assert analysis.stride_period_s(faulty) == pytest.approx(true, rel=1e-9)
    assert analysis.stride_period_s(strikes) == pytest.approx(true, rel=1e-12)
    assert analysis.stride_period_s(strikes[:1]) is None


# --------------------------------------------------------------------------------------------
# Synthetic session bags
# --------------------------------------------------------------------------------------------
@dataclass
class Cond:
    """One synthetic condition: cycles of known amplitude (per cycle) and known phase lag."""

    label: str
    cycles: int
    period_s: float
    amplitudes_m: np.ndarray       # per cycle
    lag_frac: np.ndarray           # per cycle: rightmost pelvis after right heel strike / period
    power_pam: float = 0.0         # F = c v constant c per PAM cylinder [N s/m]
    power_pogo: float = 0.0
    replaying: bool = False
    phase_error: float = 0.0       # constant T_est - true phase
    taught_period_s: float = 0.0   # the replayed reference's T0 (0: none in the gait-phase stream)
    sync: bool = False             # the replay synchronized (C), or at f0 (D)
    ref_scale: float = 1.1         # the replayed reference's lateral: ref_scale y ...
    ref_lead_frac: float = 0.0     # ... that many cycles ahead of the body
    step_half_width_m: float = 0.0  # a foot-placement walker's stance foot from the midline
    device_stiffness: tuple[float, float] = (0.0, 0.0)  # learned, from .. to over the condition


def write_session(path: Path, subject: str, conds: list[Cond], *, rate_hz: float = 200.0,
                  topics: set[str] | None = None) -> dict:
    """Write a bag the way the graph would record it; return the exact answers."""
    from pam_pogo_msgs.msg import CylinderStates, Footswitches, GaitPhase, GroundTruth, \
        KinematicState, ReferenceState, SessionEvent
    geom = load_geometry()
    lib = bag.InterfaceLibrary.from_environment()
    types = {names.KINEMATIC_STATE: KinematicState, names.CYLINDER_STATES: CylinderStates,
             names.FOOTSWITCHES: Footswitches, names.REFERENCE: ReferenceState,
             names.GAIT_PHASE: GaitPhase, names.GROUND_TRUTH: GroundTruth,
             names.SESSION_EVENTS: SessionEvent}
    use = set(types) if topics is None else topics | {names.SESSION_EVENTS}
    answers: dict = {}
    dt = 1.0 / rate_hz
    t0 = 100.0
    with bag.BagWriter(path, custom_data={'subject': subject}) as w:
        for name in sorted(use):
            typ = f'pam_pogo_msgs/msg/{types[name].__name__}'
            w.add_topic(lib.topic(name, typ))

        def put(name: str, msg: object, t: float) -> None:
            if name in use:
                w.write(name, serialize_message(msg), int(round(t * 1e9)))

        def stamp(msg: object, t: float) -> None:
            msg.header.stamp.sec = int(t)
            msg.header.stamp.nanosec = int(round((t - int(t)) * 1e9))

        def event(kind: str, label: str, t: float) -> None:
            ev = SessionEvent(kind=kind, label=label, detail=json.dumps({'label': label}))
            stamp(ev, t)
            put(names.SESSION_EVENTS, ev, t)

        step = 0
        t = t0
        # Heel strikes of the whole session first: a condition's first strike can fall in the
        # previous condition's time (it precedes the rightmost pelvis position by the lag).
        starts, spans = [], 0.0
        for c in conds:
            starts.append(t0 + spans)
            spans += int(round(c.cycles * c.period_s * rate_hz)) * dt
        heel_all = np.sort(np.concatenate([
            st + c.period_s * (np.arange(c.cycles) - c.lag_frac) for st, c in zip(starts, conds)]))
        for c in conds:
            event('condition_start', c.label, t)
            start = t
            n = int(round(c.cycles * c.period_s * rate_hz))
            tt = start + dt * np.arange(n + 1)
            phase = (tt - start) / c.period_s
            k = np.minimum(phase.astype(int), c.cycles - 1)
            frac = phase - k
            # Continuous waveform: every cycle starts and ends at y = -0.02 (the rightmost
            # position); its peak is 2 A_k higher, so its amplitude is exactly A_k.
            y = -0.02 + c.amplitudes_m[k] * (1 - np.cos(2 * np.pi * frac))
            y_ref = c.ref_scale * (-0.02 + c.amplitudes_m[k] * (
                1 - np.cos(2 * np.pi * (frac + c.ref_lead_frac))))
            x = 0.005 * np.sin(4 * np.pi * phase)
            wl = 2 * np.pi / c.period_s
            lengths = 0.6 + 0.02 * np.sin(wl * (tt - start))[:, None] * np.linspace(0.5, 1.5, 10)
            vel = 0.02 * wl * np.cos(wl * (tt - start))[:, None] * np.linspace(0.5, 1.5, 10)
            coef = np.r_[np.full(6, c.power_pam), np.full(4, c.power_pogo)]
            p_a = geom.atmosphere_pa + coef * vel / geom.area_a_m2
            for i in range(n):
                ti = tt[i]
                ks = KinematicState(step=step, valid=True)
                pos = np.zeros(9)
                pos[0], pos[1], pos[5] = x[i], y[i], 0.3 * np.sin(2 * np.pi * phase[i])
                ks.position = pos.tolist()
                stamp(ks, ti)
                put(names.KINEMATIC_STATE, ks, ti)
                cs = CylinderStates(step=step)
                cs.length_m = lengths[i].tolist()
                cs.pressure_a_pa = p_a[i].tolist()
                cs.pressure_b_pa = [geom.atmosphere_pa] * 10
                stamp(cs, ti)
                put(names.CYLINDER_STATES, cs, ti)
                since = ti - heel_all[heel_all <= ti + 1e-12]
                fsw = Footswitches(step=step, right=bool(since.size and
                                                         since[-1] < 0.6 * c.period_s))
                stamp(fsw, ti)
                put(names.FOOTSWITCHES, fsw, ti)
                ref = ReferenceState(step=step, pam_active=c.replaying)
                rp = np.zeros(9)
                rp[1] = y_ref[i]
                ref.position = rp.tolist()
                stamp(ref, ti)
                put(names.REFERENCE, ref, ti)
                gt = GroundTruth(step=step, gait_phase=float(frac[i]), robot_attached=True,
                                 step_half_width_m=c.step_half_width_m,
                                 learned_device_stiffness_n_per_m=float(np.interp(
                                     i, [0, n - 1], c.device_stiffness)))
                stamp(gt, ti)
                put(names.GROUND_TRUTH, gt, ti)
                gp = GaitPhase(step=step, replaying=c.replaying, sync=c.sync,
                               t_est=float((frac[i] + c.phase_error) % 1.0),
                               t_rep=float((frac[i] + 2 * c.phase_error) % 1.0),
                               error=-c.phase_error, speed=1.0 / c.period_s,
                               nominal_speed=1.0 / c.taught_period_s if c.taught_period_s
                               else 0.0)
                stamp(gp, ti)
                put(names.GAIT_PHASE, gp, ti)
                step += 1
            t = tt[n]
            event('condition_end', c.label, t)
            dur = t - start
            exact = lambda coefs: float(np.sum(coefs * (0.02 * np.linspace(0.5, 1.5, 10)) ** 2)
                                        * wl * wl * (dur / 2 + np.sin(2 * wl * dur) / (4 * wl)))
            # Seal friction work (geometry.yaml's model) at the true velocities, finely sampled.
            tf = np.linspace(0.0, dur, 20001)
            vf = 0.02 * wl * np.cos(wl * tf)[:, None] * np.linspace(0.5, 1.5, 10)
            friction = trapezoid(analysis.belt_friction(geom, vf) * vf, tf, axis=0)
            answers[c.label] = {
                'start_s': start, 'period_s': c.period_s,
                'amplitudes_m': np.asarray(c.amplitudes_m, dtype=float),
                # Fig. 6 normalizes by the mean step period (heel strike to heel strike).
                'lag_pct': 100 * c.period_s * np.asarray(c.lag_frac, dtype=float) / np.mean(
                    np.diff(start + c.period_s * (np.arange(c.cycles) - c.lag_frac))),
                'work_pam': exact(np.r_[np.full(6, c.power_pam), np.zeros(4)]),
                'work_pogo': exact(np.r_[np.zeros(6), np.full(4, c.power_pogo)]),
                'friction_pam': float(friction[:6].sum()),
                'friction_pogo': float(friction[6:].sum()),
            }
    return answers


def three_conditions(rng: np.random.Generator, base: float, d_beat: float) -> list[Cond]:
    n = 14
    return [
        Cond('B', n, 1.0, base * (1 + 0.03 * rng.standard_normal(n)), np.full(n, 0.15),
             power_pam=-40.0),
        Cond('C', n, 1.0, 1.2 * base * (1 + 0.03 * rng.standard_normal(n)), np.full(n, 0.05),
             power_pam=200.0, replaying=True, phase_error=0.02, taught_period_s=1.05,
             sync=True, ref_scale=0.8, ref_lead_frac=0.05),
        Cond('D', n, 1.1, base * (1 + d_beat * np.sin(2 * np.pi * np.arange(n) / 7)),
             0.05 + 0.09 * np.arange(n), power_pam=10.0, power_pogo=-20.0, replaying=True,
             taught_period_s=1.0),
    ]


@pytest.fixture(scope='module')
def subjects(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[Path], dict]:
    root = tmp_path_factory.mktemp('sessions')
    rng = np.random.default_rng(11)
    bags, answers = [], {}
    for i, (name, base, beat) in enumerate([('SCI1', 0.018, 0.35), ('SCI2', 0.024, 0.25),
                                            ('UNI1', 0.030, 0.30)]):
        p = root / name
        answers[name] = write_session(p, name, three_conditions(rng, base, beat),
                                      rate_hz=200.0 if i == 0 else 100.0)
        bags.append(p)
    return bags, answers


@pytest.fixture(scope='module')
def report(subjects: tuple, tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, Path]:
    out = tmp_path_factory.mktemp('report') / 'r'
    return analysis.analyze(subjects[0], out, progress=False), out


def test_per_condition_measures_match_the_known_answers(report: tuple, subjects: tuple) -> None:
    rep, _ = report
    for subject, ans in subjects[1].items():
        conds = rep['subjects'][subject]['conditions']
        assert set(conds) == {'B', 'C', 'D'}
        for label, a in ans.items():
            n = conds[label]
            # B is not a replay: no phase estimate or replay timing, and the report says so.
            assert set(n['skipped']) == ({'phase_error', 'replay_timing'} if label == 'B'
                                         else set()), n['skipped']
            # Partial cycles at the condition's edges are dropped: 14 built, 12 complete.
            assert n['cycles'] == 12
            k = np.rint((np.asarray(n['cycle_start_s']) - a['start_s']) / a['period_s'])
            assert np.allclose(np.asarray(n['cycle_start_s']),
                               a['start_s'] + k * a['period_s'], atol=0.02)
            k = k.astype(int)
            amps = np.asarray(n['lateral_amplitude_per_cycle_m'])
            assert np.allclose(amps, a['amplitudes_m'][k[:-1]], rtol=0.03)
            amp = n['lateral_amplitude_m']
            assert amp['mean'] == pytest.approx(np.mean(a['amplitudes_m'][k[:-1]]), rel=0.01)
            assert amp['sd'] == pytest.approx(np.std(a['amplitudes_m'][k[:-1]], ddof=1),
                                              rel=0.2, abs=2e-4)
            lags = np.asarray(n['phase_lag_pct']['per_cycle'])
            assert np.max(np.abs(lags - a['lag_pct'][k])) < 1.5, (subject, label)
            # The paper's pressure-only work, and the work at the belt (seal friction off).
            assert n['work_pressure_only_j']['pam'] == pytest.approx(a['work_pam'], rel=0.02,
                                                                     abs=0.05)
            assert n['work_pressure_only_j']['pogo'] == pytest.approx(a['work_pogo'], rel=0.02,
                                                                      abs=0.05)
            assert a['friction_pam'] > 1.0 and a['friction_pogo'] > 0.5
            assert n['work_force'] == 'belt'
            assert n['work_j']['pam'] == pytest.approx(a['work_pam'] - a['friction_pam'],
                                                       rel=0.02, abs=0.1)
            assert n['work_j']['pogo'] == pytest.approx(a['work_pogo'] - a['friction_pogo'],
                                                        rel=0.02, abs=0.1)
        # Paper's Fig. 8 signs: B dissipates, C delivers power, each steadily (one direction).
        assert conds['B']['work_j']['pam'] < 0 < conds['C']['work_j']['pam']
        for label in 'BC':
            flow = conds[label]['power_flow']
            assert flow['reversals']['pam'] == 0 and flow['window_cycles'] >= 1
            assert len(flow['pam_window_work_j']) == (conds[label]['cycles']
                                                      // flow['window_cycles'])
        # D's lag keeps growing past 100 %, the beat of the paper's No-Synch condition.
        assert conds['D']['phase_lag_pct']['per_cycle'][-1] > 100.0
        gain = conds['C']['amplitude_gain']
        ratio = (conds['C']['lateral_amplitude_m']['mean'] /
                 conds['B']['lateral_amplitude_m']['mean'])
        assert gain['mean'] == pytest.approx(ratio) and gain['mean'] == pytest.approx(1.2, rel=0.05)
        assert conds['B']['amplitude_gain']['mean'] == pytest.approx(1.0, abs=0.01)
        perr = conds['C']['phase_error']
        assert perr['mean'] == pytest.approx(0.02, abs=1e-6) and perr['sd'] < 1e-6
        lag = conds['C']['replay_lag']          # T_rep against the walker's true phase
        assert lag['mean'] == pytest.approx(0.04, abs=1e-6) and lag['sd'] < 1e-6
        assert 'replay_lag' not in conds['B']
        assert 'replaying' in conds['B']['skipped']['phase_error']
        # The replay's timing from the gait-phase stream: C walked 1.0 s strides against a
        # 1.05 s teach (5 % quicker) with the timer 2 % ahead of its estimate, pelvis and feet
        # alike. In D the pelvis swayed 1.1 s cycles while the heel strikes came every
        # 1.1 (1 - 0.09) = 1.001 s (the lag grows 9 % a cycle): the walker's cadence is the
        # feet's, the pelvis's is kept beside it.
        timing = conds['C']['replay_timing']
        assert timing['taught_period_s'] == pytest.approx(1.05)
        assert timing['lead'] == pytest.approx(0.02, abs=1e-9)
        assert timing['replay_speed_hz'] == pytest.approx(1.0)
        assert timing['cadence_vs_taught'] == pytest.approx(1.05, rel=0.003)
        assert timing['lateral_cycle_vs_taught'] == pytest.approx(1.05, rel=0.003)
        assert timing['cadence_source'] == 'heel_strikes'
        d_timing = conds['D']['replay_timing']
        assert d_timing['cadence_vs_taught'] == pytest.approx(1 / 1.001, rel=0.003)
        assert d_timing['lateral_cycle_vs_taught'] == pytest.approx(1 / 1.1, rel=0.003)
        assert d_timing['lead'] is None      # e has no mean without sync
        assert 'replay_timing' not in conds['B']
        assert 'replaying' in conds['B']['skipped']['replay_timing']
        # The body against the replayed reference: C's reference is 0.8 of the body's motion and
        # 5 % of a cycle ahead of it, D's 1.1 of it in phase; B replays none.
        vs = conds['C']['lateral_vs_reference']
        assert vs['sd_ratio'] == pytest.approx(1 / 0.8, rel=0.02)
        assert vs['first_harmonic_ratio'] == pytest.approx(1 / 0.8, rel=0.02)
        assert vs['reference_lead'] == pytest.approx(0.05, abs=0.003)
        vs = conds['D']['lateral_vs_reference']
        assert vs['sd_ratio'] == pytest.approx(1 / 1.1, rel=1e-6)
        assert vs['reference_lead'] == pytest.approx(0.0, abs=0.003)
        assert conds['B']['lateral_vs_reference'] is None


def test_a_foot_placement_walkers_steps_are_reported_per_condition(tmp_path: Path) -> None:
    """The ground truth of a walker who balances by foot placement (walker.py, Lateral
    balance): per condition the stance foot's mean distance from the midline and the device
    stiffness they learned (mean, at the end), in report.json, conditions.csv and a figure. An
    impedance walker's NaN, and a writer's zeros, report none."""
    rng = np.random.default_rng(12)
    b, c, d = three_conditions(rng, 0.02, 0.3)
    conds = [replace(b, step_half_width_m=0.08), replace(c, step_half_width_m=0.05,
                                                          device_stiffness=(0.0, 1500.0)),
             replace(d, step_half_width_m=math.nan, device_stiffness=(math.nan, math.nan))]
    write_session(tmp_path / 'bag', 'S', conds, rate_hz=50.0,
                  topics={names.KINEMATIC_STATE, names.GROUND_TRUTH})
    rep = analysis.analyze([tmp_path / 'bag'], tmp_path / 'out', progress=False)
    got = {k: v.get('lateral_balance') for k, v in rep['subjects']['S']['conditions'].items()}
    assert got['B'] == {'step_half_width_m': pytest.approx(0.08),
                        'learned_device_stiffness_n_per_m': 0.0,
                        'learned_device_stiffness_end_n_per_m': 0.0}
    assert got['C']['step_half_width_m'] == pytest.approx(0.05)
    assert got['C']['learned_device_stiffness_n_per_m'] == pytest.approx(750.0, rel=0.02)
    assert got['C']['learned_device_stiffness_end_n_per_m'] == pytest.approx(1500.0, rel=0.02)
    assert got['D'] is None
    table = {r['condition']: r for r in
             csv.DictReader((tmp_path / 'out' / 'conditions.csv').read_text().splitlines())}
    assert float(table['C']['step_half_width_m']) == pytest.approx(0.05)
    assert float(table['C']['learned_device_stiffness_end_n_per_m']) == pytest.approx(1500,
                                                                         rel=0.02)
    assert table['D']['step_half_width_m'] == ''
    assert 'lateral_balance.png' in rep['files']


def test_t_test_of_amplitude_sd_across_subjects(report: tuple, subjects: tuple) -> None:
    rep, _ = report
    for pair in ('D_vs_B', 'D_vs_C'):
        t = rep['t_tests'][pair]
        assert t['n'] == 3 and sorted(t['subjects']) == ['SCI1', 'SCI2', 'UNI1']
        assert t['t'] > 0 and t['p_one_sided'] < 0.05
        lo = pair.split('_')[-1]
        sd_hi = [rep['subjects'][s]['conditions']['D']['lateral_amplitude_m']['sd']
                 for s in t['subjects']]
        sd_lo = [rep['subjects'][s]['conditions'][lo]['lateral_amplitude_m']['sd']
                 for s in t['subjects']]
        assert t['t'] == pytest.approx(analysis.paired_t_test(sd_hi, sd_lo)['t'])


def test_report_folder_has_json_csv_and_plots(report: tuple) -> None:
    rep, out = report
    on_disk = sorted(p.name for p in out.iterdir())
    assert on_disk == rep['files']
    assert 'lateral_balance.png' not in on_disk        # write_session's zeros: no feet
    for name in ('report.json', 'conditions.csv', 'fig3_mean_trajectories.png',
                 'fig4_lateral.png', 'fig5_amplitude.png', 'fig6_phase_lag.png',
                 'fig7_gain_vs_lag.png', 'fig8_work.png', 'phase_error.png',
                 'SCI2_C_cycles.csv', 'SCI2_C_lateral.csv', 'SCI2_C_work.csv',
                 'SCI2_B_mean_trajectory.csv'):
        assert name in on_disk, name
    assert json.loads((out / 'report.json').read_text()) == rep
    for png in out.glob('*.png'):
        assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n' and png.stat().st_size > 5000
    cycles = np.genfromtxt(out / 'SCI2_D_cycles.csv', delimiter=',', names=True)
    assert cycles['phase_lag_pct'][-1] > 100.0
    rows = (out / 'conditions.csv').read_text().splitlines()
    assert len(rows) == 1 + 9 and rows[0].startswith('subject,condition')
    table = {(r['subject'], r['condition']): r for r in csv.DictReader(rows)}
    assert float(table['SCI1', 'C']['replay_lag_sd']) < 1e-6
    assert float(table['SCI1', 'C']['phase_error_sd']) < 1e-6
    assert float(table['SCI1', 'C']['replay_lag_mean']) == pytest.approx(0.04, abs=1e-6)
    assert float(table['SCI1', 'C']['replay_lead']) == pytest.approx(0.02, abs=1e-6)
    assert float(table['SCI1', 'D']['cadence_vs_taught']) == pytest.approx(1 / 1.001, rel=0.003)
    assert table['SCI1', 'B']['cadence_vs_taught'] == table['SCI1', 'D']['replay_lead'] == ''
    assert float(table['SCI1', 'C']['lateral_sd_vs_reference']) == pytest.approx(1.25, rel=0.02)
    assert float(table['SCI1', 'C']['reference_lead_lateral']) == pytest.approx(0.05, abs=0.003)
    assert table['SCI1', 'B']['lateral_sd_vs_reference'] == ''
    mean = np.genfromtxt(out / 'SCI1_B_mean_trajectory.csv', delimiter=',', names=True)
    assert mean.size == analysis.MEAN_CYCLE_SAMPLES
    assert np.ptp(mean['y_mean_m']) == pytest.approx(
        2 * report[0]['subjects']['SCI1']['conditions']['B']['lateral_amplitude_m']['mean'],
        rel=0.05)
    text = analysis.format_summary(rep)
    assert 'SCI2:' in text and 'D_vs_B' in text and 'amplitude' in text


def test_missing_topic_is_skipped_or_a_clear_error(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    p = tmp_path / 'nofs'
    write_session(p, 'S', three_conditions(rng, 0.02, 0.3)[:1], rate_hz=100.0,
                  topics={names.KINEMATIC_STATE, names.CYLINDER_STATES})
    rep = analysis.analyze([p], tmp_path / 'out', progress=False)
    reasons = {s['measure']: s['reason'] for s in rep['skipped']}
    assert '/pam/footswitches' in reasons['phase_lag']
    assert rep['subjects']['S']['conditions']['B']['lateral_amplitude_m']['mean'] > 0
    with pytest.raises(AnalysisError, match=r"'phase_lag' needs topic /pam/footswitches"):
        analysis.analyze([p], tmp_path / 'out2', measures=['phase_lag'], progress=False)
    with pytest.raises(AnalysisError, match='exists and is not empty'):
        analysis.analyze([p], tmp_path / 'out', progress=False)
    empty = tmp_path / 'only_events'
    write_session(empty, 'S', three_conditions(rng, 0.02, 0.3)[:1], rate_hz=50.0, topics=set())
    with pytest.raises(AnalysisError, match='no measure can be computed.*/pam/kinematic_state'):
        analysis.analyze([empty], tmp_path / 'out3', progress=False)


def test_unrecovered_bag_gets_a_clear_error(tmp_path: Path) -> None:
    rng = np.random.default_rng(6)
    p = tmp_path / 'b'
    write_session(p, 'S', three_conditions(rng, 0.02, 0.3)[:1], rate_hz=50.0)
    (p / 'metadata.yaml').unlink()
    with pytest.raises(AnalysisError, match='recover'):
        analysis.analyze([p], tmp_path / 'out', progress=False)


def test_progress_bar_and_no_events_fallback(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    rng = np.random.default_rng(8)
    p = tmp_path / 'plain'
    conds = three_conditions(rng, 0.02, 0.3)[:1]
    write_session(p, 'S', conds, rate_hz=100.0,
                  topics={names.KINEMATIC_STATE, names.FOOTSWITCHES})
    # Drop the condition events: the whole bag becomes one segment named 'all'.
    stripped = tmp_path / 'stripped'
    with bag.BagWriter(stripped, custom_data={'subject': 'S'}) as w:
        reader = bag.BagReader(p)
        for t in reader.topics.values():
            if t.info.name != names.SESSION_EVENTS:
                w.add_topic(t.info)
        for m in reader.messages():
            if m.topic != names.SESSION_EVENTS:
                w.write(m.topic, m.data, m.log_time_ns)
    rep = analysis.analyze([stripped], tmp_path / 'out', progress=Progress(label='analyze'))
    assert list(rep['subjects']['S']['conditions']) == ['all']
    assert 'analyze [' in capsys.readouterr().err
    shutil.rmtree(tmp_path / 'out')


def test_two_bags_of_one_subject_keep_both_repeats(tmp_path: Path) -> None:
    rng = np.random.default_rng(9)
    bags = []
    for i in range(2):
        p = tmp_path / f'part{i}'
        write_session(p, 'SCI3', three_conditions(rng, 0.02, 0.3)[:1], rate_hz=50.0,
                      topics={names.KINEMATIC_STATE})
        bags.append(p)
    rep = analysis.analyze(bags, tmp_path / 'out', progress=False, plots=False)
    conds = rep['subjects']['SCI3']['conditions']
    assert set(conds) == {'B', 'B#2'}
    assert rep['subjects']['SCI3']['bags'] == [str(b) for b in bags]
    assert all(c['lateral_amplitude_m']['n'] == 12 for c in conds.values())


def test_without_footswitches_the_cadence_is_read_from_the_lateral_cycles(tmp_path: Path) -> None:
    """A rig that records no footswitches still gets the replay's timing: the walker's cadence
    from the pelvis's lateral cycles, and the report says that is where it came from."""
    rng = np.random.default_rng(12)
    path = tmp_path / 'nofs'
    write_session(path, 'S', three_conditions(rng, 0.02, 0.3), rate_hz=50.0,
                  topics={names.KINEMATIC_STATE, names.GAIT_PHASE})
    conds = analysis.analyze([path], tmp_path / 'r', progress=False)['subjects']['S']['conditions']
    for label, expected in (('C', 1.05), ('D', 1 / 1.1)):
        timing = conds[label]['replay_timing']
        assert timing['cadence_source'] == 'lateral_cycles'
        assert timing['cadence_vs_taught'] == pytest.approx(expected, rel=0.005)
        assert timing['cadence_vs_taught'] == timing['lateral_cycle_vs_taught']


def test_a_session_recorded_before_a_ground_truth_field_still_analyses(tmp_path: Path) -> None:
    """A bag whose GroundTruth schema predates ``walker_effort`` and ``trainer_share`` (sessions
    recorded before the walker's effort was published) is read with its own schema: the analysis computes what it
    can and reports no effort, rather than failing or inventing one."""
    from pam_pogo_core.bag.reader import typestore_from_definitions
    rng = np.random.default_rng(10)
    new = tmp_path / 'new'
    write_session(new, 'S', three_conditions(rng, 0.02, 0.3)[:1], rate_hz=50.0,
                  topics={names.KINEMATIC_STATE, names.GROUND_TRUTH, names.GAIT_PHASE})
    reader = bag.BagReader(new)
    gt_type = reader.topics[names.GROUND_TRUTH].info.type
    new_def = reader.topics[names.GROUND_TRUTH].info.msgdef
    added = ('walker_effort', 'trainer_share', 'step_half_width_m',
             'learned_device_stiffness_n_per_m')
    old_def = '\n'.join(line for line in new_def.splitlines()
                        if not any(name in line for name in added))
    assert old_def != new_def
    new_store, old_store = reader.typestore(), typestore_from_definitions({gt_type: old_def})
    old_cls = old_store.types[gt_type]
    old = tmp_path / 'old'
    with bag.BagWriter(old, custom_data={'subject': 'S'}) as w:
        for t in reader.topics.values():
            info = t.info
            if info.name == names.GROUND_TRUTH:
                info = replace(info, msgdef=old_def,
                               type_hash=str(old_store.hash_rihs01(gt_type)))
            w.add_topic(info)
        for m in reader.messages():
            data = m.data
            if m.topic == names.GROUND_TRUTH:
                msg = new_store.deserialize_cdr(data, gt_type)
                fields = {f: getattr(msg, f) for f in old_cls.__dataclass_fields__
                          if f != '__msgtype__'}
                data = bytes(old_store.serialize_cdr(old_cls(**fields), gt_type))
            w.write(m.topic, data, m.log_time_ns)
    reports = {name: analysis.analyze([p], tmp_path / f'out_{name}', progress=False, plots=False)
               for name, p in (('new', new), ('old', old))}
    conds = {k: r['subjects']['S']['conditions'] for k, r in reports.items()}
    assert set(conds['old']) == set(conds['new'])
    label = next(iter(conds['new']))
    # write_session leaves the field at its default (zeros); the old bag has none.
    assert conds['new'][label]['walker_effort'] == {'pelvis': 0.0, 'left_leg': 0.0,
                                                    'right_leg': 0.0}
    assert conds['new'][label]['trainer_share'] == {'pelvis': 0.0, 'left_leg': 0.0,
                                                    'right_leg': 0.0}
    assert 'walker_effort' not in conds['old'][label]
    assert 'trainer_share' not in conds['old'][label]
    assert 'lateral_balance' not in conds['old'][label]
    assert conds['old'][label]['lateral_amplitude_m'] == conds['new'][label]['lateral_amplitude_m']


def test_a_refused_teach_is_its_own_segment_and_the_attempt_that_counted_keeps_the_label() -> None:
    """A condition_refused event (protocol: E's leg teach refused and taught again) labels the
    condition it follows ``<label>-refused``; the repeat that taught keeps the plain label."""
    from pam_pogo_core.analysis.session import Event, Series, Session, condition_segments
    t = np.arange(0.0, 40.0, 0.5)
    ev = [Event(1.0, 'condition_start', 'B', ''), Event(9.0, 'condition_end', 'B', ''),
          Event(10.0, 'condition_start', 'E', ''), Event(18.0, 'condition_end', 'E', ''),
          Event(18.0, 'condition_refused', 'E', '{"reason": "teach too irregular"}'),
          Event(20.0, 'condition_start', 'E', ''), Event(28.0, 'condition_end', 'E', ''),
          Event(29.0, 'condition_start', 'F', ''), Event(35.0, 'condition_end', 'F', '')]
    s = Session(Path('x'), 'S', {}, {'/x'}, series={'/x': Series(t, {})}, events=ev)
    got = [(g.label, g.start_s, g.end_s) for g in condition_segments(s)]
    assert got == [('B', 1.0, 9.0), ('E-refused', 10.0, 18.0), ('E', 20.0, 28.0),
                   ('F', 29.0, 35.0)]
    # Without the event a repeat is E#2, as before.
    s.events = [e for e in ev if e.kind != 'condition_refused']
    assert [g.label for g in condition_segments(s)] == ['B', 'E', 'E#2', 'F']


def test_the_summary_lines_up_a_subjects_columns_whatever_its_labels() -> None:
    """format_summary pads each subject's labels to its longest (at least 4): the duration
    column of an ``E-refused`` line is where its subject's other lines have it, and a subject
    with short labels keeps the 4-character column."""
    def cond(duration_s: float) -> dict:
        return {'duration_s': duration_s, 'cycles': 9, 'work_j': {'pam': 1.0, 'pogo': 2.0}}
    report = {'subjects': {
        'SCI1': {'conditions': {'B': cond(30.0), 'E-refused': cond(12.0), 'E': cond(12.0)}},
        'UNI1': {'conditions': {'B': cond(30.0), 'F': cond(10.0)}}}}
    lines = analysis.format_summary(report).splitlines()
    assert lines[0] == 'SCI1:' and lines[4] == 'UNI1:'
    durations = [line.index(' s | ') for line in lines if ' cycles' in line]
    assert durations[:3] == [durations[0]] * 3
    assert durations[3:] == [durations[3]] * 2 and durations[3] == durations[0] - 5
    assert lines[1].startswith('  B         ') and lines[5].startswith('  B      30.0 s')
