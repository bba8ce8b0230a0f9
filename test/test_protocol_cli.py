"""`pam-pogo protocol` arguments that are refused before anything starts (no graph, no DDS).

The session with a subject file from outside config/ is run end to end in test_protocol.py
(the Ctrl-C test); here, a bad file: a clear error naming the key, exit 2, nothing created;
and the driver's lockstep wait on a loop that stopped (stand-ins for its three streams).
"""
from __future__ import annotations

import time

import pytest
import yaml

from pam_pogo_control import protocol
from pam_pogo_core.config import config_dir


def _subject(tmp_path, **changes):
    data = yaml.safe_load((config_dir() / 'subjects' / 'SCI2.yaml').read_text())
    data.update(changes)
    path = tmp_path / 'elsewhere' / 'person.yaml'
    path.parent.mkdir(exist_ok=True)
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize('changes, named', [({'age': -3}, 'person.yaml.age'),
                                            ({'stride_lenght': 1.0}, 'stride_lenght')])
def test_a_bad_subject_file_is_refused_naming_the_key_and_creates_nothing(
        tmp_path, capsys, changes, named):
    out = tmp_path / 'session'
    rc = protocol.main(['--quick', '--subject-file', str(_subject(tmp_path, **changes)),
                        '--out', str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and named in err, err
    assert not out.exists()


def test_a_missing_subject_file_is_refused(tmp_path, capsys):
    rc = protocol.main(['--subject-file', str(tmp_path / 'nobody.yaml'),
                        '--out', str(tmp_path / 'session')])
    err = capsys.readouterr().err
    assert rc == 2 and 'nobody.yaml: no such file' in err, err
    assert not (tmp_path / 'session').exists()


def test_subject_and_subject_file_are_exclusive(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        protocol.main(['--subject', 'SCI1', '--subject-file', str(_subject(tmp_path))])
    assert exc.value.code == 2
    assert 'not allowed with' in capsys.readouterr().err


def test_an_unknown_subject_id_points_at_subject_file(capsys):
    assert protocol.main(['--subject', 'NOBODY']) == 2
    err = capsys.readouterr().err
    assert 'unknown subject NOBODY' in err and '--subject-file' in err, err


def test_duration_sets_every_condition_or_the_named_ones():
    assert protocol._durations_arg('2.5') == dict.fromkeys(protocol.CONDITIONS, 2.5)
    assert protocol._durations_arg('b=8, D=20') == {'B': 8.0, 'D': 20.0}


@pytest.mark.parametrize('value, named', [('X=3', "no condition 'X'"), ('B=0', "'0'"),
                                          ('B=inf', "'inf'"), ('B=', "''"), ('fast', "'fast'")])
def test_a_bad_duration_is_refused_naming_it_and_creates_nothing(tmp_path, capsys, value, named):
    out = tmp_path / 'session'
    with pytest.raises(SystemExit) as exc:
        protocol.main(['--quick', '--duration', value, '--out', str(out)])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and named in err, err
    assert not out.exists()


@pytest.mark.parametrize('args, named', [
    (['--anchor-lead', '0.1'], '--anchor-lead is the anchored estimator'),
    (['--anchor-trail', '0.1'], '--anchor-trail is the anchored estimator'),
    (['--estimator', 'anchored', '--anchor-lead', '0.5'], '--anchor-lead: anchor lead must be in'),
    (['--estimator', 'anchored', '--anchor-lead', 'nan'], 'anchor lead must be in'),
    (['--estimator', 'anchored', '--anchor-lead', '0.1', '--anchor-trail', '-0.01'],
     '--anchor-trail: anchor trail must be in [0, 0.5)')])
def test_a_bad_anchor_lead_or_trail_is_refused_and_creates_nothing(tmp_path, capsys, args, named):
    out = tmp_path / 'session'
    with pytest.raises(SystemExit) as exc:
        protocol.main(['--quick', *args, '--out', str(out)])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and named in err, err
    assert not out.exists()


class _Latest:
    """A client.latest stand-in: poll() gives the message ``make`` builds from the step."""

    def __init__(self, steps, make):
        self.steps, self.make = steps, make

    def poll(self):
        return self.make(next(self.steps))


def _driver(clock_steps, phase_steps, status_steps, stall_s, held=5):
    from itertools import chain, repeat
    from types import SimpleNamespace as NS

    from pam_pogo_core.timing import SAMPLE_PERIOD_NS

    d = protocol.SessionDriver.__new__(protocol.SessionDriver)
    d.held_step, d.armed, d.safety, d.STALL_S = held, False, None, stall_s
    d.graph = NS(poll=lambda: [])
    d.diagnostics = {}

    def steps(seq):
        return chain(seq, repeat(seq[-1]))
    d._clock = _Latest(steps(clock_steps), lambda k: NS(clock=NS(
        sec=k * SAMPLE_PERIOD_NS // 1_000_000_000, nanosec=k * SAMPLE_PERIOD_NS % 1_000_000_000)))
    d._phase = _Latest(steps(phase_steps), lambda k: NS(step=k))
    d._status = _Latest(steps(status_steps), lambda k: NS(step=k))
    return d


def test_a_lockstep_wait_on_a_loop_that_stopped_fails_naming_what_it_saw():
    """A hold the loop never reaches (the gait phase stuck a step behind) ends the wait with an
    error naming each stream's last step, after STALL_S without progress, not never."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    d = _driver([2], [1], [2], stall_s=0.3)
    with pytest.raises(protocol.ProtocolError, match='stopped during starting: plant released '
                       'to step 5.*/clock at step 2, the gait phase at step 1 and the '
                       'controller status at step 2.*no node said what it waits for'):
        d._wait(d._at_hold, 'starting', 0.0, 1.0, 0.0, None)
    # With the plant's /diagnostics in, the error says where its loop waits.
    d._on_diagnostics(DiagnosticArray(status=[
        DiagnosticStatus(name='safety', values=[KeyValue(key='fault', value='none')]),
        DiagnosticStatus(name='plant: loop deadlines', values=[
            KeyValue(key='step', value='5'),
            KeyValue(key='waits_for', value='a release (held at step 5)')])]))
    with pytest.raises(protocol.ProtocolError, match=r'\(plant: loop deadlines: at step 5 '
                       r'waits for a release \(held at step 5\)\)$'):
        d._wait(d._at_hold, 'starting', 0.0, 1.0, 0.0, None)


def _held_at(step, hold):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    return DiagnosticArray(status=[DiagnosticStatus(name='plant: loop deadlines', values=[
        KeyValue(key='step', value=str(step)), KeyValue(key='hold_at_step', value=str(hold))])])


def test_a_lockstep_wait_asks_again_for_a_held_step_it_never_saw(capsys):
    """The plant says it is held at the step waited for, the driver's three streams stopped
    short of it (its samples lost to this node): after ASK_AGAIN_S the driver sets the same
    hold again, the plant publishes the step again, and the wait ends there; a plant not yet
    at the hold is not asked."""
    from itertools import repeat

    d = _driver([2], [2], [2], stall_s=0.6)
    d.ASK_AGAIN_S = 0.2
    asked = []

    def set_plant(**params):
        asked.append(params)
        for stream in (d._clock, d._phase, d._status):
            stream.steps = repeat(5)
    d.set_plant = set_plant
    d._on_diagnostics(_held_at(3, 5))         # still on its way: a slow loop, not a lost step
    with pytest.raises(protocol.ProtocolError, match='stopped during starting'):
        d._wait(d._at_hold, 'starting', 0.0, 1.0, 0.0, None)
    assert asked == []
    d._on_diagnostics(_held_at(5, 5))
    d.STALL_S = 10.0              # (a loaded machine's pause must not end the wait first)
    t0 = time.monotonic()
    d._wait(d._at_hold, 'starting', 0.0, 1.0, 0.0, None)
    assert asked == [{'hold_at_step': 5}]
    assert d._at_hold() and 0.2 <= time.monotonic() - t0 < 10.0
    assert 'the plant is held at step 5, this node saw /clock, the gait phase and the ' \
        'controller status only up to steps (2, 2, 2)' in capsys.readouterr().err


def test_a_service_call_left_unanswered_is_a_protocol_error_naming_the_service():
    """A node that never answers (stalled, or the request lost while the driver was out of the
    graph) ends the session with a ProtocolError naming the service, which the CLI prints and
    the session's stop handles, not with a TimeoutError traceback."""
    from types import SimpleNamespace as NS

    from pam_pogo_common.client import BackgroundNode

    d = protocol.SessionDriver.__new__(protocol.SessionDriver)
    d.CALL_TIMEOUT_S = 0.2
    timeouts = []

    def never_answers(srv_type, name, request, timeout):
        timeouts.append(timeout)
        BackgroundNode.wait_for(NS(), lambda: False, timeout, f'response of {name}')
    d.client = NS(call=never_answers)
    with pytest.raises(protocol.ProtocolError, match=r'^/replay/set_mode: no answer within 0.2 '
                       r's \(timed out after 0.2 s waiting for response of /replay/set_mode\); the '
                       r'node stalled or left the graph$'):
        d.set_mode('replay')
    with pytest.raises(protocol.ProtocolError, match='^/safety/reset: no answer'):
        d.trigger('/safety/reset')
    assert timeouts == [0.2, 0.2]


def test_a_lockstep_wait_that_moves_is_not_cut_short():
    """Longer than STALL_S in all (about 0.5 s: two steps a poll, 0.05 s apart), each step
    within it: the wait ends at the hold."""
    seq = list(range(1, 41))
    d = _driver(seq, seq, seq, stall_s=0.12, held=40)
    t0 = time.monotonic()
    d._wait(d._at_hold, 'starting', 0.0, 1.0, 0.0, None)
    assert d._at_hold() and time.monotonic() - t0 > 0.3


def test_all_subjects_goes_on_past_a_session_the_safety_node_vents(tmp_path, capsys,
                                                                    monkeypatch):
    """``--all-subjects``: one person rung to a limit (SafetyVented) ends their session, not the
    run; the rest run, and the exit status (1) and the last line name whose session ended."""
    from pam_pogo_control import inprocess
    ran = []

    def session(opts, progress=True, topics=None):
        ran.append(opts.subject)
        opts.out.mkdir(parents=True)
        if opts.subject == 'SCI2':
            raise protocol.SafetyVented('safety vented during PAM Replay without Synch: '
                                        'pelvis_overspeed (...)')
        return opts.out

    monkeypatch.setattr(inprocess, 'run_protocol_inprocess', session)
    rc = protocol.main(['--all-subjects', '--quick', '--engine', 'inprocess', '--no-analysis',
                        '--out', str(tmp_path / 'all')])
    err = capsys.readouterr().err
    everyone = sorted(p.stem for p in (config_dir() / 'subjects').glob('*.yaml'))
    assert ran == everyone
    assert rc == 1, err
    assert f'1 of {len(everyone)} sessions ended by the safety node: SCI2 (safety vented' in err
    assert 'SCI2: safety vented' in err and 'going on with the next subject' in err


def test_one_subject_whose_session_the_safety_node_vents_exits_1(tmp_path, capsys,
                                                                  monkeypatch):
    from pam_pogo_control import inprocess

    def session(opts, progress=True, topics=None):
        raise protocol.SafetyVented('safety vented during PAM Backdrive (teach): x')

    monkeypatch.setattr(inprocess, 'run_protocol_inprocess', session)
    rc = protocol.main(['--subject', 'SCI2', '--quick', '--engine', 'inprocess',
                        '--out', str(tmp_path / 's')])
    assert rc == 1 and 'safety vented during PAM Backdrive' in capsys.readouterr().err
