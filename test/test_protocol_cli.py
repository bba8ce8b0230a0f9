"""`pam-pogo protocol` arguments that are refused before anything starts (no graph, no DDS).

The session with a subject file from outside config/ is run end to end in test_protocol.py
(the Ctrl-C test); here, a bad file: a clear error naming the key, exit 2, nothing created.
"""
from __future__ import annotations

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
