"""Scripted walker events (pam_pogo_core.walker_events): fatigue and trips, played by the plant.

In-process (no ROS graph): the walker in the MuJoCo plant with closed valves, as in
test_walker.py; the plant node's parameter rule is called directly.
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from pam_pogo_core.config import config_dir, load_yaml
from pam_pogo_core.errors import ConfigError
from pam_pogo_core.walker import N_BODY, Walker, load_subject
from pam_pogo_core.walker_events import Fatigue, Trip, WalkerScenario, load_scenario
from pam_pogo_sim.physics import (WORLD_PARAMETERS, apply_world_parameters, make_plant,
                                  plant_from_params)

DT = 0.002
CLOSED = np.zeros(10)


def _write(tmp_path: Path, text: str, name: str = 'scenario.yaml') -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _run(plant, steps: int) -> dict[str, np.ndarray]:
    """Step with closed valves; per sample: strength factor, cadences, walker cycles."""
    rec = {k: np.empty(steps) for k in ('strength', 'natural', 'cadence', 'cycles', 'k')}
    for i in range(steps):
        out = plant.step(CLOSED, CLOSED)
        rec['strength'][i] = out.strength_factor
        rec['natural'][i] = out.natural_cadence_hz
        rec['cadence'][i] = out.cadence_hz
        rec['cycles'][i] = plant.walker.cycles
        rec['k'][i] = out.step
    return rec


# -- the scenario files ----------------------------------------------------------------------------

def test_shipped_fatigue_follows_the_file():
    """config/scenarios/fatigue.yaml: 1 until 20 s, linear to 0.4 over 120 s (0.7 halfway),
    held 30 s, back to 1 over 60 s (0.7 halfway), then 1."""
    sc = load_scenario('scenarios/fatigue.yaml')
    f = sc.strength_factor
    assert f(0.0) == f(20.0) == 1.0
    assert f(80.0) == pytest.approx(0.7, abs=1e-12)
    assert f(140.0) == f(155.0) == f(170.0) == 0.4
    assert f(200.0) == pytest.approx(0.7, abs=1e-12)
    assert f(230.0) == f(1000.0) == 1.0
    assert sc.trips == ()
    # recover_s 0: stays faded.
    held = WalkerScenario(fatigue=Fatigue(1.0, 2.0, 0.0, 0.0, 0.5))
    assert held.strength_factor(2.0) == pytest.approx(0.75)
    assert held.strength_factor(3.0) == held.strength_factor(1e6) == 0.5


def test_shipped_trip_loads():
    sc = load_scenario('scenarios/trip.yaml')
    assert sc.fatigue is None
    assert sc.trips == (Trip(at_s=30.0, cycles=2, cadence_factor=1.5),)
    assert sc.strength_factor(31.0) == 1.0


_FATIGUE = 'fatigue:\n  start_s: 1.0\n  fade_s: 2.0\n  hold_s: 0.0\n  recover_s: 0.0\n'


@pytest.mark.parametrize('text, key', [
    ('fatigue:\n  start_s: 1.0\n  hold_s: 0.0\n  recover_s: 0.0\n  strength_ratio: 0.5\n',
     'fade_s'),                                                         # missing
    (_FATIGUE.replace('fade_s: 2.0', 'fade_s: -2.0') + '  strength_ratio: 0.5\n',
     'fatigue.fade_s'),
    (_FATIGUE + '  strength_ratio: 0.0\n', 'fatigue.strength_ratio'),
    (_FATIGUE + '  strength_ratio: 0.5\n  fade: 3.0\n', 'fade'),          # unknown
    (_FATIGUE + '  strength_ratio: 0.5\nfatigu: {}\n', 'fatigu'),         # unknown, top level
    ('trips:\n  - {at_s: 1.0, cycles: 2, cadence_factor: 2.5}\n', 'trips[0].cadence_factor'),
    ('trips:\n  - {at_s: 1.0, cycles: 2, cadence_factor: 1.0}\n', 'trips[0].cadence_factor'),
    ('trips:\n  - {at_s: 1.0, cycles: 2}\n', 'cadence_factor'),            # missing
    ('trips:\n  - {at_s: 1.0, cycles: 0, cadence_factor: 1.5}\n', 'trips[0].cycles'),
    ('trips:\n  - {at_s: 1.0, cycles: 1.5, cadence_factor: 1.5}\n', 'trips[0].cycles'),
    ('trips:\n  - {at_s: 1.0, cycle: 2, cadence_factor: 1.5}\n', 'cycle'),  # unknown
    ('trips:\n  - {at_s: -1.0, cycles: 2, cadence_factor: 1.5}\n', 'trips[0].at_s'),
    ('', 'needs fatigue or trips'),
    ('# nothing\n', 'needs fatigue or trips'),
    ('{}\n', 'needs fatigue or trips'),
    ('trips: []\n', 'needs fatigue or trips'),
])
def test_bad_file_names_the_file_and_key(tmp_path, text, key):
    path = _write(tmp_path, text, 'bad_events.yaml')
    with pytest.raises(ConfigError) as exc:
        load_scenario(path)
    assert key in str(exc.value)
    assert 'bad_events.yaml' in str(exc.value)


def test_plant_node_rule_refuses_a_bad_file_with_the_key(tmp_path):
    from pam_pogo_sim.plant_node import parameter_rules
    rule = parameter_rules('geometry.yaml')['walker.scenario_file']
    assert rule('') is None
    assert rule('scenarios/fatigue.yaml') is None
    bad = _write(tmp_path, _FATIGUE.replace('fade_s: 2.0', 'fade_s: -2.0')
                 + '  strength_ratio: 0.5\n')
    reason = rule(str(bad))
    assert reason is not None and 'fatigue.fade_s' in reason
    assert 'not found' in rule('scenarios/no_such_file.yaml')
    assert 'walker.scenario_file' in WORLD_PARAMETERS


# -- fatigue in the walker and the plant ----------------------------------------------------------

def test_strength_factor_scales_the_muscles_like_strength():
    """Factor f on subject strength s gives the gains of a subject of strength s f; f = 1
    restores the original gains bit for bit; out-of-range factors are refused."""
    subj = load_subject('subjects/SCI2.yaml')
    inertia = np.linspace(1.0, 12.0, N_BODY)
    w = Walker(subj, inertia, np.random.default_rng(0), trainer_assist=0.4)
    k1, d1, k_sum1, adv1 = (w.muscle_stiffness.copy(), w.muscle_damping.copy(),
                            w._k_sum.copy(), w._advance)
    w.set_strength_factor(0.5)
    assert w.strength_factor == 0.5
    assert w.strength == pytest.approx(0.5 * subj.strength)
    weaker = Walker(replace(subj, impairment=1.0 - 0.5 * subj.strength), inertia,
                    np.random.default_rng(0), trainer_assist=0.4)
    np.testing.assert_allclose(w.muscle_stiffness, weaker.muscle_stiffness, rtol=1e-12)
    np.testing.assert_allclose(w.muscle_damping, weaker.muscle_damping, rtol=1e-12)
    np.testing.assert_allclose(w._k_sum, weaker._k_sum, rtol=1e-12)
    np.testing.assert_allclose(w._d_sum, weaker._d_sum, rtol=1e-12)
    assert w.drive == pytest.approx(weaker.drive)
    assert w._advance == pytest.approx(weaker._advance, abs=1e-12)
    # The muscles' part of the stiffness (less the passive tissue) halves.
    passive = k1 - subj.strength * w._w_m2 * inertia
    np.testing.assert_allclose((w.muscle_stiffness - passive) / (k1 - passive), 0.5, rtol=1e-9)
    w.set_strength_factor(1.0)
    assert np.array_equal(w.muscle_stiffness, k1) and np.array_equal(w.muscle_damping, d1)
    assert np.array_equal(w._k_sum, k_sum1) and w._advance == adv1
    for bad in (0.0, -0.1, 1.01, float('nan'), float('inf')):
        with pytest.raises(ValueError):
            w.set_strength_factor(bad)


def test_plant_plays_the_fatigue(tmp_path):
    """The plant's strength factor follows the file within the update threshold: 1 before the
    start, the fade's midpoint, exactly the ratio in the hold, exactly 1 after recovery; the
    walker's muscle stiffness scales with it."""
    path = _write(tmp_path, 'fatigue:\n  start_s: 0.2\n  fade_s: 0.4\n  hold_s: 0.2\n'
                            '  recover_s: 0.4\n  strength_ratio: 0.5\n')
    sc = load_scenario(path)
    plant = make_plant('subjects/SCI2.yaml', seed=4)
    k1 = plant.walker.muscle_stiffness.copy()
    s0 = plant.subject.strength
    plant.set_scenario(sc)
    rec = _run(plant, 700)
    # Sample k + 1 carries the factor applied at the start of step k (t = k dt).
    expected = np.array([sc.strength_factor(i * DT) for i in range(700)])
    assert np.all(np.abs(rec['strength'] - expected) <= 1e-4 + 1e-12)
    i = {t: int(round(t / DT)) for t in (0.1, 0.4, 0.7, 1.0, 1.3)}
    assert rec['strength'][i[0.1]] == 1.0                         # before the start
    assert rec['strength'][i[0.4]] == pytest.approx(0.75, abs=1e-4)   # fade midpoint
    assert rec['strength'][i[0.7]] == 0.5                         # hold: exactly the ratio
    assert rec['strength'][i[1.0]] == pytest.approx(0.75, abs=1e-4)   # recovery midpoint
    assert rec['strength'][i[1.3]] == 1.0 and rec['strength'][-1] == 1.0
    # Fewer updates than steps during the slow parts: the factor moves in steps of ~1e-4.
    assert len(np.unique(rec['strength'])) < 0.9 * 700
    # Stiffness at the hold: the active part scaled by the factor, the passive part kept.
    plant2 = make_plant('subjects/SCI2.yaml', seed=4)
    plant2.set_scenario(sc)
    _run(plant2, i[0.7])
    w = plant2.walker
    assert w.strength_factor == 0.5 and w.strength == pytest.approx(0.5 * s0)
    passive = k1 - s0 * w._w_m2 * w.inertia
    np.testing.assert_allclose((w.muscle_stiffness - passive) / (k1 - passive), 0.5, rtol=1e-9)


def test_never_starting_scenario_changes_nothing():
    """No scenario and one whose events never come: identical samples, bit for bit."""
    never = WalkerScenario(fatigue=Fatigue(1e6, 10.0, 0.0, 0.0, 0.4),
                           trips=(Trip(1e6, 2, 1.5),))

    def samples(scenario):
        plant = make_plant('subjects/SCI1.yaml', seed=11)
        if scenario is not None:
            plant.set_scenario(scenario)
        rows = []
        for _ in range(500):
            o = plant.step(CLOSED, CLOSED)
            rows.append(np.concatenate([
                o.position, o.velocity, o.length_m, o.pressure_a_pa, o.pressure_b_pa,
                o.robot_task_force, o.cylinder_force_n, plant.walker.tau,
                [o.gait_phase, o.cadence_hz, o.natural_cadence_hz, o.perturbation,
                 o.robot_power_w, o.tilt_rad, o.strength_factor, o.footswitch_left,
                 o.footswitch_right]]))
        return np.array(rows)

    a, b = samples(None), samples(never)
    assert np.array_equal(a, b)


# -- trips ---------------------------------------------------------------------------------------

def _quick(rec, base_hz: float, factor: float) -> np.ndarray:
    return np.isclose(rec['natural'], base_hz * factor, rtol=1e-12)


def test_trip_quickens_exactly_the_given_cycles(tmp_path):
    """A trip at 0.5 s: the cadence is 1.5 times from the step at 0.5 s until the walker has
    completed 2 more cycles, then back to the user's cadence."""
    path = _write(tmp_path, 'trips:\n  - at_s: 0.5\n    cycles: 2\n    cadence_factor: 1.5\n')
    plant = make_plant('subjects/UNI2.yaml', seed=2)
    base = plant.walker.natural_cadence_hz
    plant.set_scenario(load_scenario(path))
    rec = _run(plant, 2500)
    quick = _quick(rec, base, 1.5)
    idx = np.nonzero(quick)[0]
    assert idx.size and np.all(np.diff(idx) == 1)                 # one contiguous run
    first, last = idx[0], idx[-1]
    assert first == int(round(0.5 / DT))                          # from the step at 0.5 s
    assert np.all(rec['natural'][~quick] == base)                 # before and after: the base
    c0 = rec['cycles'][first - 1]
    assert rec['cycles'][last] == c0 + 2                          # exactly 2 cycles quick
    assert rec['cycles'][last - 1] == c0 + 1
    assert last < len(rec['natural']) - 1
    # The walker's own cadence (with its per-cycle variability) jumps by the factor.
    assert rec['cadence'][first] / rec['cadence'][first - 1] == pytest.approx(1.5, rel=2e-3)
    # ... and back (the step that completed the last quick cycle drew the next cycle's
    # variability, hence the looser bound).
    assert rec['cadence'][last + 1] / rec['cadence'][last] == pytest.approx(1 / 1.5, rel=0.1)
    assert plant.settings.cadence_scale == 1.0


def test_cadence_scale_set_during_a_trip_keeps_the_trip(tmp_path):
    plant = make_plant('subjects/UNI2.yaml', seed=2)
    nat = plant.subject.natural_cadence_hz
    plant.set_scenario(WalkerScenario(trips=(Trip(0.0, 3, 1.4),)))
    _run(plant, 10)
    assert plant.walker.natural_cadence_hz == pytest.approx(nat * 1.4)
    plant.set_cadence_scale(1.1)
    assert plant.settings.cadence_scale == 1.1
    assert plant.walker.natural_cadence_hz == pytest.approx(nat * 1.1 * 1.4)
    start = plant.walker.cycles
    while plant.walker.cycles < start + 3:
        plant.step(CLOSED, CLOSED)
    plant.step(CLOSED, CLOSED)
    assert plant.walker.natural_cadence_hz == pytest.approx(nat * 1.1)


# -- run-time and start-up parameter -------------------------------------------------------------

def test_apply_world_parameters_starts_the_clock_then(tmp_path):
    """Set at step 100, a trip at 0.2 s starts at step 200 and a fatigue from 0 s fades from
    step 100; '' stops the events (full strength, the user's cadence)."""
    path = _write(tmp_path, 'fatigue:\n  start_s: 0.0\n  fade_s: 1.0\n  hold_s: 0.0\n'
                            '  recover_s: 0.0\n  strength_ratio: 0.5\n'
                            'trips:\n  - at_s: 0.2\n    cycles: 1\n    cadence_factor: 1.2\n')
    plant = make_plant('subjects/SCI3.yaml', seed=5)
    base = plant.walker.natural_cadence_hz
    _run(plant, 100)
    assert plant.k == 100
    apply_world_parameters(plant, {'walker.scenario_file': str(path)})
    rec = _run(plant, 200)
    quick = _quick(rec, base, 1.2)
    assert np.nonzero(quick)[0][0] == 100                        # step 200 = clock 0.2 s
    sc = plant.scenario
    expected = np.array([sc.strength_factor(i * DT) for i in range(200)])
    assert np.all(np.abs(rec['strength'] - expected) <= 1e-4 + 1e-12)
    assert rec['strength'][-1] < 0.85
    apply_world_parameters(plant, {'walker.scenario_file': ''})
    assert plant.scenario is None
    assert plant.walker.strength_factor == 1.0 and plant.out.strength_factor == 1.0
    assert plant.walker.natural_cadence_hz == base


def test_scenario_at_start_up_and_a_new_subject(tmp_path):
    """plant.yaml lists the parameter (''); a file given at start-up plays from step 0; a new
    person on the treadmill inherits the fatigue as far as it has come."""
    params = dict(load_yaml(config_dir() / 'plant.yaml')['plant']['ros__parameters'])
    assert params['walker.scenario_file'] == ''
    assert plant_from_params(params).scenario is None
    path = _write(tmp_path, 'fatigue:\n  start_s: 0.0\n  fade_s: 0.2\n  hold_s: 10.0\n'
                            '  recover_s: 0.0\n  strength_ratio: 0.6\n')
    params.update({'walker.scenario_file': str(path), 'emg_file': ''})
    plant = plant_from_params(params)
    assert plant.scenario is not None and plant.k == 0
    rec = _run(plant, 150)
    assert rec['strength'][50] == pytest.approx(0.8, abs=1e-4)     # t = 0.1 s: fade midpoint
    assert rec['strength'][-1] == 0.6
    plant.replace_subject(load_subject('subjects/UNI1.yaml'))
    w = plant.walker
    assert w.subject.id == 'UNI1' and w.strength_factor == 0.6
    assert w.strength == pytest.approx(0.6 * w.subject.strength)
    assert plant.out.strength_factor == 0.6


def test_fatigue_fades_the_ankle_emg_too():
    """The EMG's ankle moment follows the faded strength (hip and knee follow the walker's own
    muscles already)."""
    import tempfile

    from pam_pogo_core.emg import load_emg_settings
    from pam_pogo_core.geometry import load_geometry
    from pam_pogo_sim.physics import Plant, device_moving_mass_kg
    subj = load_subject('subjects/SCI2.yaml')
    plant = Plant(load_geometry(), subj, seed=3, device_mass_kg=device_moving_mass_kg(),
                  emg=load_emg_settings())
    full = plant.emg.ankle_scale
    assert plant.emg.strength == subj.strength
    with tempfile.TemporaryDirectory() as tmp:
        f = Path(tmp) / 'f.yaml'
        f.write_text('fatigue: {start_s: 0.0, fade_s: 0.2, hold_s: 10.0, recover_s: 0.0, '
                     'strength_ratio: 0.5}\n', encoding='utf-8')
        plant.set_scenario(load_scenario(f))
    closed = np.zeros(10)
    for _ in range(200):
        plant.step(closed, closed)
    assert plant.walker.strength_factor == 0.5
    assert plant.emg.strength == pytest.approx(0.5 * subj.strength)
    assert plant.emg.ankle_scale == pytest.approx(0.5 * full)
