"""Issue 7: the whole Table IV protocol through the real multi-process graph (short conditions)."""
import json
import subprocess
from pathlib import Path

import pytest

from pam_pogo_core import analysis

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope='module')
def session(tmp_path_factory):
    out = tmp_path_factory.mktemp('protocol') / 'SCI2'
    domain = 1 + (abs(hash(str(out))) % 100)
    proc = subprocess.run(
        [str(ROOT / 'pam-pogo'), 'protocol', '--quick', '--subject', 'SCI2', '--out', str(out),
         '--order-seed', '3', '--domain-id', str(domain)],
        capture_output=True, text=True, timeout=1800)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    report = json.loads((out / 'report' / 'report.json').read_text())
    return out, proc.stdout, report['subjects']['SCI2']['conditions']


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


def check_beats(conditions: dict) -> None:
    sd = {c: conditions[c]['lateral_amplitude_m']['sd'] for c in 'BCD'}
    assert sd['D'] > sd['B'] and sd['D'] > sd['C'], sd
    lag_sd = {c: conditions[c]['phase_lag_pct']['sd'] for c in 'BCD'}
    assert lag_sd['D'] > lag_sd['C'] and lag_sd['D'] > lag_sd['B'], lag_sd


def test_bag_holds_all_six_labelled_conditions(session):
    check_session(*session)


def test_no_synch_drifts_and_beats_where_backdrive_and_synch_do_not(session):
    check_beats(session[2])


def test_backdrive_dissipates(session):
    # Fig. 8: the device dissipates in backdrive, PAM in (B), POGO in (E). Work at the belt
    # (measured pressures minus the modelled seal friction): the controller's friction
    # compensation makes the pressure-only estimate read positive there.
    conditions = session[2]
    assert conditions['B']['work_force'] == 'belt'
    assert conditions['B']['mean_power_w']['pam'] < 0, conditions['B']
    assert conditions['E']['mean_power_w']['pogo'] < 0, conditions['E']
    assert conditions['B']['mean_power_pressure_only_w']['pam'] > \
        conditions['B']['mean_power_w']['pam']
