"""Surface EMG (issue "Muscle activity"): the paper's processing on a signal with a known
envelope, and the simulated EMG of the walker in the MuJoCo plant: each muscle active in its
phase of the cycle, less active when weaker.

The plant does not publish the EMG yet; here the model is driven from the plant in process.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from pam_pogo_core import emg
from pam_pogo_core.analysis.signals import rising_edges
from pam_pogo_core.config import config_dir, load_yaml
from pam_pogo_core.errors import AnalysisError, ConfigError
from pam_pogo_core.walker import EFFORT_GROUPS


@pytest.fixture(scope='module')
def settings() -> emg.EmgSettings:
    return emg.load_emg_settings()


def test_rms_sectioning_and_normalization_give_a_known_envelope_back():
    fs, period = 1000.0, 1.17
    rng = np.random.default_rng(0)
    t = np.arange(int(20 * period * fs)) / fs + 0.3          # edges not at t = 0

    def envelope(u):
        return 0.2 + 0.6 * np.exp(-0.5 * (((u - 0.4 + 0.5) % 1.0 - 0.5) / 0.12) ** 2)

    carrier = rng.standard_normal((t.size, 2))               # unit-variance noise
    phase = (t / period) % 1.0
    x = carrier * np.stack([envelope(phase), 0.5 * envelope(phase)], axis=1)
    switch = phase < 0.6                                     # loaded from heel strike at 0
    edges = rising_edges(t, switch)
    assert np.allclose(np.diff(edges), period, atol=2e-3)
    rms = emg.moving_rms(x, fs, 0.1)
    pat = emg.cycle_patterns(t, rms, edges, points=100)
    assert pat.cycles.shape[0] >= 18 and pat.period_s == pytest.approx(period, abs=2e-3)
    truth = envelope(np.linspace(0.0, 1.0, 100, endpoint=False))
    # The 100 ms window smooths the 0.12-cycle bump a little; noise averages over 18 cycles.
    np.testing.assert_allclose(pat.mean[:, 0], truth, atol=0.06)
    np.testing.assert_allclose(pat.mean[:, 1], 0.5 * truth, atol=0.03)
    assert np.all(emg.pattern_correlation(pat.mean, np.stack([truth, truth], 1)) > 0.98)
    assert int(np.argmax(pat.mean[:, 0])) in range(36, 45)
    with pytest.raises(AnalysisError, match='two complete cycles'):
        emg.cycle_patterns(t, rms, edges[:2])


def test_the_emg_config_is_validated(tmp_path, settings):
    data = load_yaml('emg.yaml')
    data['torques']['SL'] = [['elbow', 1, 1.0]]
    bad = tmp_path / 'emg.yaml'
    import yaml
    bad.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match='torques.SL'):
        emg.load_emg_settings(bad)
    data = load_yaml('emg.yaml')
    data['band_hz'] = [20.0, 600.0]
    bad.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match='band_hz'):
        emg.load_emg_settings(bad)
    assert len(emg.CHANNELS) == 12 and emg.CHANNELS[0] == 'right_SL'


def test_the_signal_is_band_limited_noise_scaled_by_the_activation(settings):
    model = emg.EmgModel(settings, body_weight_n=700.0, bws_fraction=0.0, strength=1.0,
                         rng=np.random.default_rng(1))
    model._pos[:] = 0.0                                      # no drive: no activation
    model._neg[:] = 0.0
    blocks = []
    for _ in range(2500):                                     # 5 s at 1 kHz
        out = model.step(np.array([0.0, 0.5]), np.zeros(2), np.zeros(2))
        blocks.append(out.copy())
    x = np.vstack(blocks)
    # No activation: electrode noise and hum only, a few microvolts.
    rms = np.sqrt(np.mean(x * x, axis=0))
    expected = math.hypot(settings.electrode_noise_rms_v, settings.mains_rms_v)
    np.testing.assert_allclose(rms, expected, rtol=0.1)
    spectrum = np.abs(np.fft.rfft(x[:, 0])) ** 2
    freq = np.fft.rfftfreq(x.shape[0], 1e-3)
    assert freq[np.argmax(spectrum)] == pytest.approx(settings.mains_hz, abs=0.5)


def _walk(tmp_path, name: str, *, impairment: float | None = None, trainer: float = 0.0,
          seconds: float = 14.0, seed: int = 3):
    """The SCI2 walker in the MuJoCo plant, robot detached, and the EMG of its own muscles."""
    import yaml

    from pam_pogo_control.inprocess import graph_parameters
    from pam_pogo_control.protocol import ProtocolOptions
    from pam_pogo_sim.physics import apply_world_parameters, plant_from_params

    subject = load_yaml(config_dir() / 'subjects' / 'SCI2.yaml')
    if impairment is not None:
        subject['impairment'] = impairment
    path = tmp_path / f'{name}.yaml'
    path.write_text(yaml.safe_dump(subject))
    params = graph_parameters(ProtocolOptions(subject='SCI2', subject_file=path, seed=seed,
                                              out=tmp_path / name))['plant']
    params.pop('hold_at_step', None)
    plant = plant_from_params(params)
    apply_world_parameters(plant, {'robot_attached': False, 'pogo_attached': False,
                                   'walker.trainer_assist': trainer})
    w = plant.walker
    s = w.subject
    model = emg.EmgModel(emg.load_emg_settings(), body_weight_n=s.body_weight_n,
                         bws_fraction=s.bws_fraction, strength=s.strength,
                         rng=np.random.default_rng(seed))
    closed = np.zeros(10)
    n = int(seconds / 0.002)
    x = np.empty((2 * n, emg.N_CHANNELS))
    right = np.empty(2 * n, dtype=bool)
    legs = {'hip': [10, 7], 'knee': [11, 8],            # BODY_AXES: right, left
            'effort': [EFFORT_GROUPS.index('right_leg'), EFFORT_GROUPS.index('left_leg')]}
    for k in range(n):
        q, qd = plant.physics.qpos.copy(), plant.physics.qvel.copy()
        plant.step(closed, closed)
        own = w.active_torque(q, qd)
        phase = (w.phase - s.right_heel_strike_phase - np.array([0.0, 0.5])) % 1.0
        effort = w.effort[legs['effort']]
        x[2 * k:2 * k + 2] = model.step(phase, own[legs['hip']], own[legs['knee']], effort)
        right[2 * k:2 * k + 2] = plant.out.footswitch_right
    t = np.arange(2 * n) * 1e-3
    settle = t > 3.0
    rms = emg.moving_rms(x, 1000.0)
    return emg.cycle_patterns(t[settle], rms[settle], rising_edges(t[settle], right[settle]))


@pytest.fixture(scope='module')
def walks(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('emg')
    return {'own': _walk(tmp, 'own'), 'weaker': _walk(tmp, 'weaker', impairment=0.85),
            'trainers': _walk(tmp, 'trainers', trainer=0.6)}


@pytest.mark.slow
def test_each_simulated_muscle_is_active_in_its_phase_of_the_cycle(walks, settings):
    pat = walks['own']
    assert pat.cycles.shape[0] >= 8
    u = np.linspace(0.0, 1.0, pat.mean.shape[0], endpoint=False)
    for c, name in enumerate(emg.CHANNELS):
        side, muscle = name.split('_')
        # Sectioned at the right heel strike: the left leg's cycle starts half a cycle later.
        shift = 0.0 if side == 'right' else 0.5
        peak = (u[int(np.argmax(pat.mean[:, c]))] - shift) % 1.0
        centres = np.array([w[0] for w in settings.timing[muscle]])
        gap = np.min(np.abs((peak - centres + 0.5) % 1.0 - 0.5))
        assert gap < 0.12, (name, peak, centres)
        # Active above the electrode noise and hum.
        floor = math.hypot(settings.electrode_noise_rms_v, settings.mains_rms_v)
        assert pat.mean[:, c].max() > 2.5 * floor, name


@pytest.mark.slow
def test_less_strength_lowers_the_muscles_activity(walks):
    own, weaker = walks['own'].mean_rms, walks['weaker'].mean_rms
    assert np.all(weaker < 0.9 * own), (weaker / own)
    ankle = [i for i, n in enumerate(emg.CHANNELS) if n.split('_')[1] in ('SL', 'MG', 'TA')]
    assert np.all(weaker[ankle] < 0.5 * own[ankle]), (weaker / own)


def test_the_emg_changes_no_other_sample_of_the_plant(tmp_path):
    """The EMG draws from its own stream: with or without it the plant's samples are the same
    (so sessions recorded before it, and the graph-vs-in-process comparisons, stand)."""
    from pam_pogo_control.inprocess import graph_parameters
    from pam_pogo_control.protocol import ProtocolOptions
    from pam_pogo_sim.physics import plant_from_params
    base = graph_parameters(ProtocolOptions(subject='SCI2', seed=5, out=tmp_path))['plant']
    base.pop('hold_at_step', None)
    runs = {}
    for emg_file in ('emg.yaml', ''):
        plant = plant_from_params(dict(base, emg_file=emg_file))
        valves = np.zeros(10)
        lengths = []
        for _ in range(600):
            out = plant.step(valves, valves)
            lengths.append(out.length_m.copy())
        runs[emg_file] = (np.array(lengths), out.emg is not None)
    np.testing.assert_array_equal(runs['emg.yaml'][0], runs[''][0])
    assert runs['emg.yaml'][1] and not runs[''][1]


@pytest.mark.slow
def test_trainers_doing_part_of_the_work_lower_the_muscles_activity(walks):
    """Trainers supply part of the walker's drive and the walker lets out less of their own
    (walker docstring, Effort): the muscles do less on the whole. (Not
    every one: where the trainers pull toward the nominal pattern against the person's own
    cycle-to-cycle variation, the muscles holding the pattern, MH and VL, work about as
    before.)"""
    own, helped = walks['own'], walks['trainers']
    ratio = helped.mean_rms / own.mean_rms
    assert ratio.mean() < 0.92, ratio
    assert np.all(ratio < 1.15), ratio
    ankle = [i for i, n in enumerate(emg.CHANNELS) if n.split('_')[1] in ('SL', 'MG', 'TA')]
    assert np.all(ratio[ankle] < 0.9), ratio
