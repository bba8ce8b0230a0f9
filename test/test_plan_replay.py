"""``pam-pogo plan --replay``: the plan replayed by the in-process workcell, the achieved pelvis
read back from the session bag, and the leg swung with it (issue "From plan to robot").

The achieved-pelvis rollout itself is tested in test_planner.py; here the whole loop runs: the
device-feasible case 5 through the workcell, and case 3 refused by SetMode with the bag kept.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from pam_pogo_control import plan_replay
from pam_pogo_core import topics as names

pytestmark = pytest.mark.slow


def test_case5_replays_on_the_workcell_and_the_leg_swings_with_the_achieved_pelvis(tmp_path,
                                                                                 capsys):
    from rosbags.highlevel import AnyReader

    from pam_pogo_core.config import config_dir
    out = tmp_path / 'plan'
    person = tmp_path / 'person.yaml'                # a subject outside config/: its id counts
    person.write_text((config_dir() / 'subjects' / 'SCI2.yaml').read_text())
    assert plan_replay.main(['--case', '5', '--out', str(out), '--quiet', '--replay',
                             '--cycles', '3', '--subject-file', str(person)]) == 0
    text = capsys.readouterr().out
    assert 'SetMode replay check: passes' in text and 'pelvis PAM achieved' in text
    doc = json.loads((out / 'case5_replay.json').read_text())
    assert doc['subject'] == 'SCI2' and doc['replayed_cycles'] >= 2
    # About 40 % of each 1.27 s cycle is the swing: ~250 samples a cycle at 500 Hz.
    assert doc['swing_samples'] > 2 * 200
    rms = doc['pelvis_rms_error']
    # A compliant robot with a person in the belt tracks, not perfectly: errors exist and are
    # of the size of the pattern's amplitude at most (rotation +-8 deg, translation cm).
    assert 0.0 < rms['rotation_rad'] < np.deg2rad(8.0)
    assert 0.0 < rms['y_m'] < 0.05
    for key in ('planned', 'achieved'):
        assert len(doc[key]['final_error_deg']) == 5
        assert np.all(np.isfinite(doc[key]['final_error_deg']))
    assert doc['achieved']['final_error_deg'] != doc['planned']['final_error_deg']
    assert (out / 'case5_replay.png').stat().st_size > 20000
    with AnyReader([out / 'case5_replay' / 'bag']) as reader:
        topics = {c.topic for c in reader.connections}
        assert {names.KINEMATIC_STATE, names.REFERENCE, names.GAIT_PHASE,
                names.SESSION_EVENTS} <= topics
    # A second run into the same folder is refused, nothing lost.
    assert plan_replay.main(['--case', '5', '--out', str(out), '--quiet', '--replay']) == 1
    assert 'refusing to overwrite' in capsys.readouterr().err


def test_case3_is_refused_by_setmode_with_the_reason_and_the_bag_kept(tmp_path, capsys):
    out = tmp_path / 'plan'
    assert plan_replay.main(['--case', '3', '--out', str(out), '--quiet', '--replay']) == 1
    err = capsys.readouterr().err
    assert 'set_mode replay refused' in err and 'hard stop' in err
    assert 'bag is kept' in err
    assert (out / 'case3_replay.partial' / 'bag' / 'metadata.yaml').exists()
    assert not (out / 'case3_replay').exists()
    assert (out / 'case3_reference.npz').exists()


def test_a_bad_subject_is_refused_before_planning(tmp_path, capsys):
    assert plan_replay.main(['--case', '5', '--out', str(tmp_path / 'p'), '--quiet',
                             '--replay', '--subject', 'NOBODY']) == 1
    assert 'NOBODY' in capsys.readouterr().err
    broken = tmp_path / 'broken.yaml'
    broken.write_text('id: X\nbody_weight_n: -3\n')
    assert plan_replay.main(['--case', '5', '--out', str(tmp_path / 'p'), '--quiet',
                             '--replay', '--subject-file', str(broken)]) == 1
    assert 'pam-pogo plan:' in capsys.readouterr().err
    assert not (tmp_path / 'p').exists() or not any((tmp_path / 'p').iterdir())
