"""Issue 7: the whole Table IV protocol: through the real multi-process graph (short conditions:
the session, its bag, Ctrl-C) and at the quick protocol's length in process (the paper's
findings; the in-process runner is the graph's nodes' logic, test_protocol_determinism.py)."""
import json
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import _next_domain
from pam_pogo_control.protocol import (ModeRefused, ProtocolError, ProtocolOptions,
                                       ProtocolScript, trainer_at_pelvis, trainer_need)
from pam_pogo_core.replay import TEACH_KEPT
from pam_pogo_core import analysis


ROOT = Path(__file__).resolve().parents[1]


def _protocol(out: Path, *args: str) -> tuple[Path, str, dict]:
    """``pam-pogo protocol`` for SCI2 into ``out``: (out, its stdout, the report's conditions)."""
    proc = subprocess.run(
        [str(ROOT / 'pam-pogo'), 'protocol', '--quick', '--subject', 'SCI2', '--out', str(out),
         '--order-seed', '3', *args], capture_output=True, text=True, timeout=1800)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    report = json.loads((out / 'report' / 'report.json').read_text())
    return out, proc.stdout, report['subjects']['SCI2']['conditions']


@pytest.fixture(scope='module')
def session(tmp_path_factory):
    """The protocol through the multi-process graph over DDS, short conditions (the two
    teaches, B and E, as long as a mean trajectory needs): the session it records and the
    analysis of its bag."""
    return _protocol(tmp_path_factory.mktemp('protocol') / 'SCI2',
                     '--duration', 'A=2,B=8,C=5,D=5,E=8,F=5',
                     '--domain-id', str(_next_domain()))


@pytest.fixture(scope='module')
def findings(tmp_path_factory):
    """The quick protocol's conditions at the length the paper's findings need, in process
    (the nodes' logic without DDS: the graph's samples bit for bit,
    test_protocol_determinism.py)."""
    return _protocol(tmp_path_factory.mktemp('findings') / 'SCI2', '--engine', 'inprocess')


def check_session(out: Path, stdout: str, conditions: dict) -> None:
    meta = json.loads((out / 'protocol.json').read_text())
    assert [c['condition'] for c in meta['conditions']] == meta['order']
    assert sorted(meta['order']) == list('ABCDEF')
    labels = [e.label for e in analysis.load_session(out / 'bag', topics=[]).events
              if e.kind == 'condition_start']
    assert sorted(labels) == list('ABCDEF')
    assert sorted(conditions) == list('ABCDEF')
    assert list((out / 'report').glob('*.png'))
    for c in 'ABCDEF':
        assert f'({c})' in stdout
    check_f_adjustment(out, stdout, meta)


def check_f_adjustment(out: Path, stdout: str, meta: dict) -> None:
    # Condition F's legs raised at the trainers' request (protocol.trainers_request): SCI2's
    # trainers supply about a quarter of their legs' drive in E, so F's leg amplitude and knee
    # offset are about a quarter of the full adjustment (x1.3, -10 mm), and the replay of F
    # runs with them (the bag's mode changes).
    from pam_pogo_core import bag
    assert meta['f_adjust'] == 'trainers'
    legs = next(c for c in meta['conditions'] if c['condition'] == 'F')['legs']
    r = legs['trainers_request']
    assert 0.1 < r < 0.6, legs
    assert legs['amplitude_scale'] == pytest.approx(1.0 + 0.3 * r, abs=1e-4)
    assert legs['knee_offset_m'] == pytest.approx(-0.01 * r, abs=1e-5)
    assert f"trainers' request {r:.2f}" in stdout
    changes = json.loads(bag.BagReader(out / 'bag').custom_data['mode_changes'])
    last = [m for m in changes if m['mode'] == 'replay' and m['pogo']][-1]
    assert last['amplitude_scale'] == [1.0] * 5 + [legs['amplitude_scale']] * 4, last
    assert last['offset'][6] == last['offset'][8] == legs['knee_offset_m'], last


def test_the_trainers_request_is_their_share_of_the_legs_drive_within_0_1():
    from pam_pogo_control.protocol import trainers_request
    assert trainers_request([]) == 0.0
    # The pelvis (group 0) is not the legs'; both legs of every sample are averaged.
    assert trainers_request([[0.9, 0.2, 0.4], [0.0, 0.3, 0.1]]) == pytest.approx(0.25)
    # Trainers who carry a leg far beyond what the person drives ask for everything, and a
    # leg that pushes them ask for nothing.
    assert trainers_request([[0.0, 4.0, 5.0]]) == 1.0
    assert trainers_request([[0.0, -0.2, 0.0]]) == 0.0


def test_f_raises_the_legs_by_the_request_or_fully_when_fixed_without_claiming_one():
    from pam_pogo_control.protocol import f_legs
    shares = [[0.9, 0.2, 0.4], [0.0, 0.3, 0.1]]          # request 0.25
    assert f_legs('trainers', 1.3, -0.01, shares) == {
        'adjust': 'trainers', 'trainers_request': 0.25, 'amplitude_scale': 1.075,
        'knee_offset_m': -0.0025}
    # Fixed: the full adjustment whatever the trainers did, and no request recorded.
    assert f_legs('fixed', 1.3, -0.01, shares) == {
        'adjust': 'fixed', 'trainers_request': None, 'amplitude_scale': 1.3,
        'knee_offset_m': -0.01}


def check_beats(conditions: dict) -> None:
    # Without synchronization the robot's replay and the walker's steps drift apart: the phase
    # error between the walker's estimated phase and the replay's (GaitPhase e) spreads far more
    # in (D) than in (C), and the lateral amplitude varies more than in backdrive and in
    # synchronized replay (Fig. 5).
    err_sd = {c: conditions[c]['phase_error']['sd'] for c in 'CD'}
    assert err_sd['D'] > 2 * err_sd['C'], err_sd
    sd = {c: conditions[c]['lateral_amplitude_m']['sd'] for c in 'BCD'}
    assert sd['D'] > sd['B'] and sd['D'] > sd['C'], sd


def work_slope(out: Path, condition: str, device: str) -> float:
    """Least-squares slope [W] of ``device``'s cumulative work over ``condition`` (report CSV)."""
    path = out / 'report' / f'SCI2_{condition}_work.csv'
    data = np.loadtxt(path, delimiter=',', skiprows=1)
    col = {'pam': 1, 'pogo': 2}[device]
    return float(np.polyfit(data[:, 0], data[:, col], 1)[0])


@pytest.mark.graph
def test_bag_holds_all_six_labelled_conditions(session):
    check_session(*session)


@pytest.mark.slow
def test_the_inprocess_session_holds_all_six_labelled_conditions(findings):
    check_session(*findings)


@pytest.mark.graph
def test_the_session_bag_is_complete_and_analysed(session):
    """The graph's recorder in a lockstep session: the session's metadata (subject, sim time,
    mode changes, every node's parameters), every stream, every plant step between the first
    and the last, and the paper's measures from the bag alone."""
    from rosbags.highlevel import AnyReader

    from pam_pogo_core import topics
    from pam_pogo_core import bag
    out, _, conditions = session
    reader = bag.BagReader(out / 'bag')
    assert reader.custom_data['subject'] == 'SCI2'
    assert reader.custom_data['time_source'] == 'sim'
    modes = [m['mode'] for m in json.loads(reader.custom_data['mode_changes'])]
    it = iter(modes)
    assert all(any(m == w for m in it) for w in ['backdrive', 'teach', 'backdrive', 'replay'])
    assert set(json.loads(reader.custom_data['parameters'])) >= {
        '/plant', '/kinematics', '/controller', '/replay', '/safety', '/recorder'}
    for topic in (topics.CYLINDER_STATES, topics.KINEMATIC_STATE, topics.FOOTSWITCHES,
                  topics.CLOCK, topics.GROUND_TRUTH, topics.GAIT_PHASE, topics.REFERENCE,
                  topics.VALVE_COMMANDS, topics.CONTROLLER_STATUS, topics.SAFETY_HEARTBEAT,
                  topics.EMG):
        assert reader.topics[topic].count > 0, topic
    # Lockstep: every plant step between the first and the last recorded one is in the bag,
    # and the EMG block of every step taken (two samples of twelve channels each).
    with AnyReader([out / 'bag']) as r:
        conns = [c for c in r.connections if c.topic == topics.CYLINDER_STATES]
        steps = np.array(sorted({r.deserialize(raw, c.msgtype).step
                                 for c, _, raw in r.messages(connections=conns)}))
        conns = [c for c in r.connections if c.topic == topics.EMG]
        blocks = [r.deserialize(raw, c.msgtype) for c, _, raw in r.messages(connections=conns)]
    assert np.array_equal(steps, np.arange(steps[0], steps[-1] + 1))
    emg_steps = np.array(sorted(b.step for b in blocks))
    assert np.array_equal(emg_steps, np.arange(emg_steps[0], emg_steps[-1] + 1))
    assert emg_steps[0] <= steps[0] and emg_steps[-1] >= steps[-1] - 1
    assert all(len(b.channel_names) == 12 and b.samples_per_channel == 2 and len(b.data) == 24
               and b.sample_rate_hz == 1000.0 for b in blocks[:50])
    meta = json.loads((out / 'protocol.json').read_text())
    assert steps.size * 0.002 >= sum(meta['durations'].values())
    for label in 'BCDEF':
        n = conditions[label]
        assert n['cycles'] >= 2, (label, n)
        assert n['lateral_amplitude_m']['mean'] > 0.002, (label, n)
        assert 'phase_lag_pct' in n and 'work_j' in n, (label, n['skipped'])
    assert 'amplitude_gain' in conditions['C'] and 'phase_error' in conditions['C']
    assert (out / 'report' / 'fig8_work.png').is_file()
    # The EMG of the conditions with two regular cycles (these seeds: C's 5 s hold one, a
    # footswitch glitch missed a strike; the findings session has all six).
    for label in 'BDEF':
        assert conditions[label]['emg']['cycles'] >= 2, (label, conditions[label]['skipped'])
    assert 'cycles' in conditions['C']['skipped'].get('emg', 'cycles')
    assert (out / 'report' / 'fig10_emg_SCI2.png').is_file()


@pytest.mark.slow
def test_every_condition_has_its_emg_and_the_report_figs_9_and_10(findings):
    """The paper's EMG measures (section III, Figs. 9-10) from the bag: per condition and
    muscle the mean RMS of the cycle-normalized pattern and its correlation with (A)."""
    out, _, conditions = findings
    for label in 'ABCDEF':
        e = conditions[label]['emg']
        assert e['cycles'] >= 2 and len(e['channels']) == 12, label
        assert all(2e-6 < v < 2e-3 for v in e['mean_rms_v'].values()), (label, e)
    assert all(v == pytest.approx(1.0) for v in
               conditions['A']['emg']['correlation_with_reference'].values())
    for label in 'EF':
        corr = conditions[label]['emg']['correlation_with_reference']
        assert set(corr) == set(conditions[label]['emg']['channels'])
        assert all(-1.0 <= v <= 1.0 for v in corr.values())
    for name in ('fig9_emg_raw_SCI2.png', 'fig10_emg_SCI2.png', 'emg.csv',
                 'SCI2_F_emg_pattern.csv', 'emg_comparison.csv', 'emg_comparison.png'):
        assert (out / 'report' / name).stat().st_size > 500, name
    # The comparison the paper could not make: the robot's F against the trainers' A and E,
    # per muscle (one subject here: the ratio of the two conditions' mean RMS).
    comparison = json.loads((out / 'report' / 'report.json').read_text())['emg_comparison']
    for against in 'AE':
        entry = comparison[f'F_vs_{against}']
        assert entry['subjects'] == ['SCI2']
        for ch, e in entry['channels'].items():
            expect = (conditions['F']['emg']['mean_rms_v'][ch]
                      / conditions[against]['emg']['mean_rms_v'][ch])
            assert e['ratio_per_subject'] == [pytest.approx(expect)], ch
            assert e['subjects_lower'] == int(expect < 1.0)


@pytest.mark.slow
def test_the_walkers_effort_is_in_the_ground_truth_and_the_report(findings):
    """The simulated person's effort per body part (walker.py, Effort) per condition: the
    trainers of (A) supply part of SCI2's drive, so they let out less of their own."""
    conditions = findings[2]
    for label in 'ABCDEF':
        effort = conditions[label]['walker_effort']
        assert set(effort) == {'pelvis', 'left_leg', 'right_leg'}, label
        assert all(0.0 <= v <= 1.0 for v in effort.values()), (label, effort)
    assert conditions['A']['walker_effort']['pelvis'] < 0.95, conditions['A']['walker_effort']
    # The trainers' share of it: theirs in the teaches (A, B, E: about a quarter of SCI2's
    # legs' drive), next to none in the replays without trainers (the last cycle with them may
    # end inside the condition).
    for label in 'ABE':
        share = conditions[label]['trainer_share']
        assert 0.1 < share['left_leg'] < 0.6 and 0.1 < share['right_leg'] < 0.6, (label, share)
    for label in 'CDF':
        share = conditions[label]['trainer_share']
        assert all(abs(v) < 0.03 for v in share.values()), (label, share)
    # At the pelvis too in the teaches A and B (protocol.trainer_at_pelvis); in E, where PAM
    # replays in the pelvis trainer's place, only if the teach without was refused.
    for label in 'AB':
        assert conditions[label]['trainer_share']['pelvis'] > 0.05, conditions[label]
    e = next(c for c in json.loads((findings[0] / 'protocol.json').read_text())['conditions']
             if c['condition'] == 'E')
    pelvis = conditions['E']['trainer_share']['pelvis']
    assert pelvis > 0.05 if e['trainer_at_pelvis'] else abs(pelvis) < 0.03, (e, pelvis)


def test_a_trainer_holds_the_pelvis_in_the_teaches_and_in_e_only_if_asked():
    """protocol.trainer_at_pelvis: A and B with a trainer at the pelvis, the replays without,
    E as ``pelvis_trainer_in_e`` says (False, the default: PAM in the pelvis trainer's place,
    the paper's E)."""
    beside = ProtocolOptions(subject='SCI2', pelvis_trainer_in_e=True)
    alone = ProtocolOptions(subject='SCI2')
    assert [c for c in 'ABCDEF' if trainer_at_pelvis(c, beside)] == ['A', 'B', 'E']
    assert [c for c in 'ABCDEF' if trainer_at_pelvis(c, alone)] == ['A', 'B']


class _ScriptedSession(ProtocolScript):
    """The protocol script on a stand-in driver: it records what the script asks for, and the
    replay refuses the first ``refusals`` leg teaches (as the replay node words it)."""

    def __init__(self, opts: ProtocolOptions, refusals: int) -> None:
        self.opts, self.armed, self.refusals, self._now = opts, False, refusals, 0.0
        self.calls: list[tuple] = []
        self.teaching_legs = False

    def check_graph(self) -> None: ...
    def wait_armed(self, timeout: float) -> None: ...
    def trainer_share(self) -> list[float]: return [0.0, 0.4, 0.4]

    def event(self, kind, label, detail=''):
        self.calls.append(('event', kind, label))

    def trigger(self, name):
        self.calls.append(('trigger', name))
        return 'ok'

    def set_plant(self, **params):
        self.calls.append(('plant', params.get('walker__trainer_at_pelvis')))

    def wait_sim(self, seconds, label, sample=None):
        self._now += seconds
        if sample is not None:
            sample()

    def set_mode(self, mode, **kw):
        self.calls.append(('mode', mode, bool(kw.get('teach_pogo'))))
        if self.teaching_legs and mode == 'replay' and not kw.get('teach_pogo'):
            if self.refusals > 0:
                self.refusals -= 1
                raise ModeRefused(mode, 'teach too irregular: 5 of 7 cycles are outliers; '
                                  f'{TEACH_KEPT}')
            self.teaching_legs = False
        if mode == 'cancel':
            self.teaching_legs = False
        self.teaching_legs |= bool(kw.get('teach_pogo'))
        return f'{mode} ok'

    @property
    def now(self) -> float:
        return self._now

    @property
    def safety_armed(self) -> bool:
        return True

    @property
    def safety_message(self) -> str:
        return ''


def test_the_trainers_help_everyone_or_as_needed():
    """trainers 'all': everyone at the levels; 'as_needed': none for the unimpaired, in
    proportion to the impairment up to the full levels where the SCI range begins (the sweeps'
    bins say the same); the script sets the plant's level times that share in every condition."""
    from pam_pogo_control.sweep import IMPAIRMENT_BINS
    from pam_pogo_core.walker import SCI_RANGE_FROM_IMPAIRMENT as full
    assert IMPAIRMENT_BINS[0] == (0.0, full) and IMPAIRMENT_BINS[1][0] == full
    assert [trainer_need(i, 'all') for i in (0.0, 0.05, 0.9)] == [1.0, 1.0, 1.0]
    assert trainer_need(0.0, 'as_needed') == 0.0
    assert trainer_need(full / 2, 'as_needed') == pytest.approx(0.5)
    assert trainer_need(full, 'as_needed') == trainer_need(0.9, 'as_needed') == 1.0
    with pytest.raises(ValueError, match='trainers must be one of'):
        trainer_need(0.5, 'some')
    levels = {}
    for subject in ('UNI1', 'SCI1'):
        run = _ScriptedSession(ProtocolOptions(subject=subject, trainers='as_needed'), 0)
        seen = []
        run.set_plant = lambda **p: seen.append(p.get('walker__trainer_assist'))
        run.run(list('ABCDEF'), [])
        levels[subject] = [v for v in seen if v is not None]
    assert levels['UNI1'] == [0.0] * 6
    assert levels['SCI1'] == [0.6, 0.6, 0.0, 0.0, 0.6, 0.0]


def test_a_leg_teach_pam_alone_held_that_is_refused_is_taught_again_with_the_pelvis_trainer():
    """PAM alone at the pelvis in E (pelvis_trainer_in_e False, the default): a refused leg teach is
    cancelled and E runs again with the trainer back at the pelvis; the log keeps one E, which
    says so, and the bag an event the analysis labels the refused attempt by. A refusal with
    the trainer already at the pelvis, or a second one, ends the session as before."""
    order = list('ABCDEF')
    opts = ProtocolOptions(subject='SCI2')
    assert not opts.pelvis_trainer_in_e
    run = _ScriptedSession(opts, refusals=1)
    log: list[dict] = []
    run.run(order, log)
    assert [c['condition'] for c in log] == order
    e = next(c for c in log if c['condition'] == 'E')
    assert e['trainer_at_pelvis'] and 'teach too irregular' in e['refused_attempt']['reason']
    assert e['refused_attempt']['end_s'] < e['start_s']
    assert [c['trainer_at_pelvis'] for c in log] == [True, True, False, False, True, False]
    # Every condition sets the trainers it has (A, B, C, D, E, E again, F).
    assert [c[1] for c in run.calls if c[0] == 'plant'] == \
        [True, True, False, False, False, True, False]
    events = [c[1:] for c in run.calls if c[0] == 'event']
    assert events.count(('condition_start', 'E')) == 2
    assert events.index(('condition_refused', 'E')) == \
        events.index(('condition_end', 'E')) + 1
    i = run.calls.index(('mode', 'cancel', False))
    assert run.calls[i + 1:i + 3] == [('plant', True), ('mode', 'replay', True)]
    # the pelvis trainer already there: nothing to step in, the refusal stands
    beside = ProtocolOptions(subject='SCI2', pelvis_trainer_in_e=True)
    for refused_opts, refusals in ((beside, 1), (opts, 2)):
        with pytest.raises(ProtocolError, match='teach too irregular'):
            _ScriptedSession(refused_opts, refusals).run(order, [])
    # no refusal: E once, PAM alone at the pelvis
    log = []
    _ScriptedSession(opts, refusals=0).run(order, log)
    e = next(c for c in log if c['condition'] == 'E')
    assert not e['trainer_at_pelvis'] and 'refused_attempt' not in e


@pytest.mark.slow
def test_no_synch_drifts_and_beats_where_backdrive_and_synch_do_not(findings):
    check_beats(findings[2])


@pytest.mark.slow
def test_backdrive_dissipates(findings):
    # Fig. 8: the device dissipates in backdrive, PAM in (B), POGO in (E). Work at the belt
    # (measured pressures minus the modelled seal friction): the controller's friction
    # compensation makes the pressure-only estimate read positive there.
    conditions = findings[2]
    assert conditions['B']['work_force'] == 'belt'
    assert conditions['B']['mean_power_w']['pam'] < 0, conditions['B']
    assert conditions['E']['mean_power_w']['pogo'] < 0, conditions['E']
    assert conditions['B']['mean_power_pressure_only_w']['pam'] > \
        conditions['B']['mean_power_w']['pam']


@pytest.mark.slow
def test_synchronized_replay_delivers_power(findings):
    # Fig. 8: the device adds energy in synchronized replay, PAM in (C), POGO in (F): the
    # cumulative work rises (positive slope), and falls in backdrive. (The simulated SCI2
    # produces 65 % of the force of their own pattern, and steps quicker in backdrive, where
    # the device drags, than when it assists: the replay of the cadence taught in (B) leads
    # them a little and makes up part of the missing force.)
    out, _, conditions = findings
    for c, device in (('C', 'pam'), ('F', 'pogo')):
        assert conditions[c]['mean_power_w'][device] > 0, (c, conditions[c]['mean_power_w'])
        assert work_slope(out, c, device) > 0, (c, device)
    for c, device in (('B', 'pam'), ('E', 'pogo')):
        assert work_slope(out, c, device) < 0, (c, device)


def _launched_by(pid: int) -> list[int]:
    """Processes started by the project's launcher in process ``pid`` that are still running."""
    mark = f'PAM_POGO_LAUNCHER_PID={pid}'.encode()
    found = []
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            env = (entry / 'environ').read_bytes()
            state = (entry / 'stat').read_text().rsplit(')', 1)[1].split()[0]
        except (FileNotFoundError, ProcessLookupError, PermissionError):
            continue
        if mark in env.split(b'\0') and state != 'Z':
            found.append(int(entry.name))
    return found


@pytest.mark.graph
def test_ctrl_c_vents_stops_the_graph_and_keeps_the_bag(tmp_path):
    """Ctrl-C in the middle of a condition: exit 130, the robot vented, every node stopped, the
    bag closed and readable with what was recorded, the session file marked interrupted.

    The person comes from a file outside config/ (``--subject-file``; SCI2 under another id):
    the plant simulates that file, and the session keeps a copy of it."""
    out = tmp_path / 'SCI2'
    log = tmp_path / 'stdout.txt'
    person = tmp_path / 'people' / 'visitor.yaml'
    person.parent.mkdir()
    text = (ROOT / 'config' / 'subjects' / 'SCI2.yaml').read_text()
    assert '\nid: SCI2\n' in text
    person.write_text(text.replace('\nid: SCI2\n', '\nid: VISITOR_7\n'))
    domain = _next_domain()
    with open(log, 'w') as f:
        proc = subprocess.Popen(
            [str(ROOT / 'pam-pogo'), 'protocol', '--quick', '--subject-file', str(person),
             '--out', str(out), '--order-seed', '3', '--domain-id', str(domain),
             '--no-analysis'],
            stdout=f, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and proc.poll() is None and '(B)' not in log.read_text():
            time.sleep(0.2)
        assert '(B)' in log.read_text(), log.read_text()[-3000:]
        time.sleep(2.0)
        nodes = _launched_by(proc.pid)
        assert len(nodes) >= 5, nodes
        os.killpg(proc.pid, signal.SIGINT)      # what a terminal sends on Ctrl-C
        assert proc.wait(90) == 130, log.read_text()[-3000:]
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    text = log.read_text()
    assert 'interrupted: robot vented, graph stopping, bag kept' in text
    assert _launched_by(proc.pid) == []
    assert 'vent command: operator_vent' in (out / 'logs' / 'plant.log').read_text()
    meta = json.loads((out / 'protocol.json').read_text())
    assert meta['interrupted'] and [c['condition'] for c in meta['conditions']] == ['A']
    assert meta['subject'] == 'VISITOR_7' and meta['subject_file'] == str(person.resolve())
    assert (out / 'subject.yaml').read_text() == person.read_text()
    assert 'plant configured: subject VISITOR_7' in (out / 'logs' / 'plant.log').read_text()
    session = analysis.load_session(out / 'bag', topics=[])
    kinds = [(e.kind, e.label) for e in session.events]
    assert ('condition_start', 'A') in kinds and ('condition_end', 'A') in kinds
    assert ('condition_end', 'B') not in kinds
