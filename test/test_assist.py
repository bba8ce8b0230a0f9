"""Assistance only as needed (pam_pogo_core.assist): phase-scheduled gains, the assist-as-needed
update, the replay manager's cycle-boundary rules and the controller's use of the multipliers.

ROS-free and fast, except the last test: a short lockstep run of the workcell (in process) with
adaptive assistance on a walker whose strength fades.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from pam_pogo_core import assist, phase
from pam_pogo_core.errors import ConfigError
from pam_pogo_core.geometry import N_TASK, TASK_AXIS_NAMES, load_geometry
from pam_pogo_core.replay import ModeRequest, ReplayManager, ShapingLimits
from test_phase import pattern, synthetic_walk

Y = TASK_AXIS_NAMES.index('y')
ROT = TASK_AXIS_NAMES.index('rotation')


# ------------------------------------------------------------------ schedules
def _schedule(phases, y, *, origin='reference', d=None):
    data = {'phases': phases, 'p': {'y': y}, 'origin': origin}
    if d is not None:
        data['d'] = {'y': d}
    return assist.schedule_from_mapping('s', data, 'test')


def _at(s: assist.GainSchedule, phi: float) -> tuple[np.ndarray, np.ndarray]:
    p, d = np.empty(N_TASK), np.empty(N_TASK)
    s.evaluate(phi, p, d)
    return p, d


def test_schedule_interpolates_linearly_and_periodically():
    s = _schedule([0.1, 0.4, 0.7], [1.0, 2.0, 0.5])
    for phi, want in [(0.1, 1.0), (0.4, 2.0), (0.7, 0.5), (0.25, 1.5), (0.55, 1.25),
                      # across the cycle end: 0.7 -> 1.1 (the first breakpoint, next cycle)
                      (0.9, 0.75), (0.05, 0.5 + 0.5 * (0.35 / 0.4)), (1.25, 1.5), (-0.75, 1.5)]:
        p, d = _at(s, phi)
        assert p[Y] == pytest.approx(want), phi
        assert d[Y] == pytest.approx(want), phi          # D follows P unless given
        assert np.all(np.delete(p, Y) == 1.0)            # axes not named keep 1
    # Continuous at the seam.
    assert _at(s, 0.1 - 1e-9)[0][Y] == pytest.approx(_at(s, 0.1)[0][Y], abs=1e-6)
    s2 = _schedule([0.0, 0.5], [2.0, 1.0], d=[1.0, 3.0])
    p, d = _at(s2, 0.25)
    assert p[Y] == pytest.approx(1.5) and d[Y] == pytest.approx(2.0)
    one = assist.GainSchedule.constant()
    assert np.all(_at(one, 0.37)[0] == 1.0) and one.peak == 1.0


@pytest.mark.parametrize('data, key', [
    ({'phases': [0.5, 0.2], 'p': {'y': [1, 1]}}, 'phases must increase'),
    ({'phases': [0.0, 1.0], 'p': {'y': [1, 1]}}, 'phases must increase'),
    ({'phases': [0.0, 0.5], 'p': {'y': [1, -1]}}, 'p multipliers'),
    ({'phases': [0.0, 0.5], 'p': {'y': [1, 1, 1]}}, '3 multipliers for 2 phases'),
    ({'phases': [0.0, 0.5], 'p': {'sideways': [1, 1]}}, "unknown axis 'sideways'"),
    ({'phases': [0.0, 0.5], 'p': {'y': [1, float('nan')]}}, 'p multipliers'),
    ({'p': {'y': [1]}}, "missing key 'phases'"),
    ({'phases': [0.0], 'origin': 'toe_off'}, 'origin must be one of'),
    ({'phases': [0.0], 'gains': {}}, "unknown keys ['gains']"),
])
def test_bad_schedules_are_refused_naming_the_key(data, key):
    with pytest.raises(ConfigError) as exc:
        assist.schedule_from_mapping('bad', data, 'file.yaml: schedules.bad')
    assert key in str(exc.value) and 'schedules.bad' in str(exc.value)


def test_shipped_schedules_load():
    table = assist.load_schedules('gain_schedules.yaml')
    assert {'constant', 'lateral_support_in_swing', 'rotation_at_heel_strike'} <= set(table)
    lat = table['lateral_support_in_swing']
    assert lat.origin == 'right_heel_strike'
    # Stiffer laterally in mid-swing (0.3: left leg, 0.8: right leg) than in double support.
    assert _at(lat, 0.3)[0][Y] > 1.0 > _at(lat, 0.05)[0][Y]
    assert _at(lat, 0.8)[0][Y] > 1.0 > _at(lat, 0.55)[0][Y]
    rot = table['rotation_at_heel_strike']
    assert _at(rot, 0.0)[0][ROT] > _at(rot, 0.25)[0][ROT]
    assert _at(rot, 0.5)[0][ROT] > _at(rot, 0.75)[0][ROT]


# ------------------------------------------------------------------ assist-as-needed update
def _aan(**kw) -> assist.AssistAsNeeded:
    a = assist.AssistAsNeeded(assist.AssistSettings(**kw))
    a.mode = 'adaptive'
    a.set_axes(np.full(N_TASK, 0.01), np.ones(N_TASK, dtype=bool))
    return a


def _cycle(a: assist.AssistAsNeeded, rel_error: float, n: int = 50) -> assist.CycleReport:
    """One cycle whose relative error on every axis has RMS ``rel_error``."""
    ref = np.zeros(N_TASK)
    for i in range(n):
        a.accumulate(np.full(N_TASK, 0.01 * rel_error * (1 if i % 2 else -1)), ref)
    return a.end_cycle()


def test_assist_rises_with_error_and_forgets_without():
    a = _aan(forgetting=0.8, error_gain=2.0, error_tolerance=0.05, initial_level=1.0,
             max_level=5.0)
    adapting = np.array(a.settings.axes)
    rep = _cycle(a, 0.3)
    assert rep.error[adapting] == pytest.approx(0.3)
    # a1 = f a0 + g (e - e_tol) = 0.8 + 2 * 0.25
    assert a.level[adapting] == pytest.approx(1.3)
    assert np.all(a.level[~adapting] == 1.0)            # x and z keep a_0
    for _ in range(60):
        _cycle(a, 0.3)
    assert a.level[adapting] == pytest.approx(2.0 * 0.25 / 0.2, rel=1e-6)   # g e / (1 - f)
    # Within the tolerance: pure forgetting, f^n.
    before = a.level[Y]
    for _ in range(5):
        _cycle(a, 0.04)
    assert a.level[Y] == pytest.approx(before * 0.8 ** 5)


def test_assist_saturates_resets_and_fixed_does_not_move():
    a = _aan(forgetting=0.9, error_gain=10.0, error_tolerance=0.0, initial_level=1.0,
             max_level=1.7, min_level=0.2)
    for _ in range(5):
        _cycle(a, 1.0)
    assert a.level[Y] == pytest.approx(1.7)             # saturates at the maximum
    for _ in range(100):
        _cycle(a, 0.0)
    assert a.level[Y] == pytest.approx(0.2)             # and at the minimum
    a.reset()
    assert np.all(a.level == 1.0) and a.cycles == 0
    a.mode = 'fixed'
    rep = _cycle(a, 0.5)
    assert rep.pattern_error == pytest.approx(0.5) and np.all(a.level == 1.0)
    # A cycle with no samples changes nothing.
    a.mode = 'adaptive'
    a.end_cycle()
    assert np.all(a.level == 1.0)


@pytest.mark.parametrize('kw, key', [
    (dict(forgetting=0.0), 'assist_forgetting'), (dict(forgetting=1.5), 'assist_forgetting'),
    (dict(error_gain=-1.0), 'assist_error_gain'),
    (dict(error_tolerance=float('nan')), 'assist_error_tolerance'),
    (dict(initial_level=3.0, max_level=2.0), 'assist levels'),
    (dict(axes=(False,) * N_TASK), 'assist_axes'),
])
def test_bad_assist_settings_are_refused(kw, key):
    with pytest.raises(ConfigError, match=key):
        assist.AssistSettings(**kw)


# ------------------------------------------------------------------ the replay manager
HEEL = 0.3


def _manager(**limits) -> tuple[ReplayManager, list]:
    n = 500
    T = np.arange(n) / n
    mean = phase.MeanTrajectory.from_positions(pattern(T), 1.0, heel_strike_phase=HEEL)
    planned = phase.MeanTrajectory.from_positions(pattern(T), 1.0)
    states: list = []
    m = ReplayManager(load_geometry(), phase.ReplaySettings(), phase.TeachConfig(),
                      teach_max_samples=1000, limits=ShapingLimits(check_workspace=False,
                                                                   **limits),
                      schedules=assist.load_schedules('gain_schedules.yaml'),
                      assist_settings=assist.AssistSettings(),
                      on_assist=lambda st: states.append((st.cycle, st.schedule.name,
                                                          st.assist, st.level.copy())))
    m.install(mean)
    m.on_safety(True)
    m._planned = planned
    return m, states


_WALK = synthetic_walk(40.0, cadence_hz=1.0, cv=0.0, seed=0)


def _walk(m: ReplayManager, seconds: float, k0: int = 0) -> tuple[int, list]:
    """Feed a synthetic walker (1 Hz, the reference's pattern) from its step ``k0`` on, one
    walk continued across calls; return the next step and the (T_rep, gain_scale_p) of every
    reference."""
    _, pos, vel, _, _ = _WALK
    out = []
    k1 = k0 + int(round(seconds / 0.002))
    for k in range(k0, k1):
        m.step(k, k * 0.002, pos[k], vel[k], True)
        out.append((m.out.replay_time, m.out.gain_scale_p.copy()))
    return k1, out


def test_schedule_switches_only_at_a_cycle_boundary():
    m, states = _manager()
    ok, msg = m.set_mode(ModeRequest(mode='replay', gain_schedule='lateral_support_in_swing'))
    assert ok, msg
    assert states[-1][:2] == (0, 'lateral_support_in_swing')
    k, refs = _walk(m, 3.3)                              # a third into a cycle
    lat = m.schedules['lateral_support_in_swing']
    # The reference's multiplier is the schedule at T_rep measured from the heel strike.
    for t_rep, gp in refs[-200::37]:
        assert gp[Y] == pytest.approx(_at(lat, t_rep - HEEL)[0][Y])
    # Requested mid-cycle: the old one stays in force until T_rep wraps.
    ok, msg = m.set_mode(ModeRequest(mode='replay', gain_schedule='rotation_at_heel_strike'))
    assert ok and 'from the next cycle' in msg, msg
    assert m.schedule.name == 'lateral_support_in_swing'
    assert m.schedule_requested.name == 'rotation_at_heel_strike'
    t0 = m.out.replay_time
    k, refs = _walk(m, 1.2, k)
    wrap = next(i for i in range(1, len(refs)) if refs[i][0] < refs[i - 1][0] - 0.5)
    rot = m.schedules['rotation_at_heel_strike']
    for t_rep, gp in refs[:wrap]:
        assert gp[ROT] == 1.0 and gp[Y] == pytest.approx(_at(lat, t_rep - HEEL)[0][Y])
    for t_rep, gp in refs[wrap:]:
        assert gp[Y] == 1.0 and gp[ROT] == pytest.approx(_at(rot, t_rep - HEEL)[0][ROT])
    assert t0 > 0.0 and m.schedule.name == 'rotation_at_heel_strike'
    assert states[-1][1] == 'rotation_at_heel_strike'


def test_refused_schedules_leave_the_old_one_in_force():
    m, states = _manager(max_gain_scale=2.5)
    assert m.set_mode(ModeRequest(mode='replay', gain_schedule='rotation_at_heel_strike'))[0]
    _walk(m, 1.5)
    n = len(states)
    for req, why in [
        (dict(gain_schedule='wobbly'), "unknown gain_schedule 'wobbly'"),
        (dict(assist='eager'), "unknown assist 'eager'"),
        # 1.5 x the gains at heel strike times a level up to 2.0 = 3.0 > 2.5
        (dict(gain_schedule='lateral_support_in_swing', assist='adaptive'),
         'above max_gain_scale 2.5'),
    ]:
        ok, msg = m.set_mode(ModeRequest(mode='replay', **req))
        assert not ok and why in msg, msg
        assert m.schedule.name == 'rotation_at_heel_strike'
        assert m.schedule_requested.name == 'rotation_at_heel_strike'
        assert m.mode == 'replay' and len(states) == n
    # A schedule timed from the heel strike needs a reference that knows it.
    m.set_mode(ModeRequest(mode='backdrive'))
    m.install(m._planned)
    ok, msg = m.set_mode(ModeRequest(mode='replay', gain_schedule='lateral_support_in_swing'))
    assert not ok and 'right heel strike' in msg
    assert m.set_mode(ModeRequest(mode='replay'))[0]


def test_adaptive_level_reaches_the_reference_and_resets_on_vent():
    m, states = _manager()
    # The synthetic walker is exactly on the pattern: only forgetting acts.
    assert m.set_mode(ModeRequest(mode='replay', assist='adaptive'))[0]
    _walk(m, 6.0, 0)
    levels = [s[3][Y] for s in states]
    assert levels[0] == 1.0 and levels[-1] < 0.9 ** 3
    assert np.all(np.diff(levels) <= 1e-12)
    assert all(s[2] == 'adaptive' for s in states)
    m.on_safety(False, 'test vent')
    assert np.all(m.assist.level == 1.0) and m.assist.cycles == 0
    m.on_safety(True)
    assert m.set_mode(ModeRequest(mode='replay', assist='adaptive'))[0]
    assert states[-1][0] == 0 and states[-1][3][Y] == 1.0
    # adaptive -> fixed takes effect at the boundary, back at a_0.
    k, _ = _walk(m, 3.0, 4000)
    assert m.assist.level[Y] < 1.0
    assert m.set_mode(ModeRequest(mode='replay', assist='fixed'))[0]
    assert m.assist.mode == 'adaptive'
    _walk(m, 1.5, k)
    assert m.assist.mode == 'fixed' and np.all(m.assist.level == 1.0)


def test_an_unknown_footswitch_phase_is_not_counted_as_error():
    """The footswitch estimator knows no phase before its first strides: those steps are no
    shape error (they would read the walker against phase 0 and raise the level)."""
    m, states = _manager()
    assert m.set_mode(ModeRequest(mode='replay', assist='adaptive', estimator='footswitch'))[0]
    _, pos, vel, _, right = _WALK
    for k in range(3000):
        m.add_footswitch(k, k * 0.002, bool(right[k]))
        m.step(k, k * 0.002, pos[k], vel[k], True)
    levels = [st[3][Y] for st in states]
    assert levels[0] == 1.0 and max(levels) <= 1.0 and levels[-1] < 1.0


def test_the_anchored_estimator_needs_a_heel_strike_and_reports_its_phase():
    """SetMode estimator "anchored": refused (nothing changed) on a reference without a
    heel-strike phase; replaying, GaitPhase's T_est is the heel-anchored phase."""
    m, _ = _manager()
    n = 500
    m.install(phase.MeanTrajectory.from_positions(pattern(np.arange(n) / n), 1.0))
    ok, why = m.set_mode(ModeRequest(mode='replay', estimator='anchored'))
    assert not ok and 'anchored estimator needs' in why and 'heel-strike phase' in why
    assert m.mode == 'backdrive'
    m, _ = _manager()
    assert m.set_mode(ModeRequest(mode='replay', estimator='anchored'))[0]
    _, pos, vel, truth, right = _WALK
    for k in range(3000):
        m.add_footswitch(k, k * 0.002, bool(right[k]))
        m.step(k, k * 0.002, pos[k], vel[k], True)
    eng = m.engine
    assert m.out.estimator == 'anchored' and eng.anchor.strikes >= 4
    assert m.out.t_est == eng.anchor.phase(2999 * 0.002, eng.t_est)
    assert abs(phase.timing_error(m.out.t_est, truth[2999])) < 0.02
    # The plant restarts (its steps and clock from 0): the old clock's strikes are forgotten,
    # the footswitch baseline's too (its phase is unknown again, not run from a future edge).
    assert eng.footswitch.edges >= 4 and math.isfinite(eng.footswitch.phase(0.0))
    m.step(0, 0.0, pos[0], vel[0], True)
    assert eng.anchor.strikes == 0 and m.out.t_est == eng.t_est
    assert eng.footswitch.edges == 0 and math.isnan(eng.footswitch.phase(0.0))


def test_run_time_settings_keep_the_ceiling_and_reset_what_does_not_adapt():
    m, states = _manager()
    assert m.set_mode(ModeRequest(mode='replay', assist='adaptive',
                                  gain_schedule='lateral_support_in_swing'))[0]
    _walk(m, 2.5, 0)
    s = m.assist.settings
    why = m.assist_limits_problem(ShapingLimits(max_gain_scale=2.5), s)
    assert 'above max_gain_scale 2.5' in why
    assert m.assist_limits_problem(ShapingLimits(max_gain_scale=3.0), s) == ''
    higher = assist.AssistSettings(max_level=2.5)
    assert 'above max_gain_scale 3' in m.assist_limits_problem(m.limits, higher)
    # An axis that stops adapting takes a_0; the others keep their level.
    y_level = m.assist.level[Y]
    assert y_level < 1.0
    axes = list(s.axes)
    axes[ROT] = False
    m.assist.replace_settings(assist.AssistSettings(axes=tuple(axes), initial_level=0.8))
    assert m.assist.level[ROT] == 0.8 and m.assist.level[Y] == y_level
    m.assist.mode = 'fixed'
    m.assist.replace_settings(assist.AssistSettings(initial_level=0.7))
    assert np.all(m.assist.level == 0.7)


# ------------------------------------------------------------------ the controller
def test_controller_scales_its_gains_by_the_reference_and_clips():
    from pam_pogo_core.control import Controller, Reference
    geom = load_geometry()
    ctl = Controller(geom, max_gain_scale=2.0, engage_ramp_s=0.0)   # PD at once
    x = np.zeros(N_TASK)
    xd = np.zeros(N_TASK)
    xd[Y] = 0.01
    xd[ROT] = 0.05
    jac = np.zeros((10, N_TASK))

    def pd(scale_p, scale_d=None):
        ref = Reference(1, True, False, xd, np.zeros(N_TASK),
                        None if scale_p is None else np.asarray(scale_p, dtype=float),
                        None if scale_p is None else np.asarray(
                            scale_d if scale_d is not None else scale_p, dtype=float))
        out = ctl.step(step=1, armed=True, kinematics_valid=True, vented=False, position=x,
                       velocity=np.zeros(N_TASK), length_jacobian=jac,
                       cylinder_length=np.full(10, 0.3), cylinder_velocity=np.zeros(10),
                       force_measured=np.zeros(10), pressure_a=np.full(10, 2e5),
                       pressure_b=np.full(10, 2e5), supply_pa=geom.supply_pressure_pa,
                       reference=ref)
        return out.task_force_desired.copy()

    base = pd(None)
    assert base[Y] == pytest.approx(ctl.gains_p[Y] * 0.01)
    ones = pd(np.ones(N_TASK))
    np.testing.assert_allclose(ones, base)
    s = np.ones(N_TASK)
    s[Y] = 1.5
    s[ROT] = 0.0
    f = pd(s)
    assert f[Y] == pytest.approx(1.5 * base[Y]) and f[ROT] == 0.0
    s[Y] = 7.0                                           # above the ceiling: 2.0
    s[ROT] = -3.0                                        # negative: 0
    f = pd(s)
    assert f[Y] == pytest.approx(2.0 * base[Y]) and f[ROT] == 0.0
    s[Y] = math.nan
    assert pd(s)[Y] == 0.0


# ------------------------------------------------------------------ a lockstep run
@pytest.mark.slow
def test_adaptive_level_rises_as_a_walker_fatigues(tmp_path):
    """The workcell in process (lockstep, graph.yaml's parameters): SCI2 taught with trainers,
    then synchronized replay with adaptive assistance; after 20 s the walker's strength fades
    to 40 % over 20 s and stays there. The level settles below a_0 while they walk on their own
    strength and rises as it fades."""
    from pam_pogo_control.assist_study import AssistRunOptions, run_assist
    scenario = tmp_path / 'fatigue.yaml'
    scenario.write_text('fatigue: {start_s: 0.0, fade_s: 20.0, hold_s: 60.0, recover_s: 0.0, '
                        'strength_ratio: 0.4}\n', encoding='utf-8')
    r = run_assist(AssistRunOptions('subjects/SCI2.yaml', assist='adaptive', teach_s=15.0,
                                    settle_s=20.0, scenario=str(scenario), replay_s=35.0))
    before = r.mean_level[r.window(12.0, 20.0)].mean()
    end = r.mean_level[r.window(45.0, 56.0)].mean()
    print(f'adaptive level before fatigue {before:.2f}, at 40 % strength {end:.2f}; '
          f'shape error {r.pattern_error[r.window(12.0, 20.0)].mean():.3f} -> '
          f'{r.pattern_error[r.window(45.0, 56.0)].mean():.3f}')
    assert before < 0.95                       # walking on their own strength: less than a_0
    assert end > 1.5 * before
    assert np.all(np.diff(r.strength) <= 1e-9)   # the strength only faded
    assert r.schedule and set(r.schedule) == {'constant'}


@pytest.mark.slow
def test_a_protocol_with_assistance_records_and_analyses_it(tmp_path):
    """``pam-pogo protocol --assist adaptive --gain-schedule ... --scenario ...`` in process: every
    replay runs with them, the bag carries /pam/assist with the schedule's table, and the
    analysis writes the level and the work per cycle (CSV, report, figure)."""
    from rosbags.highlevel import AnyReader

    from pam_pogo_control.inprocess import InProcessRecorder, run_protocol_inprocess
    from pam_pogo_control.protocol import ProtocolOptions
    from pam_pogo_core import analysis
    durations = {'A': 0.5, 'B': 8.0, 'C': 6.0, 'D': 1.0, 'E': 7.0, 'F': 4.0}
    opts = ProtocolOptions(subject='SCI2', durations=durations, settle_s=0.5, seed=2,
                           order_seed=3, out=tmp_path / 's', engine='inprocess',
                           assist='adaptive', gain_schedule='lateral_support_in_swing',
                           node_params={'plant': {'walker.scenario_file': 'scenarios/trip.yaml'}})
    session = run_protocol_inprocess(opts, progress=False,
                                     topics=InProcessRecorder.ANALYSIS_TOPICS)
    import json
    meta = json.loads((session / 'protocol.json').read_text())
    assert meta['assist'] == 'adaptive' and meta['gain_schedule'] == 'lateral_support_in_swing'
    assert meta['walker_scenario'] == 'scenarios/trip.yaml'
    with AnyReader([session / 'bag']) as reader:
        conns = [c for c in reader.connections if c.topic == '/pam/assist']
        msgs = [reader.deserialize(raw, c.msgtype)
                for c, _, raw in reader.messages(connections=conns)]
    assert len(msgs) >= 6
    assert {m.assist for m in msgs} == {'adaptive'}
    assert {m.gain_schedule for m in msgs} == {'lateral_support_in_swing'}
    table = assist.load_schedules('gain_schedules.yaml')['lateral_support_in_swing']
    np.testing.assert_allclose(msgs[-1].schedule_p, table.p.ravel())
    np.testing.assert_allclose(msgs[-1].schedule_phases, table.phases)
    # Every replay condition starts at cycle 0 with a_0 (another replay: sync, legs, reference;
    # E after the vent that straps POGO on).
    starts = [m for m in msgs if m.cycle == 0]
    assert len(starts) >= 4 and msgs[0].cycle == 0
    assert all(np.all(np.array(m.level) == 1.0) and m.samples == 0 for m in starts)
    report = analysis.analyze([session / 'bag'], tmp_path / 'report', progress=False)
    conds = report['subjects']['SCI2']['conditions']
    c = conds['C']['assist']
    assert c['modes'] == ['adaptive'] and c['schedules'] == ['lateral_support_in_swing']
    assert c['cycles'] >= 3 and 0.0 < c['level_mean'] <= 2.0
    assert 'work_per_cycle_j' in c
    assert 'assist' not in conds['B']          # no replay, no assistance
    out = tmp_path / 'report'
    assert (out / 'assist_SCI2.png').is_file()
    rows = (out / 'SCI2_C_assist.csv').read_text().splitlines()
    assert rows[0] == 'cycle_start_s,level,pattern_error,work_pam_j,work_pogo_j'
    assert len(rows) == c['cycles'] + 1
