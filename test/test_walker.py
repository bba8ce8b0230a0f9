"""The simulated walker: subject files, cadence and variability, entrainment, reaction, trainers.

Behavioural tests run the walker inside the MuJoCo plant (in-process, no ROS); where a robot is
needed it is an ideal force source driven by the PD law of eq. (1) with the gains of Table I,
so these tests do not depend on the pneumatics or the controller.
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from pam_pogo_core.config import config_dir
from pam_pogo_core.errors import ConfigError
from pam_pogo_core.walker import BODY_AXES, N_BODY, Walker, load_subject
from pam_pogo_sim.physics import PlantSettings, make_plant

SUBJECTS = ('UNI1', 'UNI2', 'UNI3', 'SCI1', 'SCI2', 'SCI3', 'SCI4', 'SCI5')
DT = 0.002
# Table I gains (x, y, z, rotation, obliquity; POGO not used here).
GP = np.array([3000.0, 2800.0, 3000.0, 200.0, 200.0])
GD = np.array([150.0, 150.0, 150.0, 20.0, 20.0])


def _subject_path(sid: str) -> Path:
    return config_dir() / 'subjects' / f'{sid}.yaml'


def _lateral_minima_times(y: np.ndarray, cadence_hz: float) -> np.ndarray:
    """Times of the lateral minima: samples that are the minimum within +-0.3 of a cycle."""
    w = int(0.3 / cadence_hz / DT)
    from numpy.lib.stride_tricks import sliding_window_view
    win = sliding_window_view(y, 2 * w + 1).min(axis=1)
    idx = np.nonzero(y[w:-w] == win)[0] + w
    return (idx + 1) * DT


def _walk(sid: str, seconds: float, *, seed: int = 7, phases: list | None = None,
          **settings) -> tuple[np.ndarray, object]:
    """Lateral position of the walker every step (and its true phase into ``phases``)."""
    plant = make_plant(f'subjects/{sid}.yaml', seed=seed, settings=PlantSettings(**settings))
    zero = np.zeros(10)
    n = int(seconds / DT)
    y = np.empty(n)
    phi = np.empty(n)
    for k in range(n):
        out = plant.step(zero, zero)
        y[k] = out.position[1]
        phi[k] = out.gait_phase
    if phases is not None:
        phases.append(phi)
    return y, plant


def _pd_replay(plant, seconds: float, replay_hz: float, phase_offset: float,
               *, track_walker: bool = False, compensate_friction: bool = False,
               gains: tuple[np.ndarray, np.ndarray] = (GP, GD),
               hip_gains: tuple[float, float] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Drive PAM with eq. (1) toward the walker's own nominal pattern, replayed at a constant
    speed (``track_walker`` False) or locked to the walker's phase plus ``phase_offset``.
    ``compensate_friction`` adds the plant's seal friction to the ideal force (a device with no
    drag of its own: only the PD forces act on the walker). ``gains`` (P, D) of zero is
    backdrive: only the weight compensation. ``hip_gains`` (P, D): POGO drives the hips to the
    same replay too (its knee cylinders exert nothing).

    Returns the walker's cadence f_c, its actual phase rate (f_c plus the entrainment pull) and
    its phase lead over the replay, every step.
    """
    walker = plant.walker
    zero = np.zeros(10)
    t_rep = phase_offset
    n = int(seconds / DT)
    cadence = np.empty(n)
    rate = np.empty(n)
    lead = np.empty(n)
    for k in range(n):
        if track_walker:
            t_rep = (walker.phase + phase_offset) % 1.0
        q = walker.nominal_pattern(np.array([t_rep, t_rep + 1e-5]))
        x_d = q[0, :5]
        v_d = (q[1, :5] - q[0, :5]) / 1e-5 * replay_hz
        out = plant.out
        tau = gains[0] * (x_d - out.position[:5]) + gains[1] * (v_d - out.velocity[:5])
        tau[2] += 9.81 * plant.device_mass_kg          # weight compensation (section II.C)
        force = np.zeros(10)
        if hip_gains is None:
            jac = plant.physics.task_jacobian()[:6, :5]
            force[:6] = np.linalg.lstsq(jac.T, tau, rcond=None)[0]
        else:
            hips = np.zeros(4)                         # task hip L, knee L, hip R, knee R
            for j, body in ((0, 7), (2, 10)):
                v_hip = (q[1, body] - q[0, body]) / 1e-5 * replay_hz
                hips[j] = (hip_gains[0] * (q[0, body] - out.position[5 + j])
                           + hip_gains[1] * (v_hip - out.velocity[5 + j]))
            force[:] = np.linalg.lstsq(plant.physics.task_jacobian().T,
                                       np.concatenate([tau, hips]), rcond=None)[0]
        if compensate_friction:
            force += plant._friction             # the friction this step's force will meet
        plant.step(zero, zero, ideal_force=force)
        cadence[k] = walker.cadence_hz
        rate[k] = walker.phase_rate
        lead[k] = (walker.phase - t_rep + 0.5) % 1.0 - 0.5
        if not track_walker:
            t_rep = (t_rep + replay_hz * DT) % 1.0
    return cadence, rate, lead


# -- subject files ------------------------------------------------------------------------------

def test_the_eight_subjects_of_table_ii_load_and_are_distinct():
    subjects = [load_subject(f'subjects/{sid}.yaml') for sid in SUBJECTS]
    assert [s.id for s in subjects] == list(SUBJECTS)
    table2 = {'UNI1': (802, 0.50, 0.89), 'SCI1': (604, 0.65, 0.89), 'SCI3': (460, 0.29, 0.89),
              'SCI4': (561, 0.20, 0.80), 'SCI5': (784, 0.23, 0.89)}
    for s in subjects:
        if s.id in table2:
            assert (s.body_weight_n, s.bws_fraction, s.treadmill_speed_mps) == table2[s.id]
        assert 0.75 <= s.natural_cadence_hz <= 1.0
    by_id = {s.id: s for s in subjects}
    assert by_id['SCI1'].asia == 'C' and by_id['SCI1'].impairment > 0.8
    assert all(by_id[u].impairment == 0.0 for u in ('UNI1', 'UNI2', 'UNI3'))
    # Fig. 3: every person has a unique pelvic pattern.
    phis = np.linspace(0.0, 1.0, 100, endpoint=False)
    rng = np.random.default_rng(0)
    patterns = [Walker(s, np.ones(N_BODY), rng).nominal_pattern(phis)[:, :5] for s in subjects]
    for i in range(len(patterns)):
        for j in range(i + 1, len(patterns)):
            assert np.max(np.abs(patterns[i] - patterns[j])) > 2e-3, (SUBJECTS[i], SUBJECTS[j])


def _write(tmp_path: Path, mutate, sid: str = 'SCI2') -> Path:
    """A copy of a subject's file (SCI2's by default), changed by ``mutate``."""
    data = yaml.safe_load(_subject_path(sid).read_text())
    mutate(data)
    path = tmp_path / f'{sid}_edited.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize('mutate, match', [
    (lambda d: d.pop('natural_cadence_hz'), "missing key 'natural_cadence_hz'"),
    (lambda d: d.update(bws_fraction=1.5), r'bws_fraction: must be <= 0.9'),
    (lambda d: d.update(body_weight_n='heavy'), r'body_weight_n: expected a number'),
    (lambda d: d.update(cadence_variabilty=0.02), r"unknown keys \['cadence_variabilty'\]"),
    (lambda d: d['pattern'].pop('y'), r"pattern: missing key 'y'"),
    (lambda d: d['pattern']['y']['harmonics'][0].update(n=0), r'pattern.y.harmonics\[0\].n'),
    (lambda d: d['pattern'].update(y={'offset': 0.0, 'harmonics': []}), r'pattern.y: needs a first'),
    (lambda d: d.update(phase_coupling_hz=5.0), r'phase_coupling_hz: must be below'),
    (lambda d: d.update(model={'device_learning_steps': 0.5}), r'device_learning_steps: must be at'),
    (lambda d: d.update(model={'min_step_half_width_m': 0.4}), r'min_step_half_width_m: must be'),
])
def test_bad_subject_files_are_refused_naming_the_key(tmp_path, mutate, match):
    with pytest.raises(ConfigError, match=match):
        load_subject(_write(tmp_path, mutate))


def test_a_pattern_outside_the_joint_range_is_refused(tmp_path):
    def knee_too_big(d):
        d['pattern']['knee']['harmonics'][0]['amplitude'] = 1.5
    with pytest.raises(ConfigError, match=r'pattern.knee spans .* outside the range'):
        make_plant(str(_write(tmp_path, knee_too_big)))


# -- the walker's own gait ----------------------------------------------------------------------

@pytest.mark.parametrize('sid', ['UNI2', 'SCI2'])
def test_cadence_and_variability_from_lateral_minima(sid):
    """Condition A (no robot): the pelvis has the subject's cadence and cycle-to-cycle spread."""
    subject = load_subject(f'subjects/{sid}.yaml')
    phases: list = []
    y, plant = _walk(sid, 60.0, robot_attached=False, phases=phases)
    minima = _lateral_minima_times(y, subject.natural_cadence_hz)
    periods = np.diff(minima)
    assert len(periods) > 45
    assert 1.0 / periods.mean() == pytest.approx(subject.natural_cadence_hz, rel=0.02)
    cv = periods.std(ddof=1) / periods.mean()
    assert cv == pytest.approx(subject.cadence_variability, rel=0.3)
    # The lateral minimum is the walker's phase origin (section II.E).
    at_minima = phases[0][(minima / DT).astype(int) - 1]
    assert np.median(np.abs((at_minima + 0.5) % 1.0 - 0.5)) < 0.02


def _cycle_cadences(subject, cycles: int, seed: int = 5) -> np.ndarray:
    """The walker's cadence on each of ``cycles`` cycles, walking alone (no body feedback)."""
    walker = Walker(subject, np.ones(N_BODY), np.random.default_rng(seed))
    zero = np.zeros(N_BODY)
    out = np.empty(cycles)
    n = 0
    while n < cycles:
        before = walker.cycles
        walker.step(zero, zero, 0.0, 0.05)
        if walker.cycles != before or n == 0:
            out[n] = walker.cadence_hz
            n += 1
    return out


def _autocorrelation(x: np.ndarray, lag: int) -> float:
    x = x - x.mean()
    return float(np.dot(x[:-lag], x[lag:]) / np.dot(x, x))


@pytest.mark.parametrize('share', [0.5, 0.0])
def test_the_cadence_drifts_persistently_and_a_zero_share_makes_it_white(tmp_path, share):
    """Stride frequency: the subject's spread from cycle to cycle, and a persistent part
    correlated over about ``cadence_persistence_strides`` (Hausdorff et al. 1995)."""
    subject = load_subject(_write(tmp_path, lambda d: d.update(
        model={'cadence_persistent_share': share})))
    rho = np.exp(-1.0 / subject.model.cadence_persistence_strides)
    f = _cycle_cadences(subject, 3000)
    cv = f.std() / f.mean()
    assert cv == pytest.approx(subject.cadence_variability, rel=0.15)
    for lag in (1, 20):
        assert _autocorrelation(f, lag) == pytest.approx(share * rho ** lag, abs=0.08), lag


def test_a_cadence_persistent_share_above_one_is_refused(tmp_path):
    with pytest.raises(ConfigError, match='cadence_persistent_share: a share, at most 1'):
        load_subject(_write(tmp_path, lambda d: d.update(model={'cadence_persistent_share': 2})))


def test_cadence_scale_changes_the_cadence():
    subject = load_subject('subjects/UNI1.yaml')
    y, plant = _walk("UNI1", 30.0, robot_attached=False, cadence_scale=1.15)
    periods = np.diff(_lateral_minima_times(y, 1.15 * subject.natural_cadence_hz))
    assert 1.0 / periods.mean() == pytest.approx(1.15 * subject.natural_cadence_hz, rel=0.03)
    assert plant.out.natural_cadence_hz == pytest.approx(1.15 * subject.natural_cadence_hz)


def test_footswitches_follow_the_phase():
    """Right heel strike at phi = 0.75 (the lateral minimum follows it by 25 %), left half a
    cycle later, each heel loaded for 60 % of the cycle."""
    subject = load_subject('subjects/UNI1.yaml')
    walker = Walker(subject, np.ones(N_BODY), np.random.default_rng(0))
    phis = np.linspace(0.0, 1.0, 1000, endpoint=False)
    loaded = np.array([walker.heel_loaded(p) for p in phis])
    assert loaded[:, 0].mean() == pytest.approx(0.6, abs=0.002)
    assert loaded[:, 1].mean() == pytest.approx(0.6, abs=0.002)
    rising_right = phis[np.nonzero(np.diff(loaded[:, 1].astype(int)) == 1)[0] + 1]
    rising_left = phis[np.nonzero(np.diff(loaded[:, 0].astype(int)) == 1)[0] + 1]
    assert rising_right == pytest.approx([0.75], abs=0.002)
    assert rising_left == pytest.approx([0.25], abs=0.002)


def test_same_seed_same_walk_and_different_seed_differs():
    a, _ = _walk('SCI3', 4.0, seed=11)
    b, _ = _walk('SCI3', 4.0, seed=11)
    c, _ = _walk('SCI3', 4.0, seed=12)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


# -- interaction with the robot -----------------------------------------------------------------

def _replay_run(sid: str, speed: float, seconds: float, *, path: Path | None = None,
                hip_gains: tuple[float, float] | None = None) -> tuple[float, int, float]:
    """(phase rate / natural cadence, cycle slips, mean lead over the second half)."""
    plant = make_plant(str(path or f'subjects/{sid}.yaml'), seed=3,
                       settings=PlantSettings(pogo_attached=hip_gains is not None))
    natural = plant.subject.natural_cadence_hz
    _, rate, lead = _pd_replay(plant, seconds, speed * natural, 0.0, hip_gains=hip_gains)
    half = len(rate) // 2
    slips = int(np.sum(np.abs(np.diff(lead)) > 0.5))
    return rate[half:].mean() / natural, slips, float(lead[half:].mean())


def _with_model(tmp_path: Path, sid: str, **model) -> Path:
    """A copy of a subject's file with some walker model constants set."""
    return _write(tmp_path, lambda d: d.update(model={**d.get('model', {}), **model}), sid)


def test_weak_walker_sensing_the_pelvis_is_entrained_and_led(tmp_path):
    """With the pelvis's sway sensed (``entrainment_leg_share`` 0), a constant-speed replay at
    the pelvis 10 % faster than SCI1 (ASIA C): he is pulled along, the robot leading him by a
    steady phase."""
    ratio, slips, lead = _replay_run('SCI1', 1.10, 30.0,
                                     path=_with_model(tmp_path, 'SCI1', entrainment_leg_share=0.0))
    assert ratio == pytest.approx(1.10, abs=0.03) and slips == 0
    assert -0.4 < lead < -0.05


def test_with_the_hips_sensed_a_replay_at_the_pelvis_does_not_entrain_and_one_at_the_hips_does(
        tmp_path):
    """``entrainment_leg_share`` 1: the walker's rhythm is pulled by what their hips do, not by
    the pelvis's sway. A replay 10 % quicker than SCI1 at the pelvis alone no longer carries him
    (he keeps near his own cadence and slips); one that drives his hips as well (POGO) does."""
    legs = _with_model(tmp_path, 'SCI1', entrainment_leg_share=1.0)
    pelvis_ratio, pelvis_slips, _ = _replay_run('SCI1', 1.10, 30.0, path=legs)
    hips_ratio, _, _ = _replay_run('SCI1', 1.10, 30.0, path=legs, hip_gains=(80.0, 5.0))
    assert pelvis_ratio < 1.05 and pelvis_slips >= 1
    assert hips_ratio == pytest.approx(1.10, abs=0.03)


def test_an_entrainment_leg_share_above_one_is_refused(tmp_path):
    with pytest.raises(ConfigError, match='entrainment_leg_share: a share, at most 1'):
        load_subject(_with_model(tmp_path, 'SCI2', entrainment_leg_share=1.5))


def test_a_hip_pattern_without_a_first_harmonic_is_refused_when_the_hips_are_sensed(tmp_path):
    """The hips' phase is read from their first harmonic: without one it is refused by name,
    unless the walker senses the pelvis only."""
    def second_harmonic_only(d, share):
        d['pattern']['hip']['harmonics'] = [{'n': 2, 'amplitude': 0.2, 'phase_rad': 0.0}]
        d['model'] = {'entrainment_leg_share': share}
    with pytest.raises(ConfigError, match=r'pattern.hip: needs a first harmonic'):
        load_subject(_write(tmp_path, lambda d: second_harmonic_only(d, 1.0)))
    assert load_subject(_write(tmp_path, lambda d: second_harmonic_only(d, 0.0))).model \
        .entrainment_leg_share == 0.0


def test_strong_walker_keeps_his_rhythm_and_beats(tmp_path):
    """A replay 10 % slower than the walker, both sensing the pelvis: UNI1 keeps (and,
    perturbed, quickens) his own rhythm and slips cycle after cycle (the beats of condition D);
    SCI1 is pulled toward the robot instead."""
    strong_ratio, strong_slips, _ = _replay_run(
        'UNI1', 0.90, 20.0, path=_with_model(tmp_path, 'UNI1', entrainment_leg_share=0.0))
    weak_ratio, weak_slips, _ = _replay_run(
        'SCI1', 0.90, 20.0, path=_with_model(tmp_path, 'SCI1', entrainment_leg_share=0.0))
    assert strong_ratio > 1.0 and strong_slips >= 2
    assert weak_ratio < strong_ratio - 0.08 and weak_slips < strong_slips


def test_a_backdriven_device_drags_and_the_walker_steps_quicker():
    """Attached in backdrive (zero net force plus the weight compensation), the device's seals
    drag on balance, and the walker takes quicker steps than walking alone ("a tendency to
    take shorter and quicker steps on average when they were attached to the device"): the
    cadence taught in backdrive is quicker than the walker's own."""
    ratio, perturbation = {}, {}
    backdrive = (np.zeros(5), np.zeros(5))
    for attached in (False, True):
        plant = make_plant('subjects/SCI2.yaml', seed=5,
                           settings=PlantSettings(robot_attached=attached))
        natural = plant.subject.natural_cadence_hz
        cadence, _, _ = _pd_replay(plant, 14.0, natural, 0.0, gains=backdrive)
        ratio[attached] = cadence[len(cadence) // 3:].mean() / natural
        perturbation[attached] = plant.walker.perturbation
    gain = load_subject('subjects/SCI2.yaml').reaction_gain
    assert perturbation[False] == 0.0 and perturbation[True] > 0.2, perturbation
    assert ratio[True] > ratio[False] + 0.25 * gain, ratio


def test_out_of_phase_forces_make_quicker_steps(tmp_path):
    """Robot forces held half a cycle out of phase speed the walker up by about its reaction
    gain (5-10 %, sections I and V); forces in phase with it do not. (A device without drag:
    a backdriven device's seal friction also reads as resistance, see the next test.) The
    walker senses the pelvis here: with the hips sensed (the default) the same forces are felt
    as about half the perturbation (0.46) and quicken UNI2 by 3.9 % against 1.6 % in phase."""
    ratios = {}
    path = str(_with_model(tmp_path, 'UNI2', entrainment_leg_share=0.0))
    for offset in (0.5, 0.0):
        plant = make_plant(path, seed=5)
        cadence, _, _ = _pd_replay(plant, 12.0, plant.subject.natural_cadence_hz, offset,
                                   track_walker=True, compensate_friction=True)
        ratios[offset] = cadence[len(cadence) // 2:].mean() / plant.subject.natural_cadence_hz
        if offset == 0.5:
            assert plant.walker.perturbation > 0.5
    gain = load_subject('subjects/UNI2.yaml').reaction_gain
    assert ratios[0.5] - 1.0 == pytest.approx(gain, abs=0.035)
    assert abs(ratios[0.0] - 1.0) < 0.03
    assert ratios[0.5] > ratios[0.0] + 0.3 * gain


def test_trainer_makes_a_weak_walkers_pattern_consistent():
    """Trainer assistance (section III.B) reduces SCI1's cycle-to-cycle lateral amplitude spread."""
    spread = {}
    for assist in (0.0, 1.0):
        y, plant = _walk("SCI1", 30.0, robot_attached=False, trainer_assist=assist)
        minima = (_lateral_minima_times(y, plant.subject.natural_cadence_hz) / DT).astype(int) - 1
        amps = np.array([y[a:b].max() - y[a] for a, b in zip(minima[:-1], minima[1:])])
        spread[assist] = amps.std() / amps.mean()
    assert spread[1.0] < 0.7 * spread[0.0]


def test_walker_rejects_bad_runtime_settings():
    walker = Walker(load_subject('subjects/UNI1.yaml'), np.ones(N_BODY), np.random.default_rng(0))
    with pytest.raises(ValueError, match='cadence_scale'):
        walker.set_cadence_scale(0.0)
    with pytest.raises(ValueError, match='trainer_assist'):
        walker.set_trainer_assist(1.5)
    assert len(BODY_AXES) == N_BODY == 12


def _steady_subject(sid: str):
    """A subject without stride-to-stride amplitude and cadence variability."""
    return replace(load_subject(f'subjects/{sid}.yaml'), amplitude_variability=0.0,
                   cadence_variability=0.0)


def _pure_walk(walker: Walker, power_w: float, seconds: float) -> None:
    """Steps a walker whose body follows its intent under a constant device power."""
    for _ in range(int(seconds / DT)):
        walker.step(walker.q_star.copy(), walker.qd_star.copy(), power_w, DT)


def test_resisting_power_makes_quicker_shorter_steps():
    """Pure walker (no physics): sustained resisting power saturates the perceived perturbation;
    the cadence rises by the reaction gain and the forward/hip amplitudes shrink with it
    (constant treadmill speed: quicker steps are shorter steps)."""
    from dataclasses import replace
    subject = replace(load_subject('subjects/UNI3.yaml'), amplitude_variability=0.0)
    walker = Walker(subject, np.ones(N_BODY), np.random.default_rng(0))
    calm = Walker(subject, np.ones(N_BODY), np.random.default_rng(0))
    phis = np.linspace(0.0, 1.0, 200, endpoint=False)
    hip = BODY_AXES.index('left_hip')
    rot = BODY_AXES.index('rotation')
    for w, power in ((walker, -20.0), (calm, +20.0)):      # resisting vs assisting
        _pure_walk(w, power, 8.0)
    assert walker.perturbation == pytest.approx(1.0) and calm.perturbation == 0.0
    ratio = walker.cadence_hz / calm.cadence_hz
    assert ratio == pytest.approx(1.0 + subject.reaction_gain, rel=0.01)
    assert walker.stride_factor == pytest.approx(1.0 / (1.0 + subject.reaction_gain), rel=0.01)
    assert calm.stride_factor == pytest.approx(1.0)
    # The intended hip excursion shrinks by the stride factor; rotation does not.
    def intended(w):
        rows = []
        for p in phis:
            w._pattern(p, w.phase_rate)
            rows.append(w.q_star.copy())
        return np.array(rows)
    short, normal = intended(walker), intended(calm)
    assert np.ptp(short[:, hip]) / np.ptp(normal[:, hip]) == pytest.approx(
        1.0 / (1.0 + subject.reaction_gain), rel=0.01)
    assert np.ptp(short[:, rot]) == pytest.approx(np.ptp(normal[:, rot]), rel=1e-9)


def test_a_steady_resistance_comes_to_be_expected_and_a_change_in_it_is_felt():
    """With an expectation of the device's power (perturbation_adaptation_s), a resistance that
    stays the same fades from the perceived perturbation over a few time constants, the
    cadence returns to the walker's own, and a larger resistance is felt again; without one
    (0, the default) the same resistance stays a full perturbation."""
    base = _steady_subject('UNI3')
    adapting = Walker(replace(base, model=replace(base.model, perturbation_adaptation_s=5.0)),
                      np.ones(N_BODY), np.random.default_rng(0))
    fixed = Walker(base, np.ones(N_BODY), np.random.default_rng(0))
    ref = base.model.reference_power_w
    _pure_walk(adapting, -2.0 * ref, 3.0)
    _pure_walk(fixed, -2.0 * ref, 3.0)
    early = adapting.perturbation
    assert early > 0.5 and fixed.perturbation == pytest.approx(1.0)
    _pure_walk(adapting, -2.0 * ref, 30.0)
    _pure_walk(fixed, -2.0 * ref, 30.0)
    assert adapting.perturbation < 0.05 * early and fixed.perturbation == pytest.approx(1.0)
    assert adapting.cadence_hz == pytest.approx(base.natural_cadence_hz, rel=0.005)
    _pure_walk(adapting, -3.0 * ref, 3.0)      # another watt per reference watt: felt again
    assert adapting.perturbation > 0.3


def test_a_push_ahead_unsettles_in_the_dragged_share_and_not_by_default():
    """dragged_share: the part of a net push ahead (power beyond the expected) felt as a
    perturbation, against a net resistance (1); 0 by default, where assistance is no
    perturbation."""
    base = _steady_subject('UNI3')
    ref = base.model.reference_power_w
    felt = {}
    for share in (0.0, 0.5):
        w = Walker(replace(base, model=replace(base.model, dragged_share=share)),
                   np.ones(N_BODY), np.random.default_rng(0))
        _pure_walk(w, +0.5 * ref, 8.0)
        felt[share] = w.perturbation
    assert felt[0.0] == 0.0
    assert felt[0.5] == pytest.approx(0.5 * 0.5, rel=0.01)


def test_a_dragged_share_above_one_is_refused(tmp_path):
    with pytest.raises(ConfigError, match='dragged_share: a share, at most 1'):
        load_subject(_with_model(tmp_path, 'SCI2', dragged_share=1.5))


def _shifted_walk(walker: Walker, shift: float, seconds: float) -> None:
    """Steps a walker whose body follows its intent ``shift`` cycles ahead, no device power."""
    for _ in range(int(seconds / DT)):
        walker._pattern((walker.phase + shift) % 1.0, walker.phase_rate)
        walker.step(walker.q_star.copy(), walker.qd_star.copy(), 0.0, DT)


def test_a_pelvis_moved_out_of_phase_unsettles_either_way_in_the_timing_mismatch_option():
    """timing_mismatch_cycles: a pelvis moved out of phase with what the person expects of it
    is a perturbation, ahead or behind alike, in proportion to the low-passed mismatch (full at
    that many cycles); in phase it is none. 0 by default: only a net resistance is felt."""
    base = _steady_subject('UNI3')
    felt = {}
    for ref, shift in ((0.0, 0.1), (0.2, 0.0), (0.2, 0.1), (0.2, -0.1)):
        w = Walker(replace(base, model=replace(base.model, timing_mismatch_cycles=ref)),
                   np.ones(N_BODY), np.random.default_rng(0))
        _shifted_walk(w, shift, 10.0)
        felt[ref, shift] = (w.perturbation, w.cadence_hz)
    assert felt[0.0, 0.1][0] == 0.0
    # A body on its intent is a little off what the person expects of it (their own response
    # lags the intent): the two shifts straddle that offset, a tenth of a cycle either side.
    assert felt[0.2, 0.0][0] < 0.15
    assert felt[0.2, 0.1][0] + felt[0.2, -0.1][0] == pytest.approx(2 * 0.1 / 0.2, rel=0.02)
    for shift in (0.1, -0.1):
        p, cadence = felt[0.2, shift]
        assert p > felt[0.2, 0.0][0] + 0.2
        assert cadence == pytest.approx(felt[0.0, 0.1][1] * (1.0 + base.reaction_gain * p),
                                        rel=1e-3)


def test_a_weaker_walker_feels_the_same_resistance_more():
    """The perceived perturbation is the resistance against how firmly the person's pelvis
    resists a push, (s w_m^2 + w_p^2) / (w_m^2 + w_p^2) of an unimpaired one's: the same 0.5 W
    of resistance perturbs a walker of strength 0.3 about 2.5 times as much; fatigue lowers
    the capacity further."""
    from dataclasses import replace
    base = _steady_subject('UNI3')
    strong = Walker(base, np.ones(N_BODY), np.random.default_rng(0))
    weak = Walker(replace(base, impairment=0.7), np.ones(N_BODY), np.random.default_rng(0))
    m = base.model
    wm2, wp2 = m.pelvis_muscle_bandwidth_hz ** 2, m.passive_bandwidth_hz ** 2
    assert strong.resistance_capacity == pytest.approx(1.0)
    assert weak.resistance_capacity == pytest.approx((0.3 * wm2 + wp2) / (wm2 + wp2))
    for w in (strong, weak):
        _pure_walk(w, -0.5, 8.0)
    assert strong.perturbation == pytest.approx(0.5 / m.reference_power_w, rel=0.01)
    assert weak.perturbation == pytest.approx(strong.perturbation / weak.resistance_capacity,
                                              rel=0.01)
    weak.set_strength_factor(0.5)            # fatigue: weaker still, felt more
    assert weak.resistance_capacity == pytest.approx((0.15 * wm2 + wp2) / (wm2 + wp2))


def test_footswitch_glitches():
    """Glitches at the configured rate: spurious toggles and missed strikes; none at rate 0."""
    from pam_pogo_sim.sensors import FootswitchSensor
    subject = load_subject('subjects/UNI1.yaml')
    walker = Walker(subject, np.ones(N_BODY), np.random.default_rng(0))
    t = np.arange(0.0, 200.0, DT)
    phase = (t * 0.85) % 1.0
    truth = np.array([walker.heel_loaded(p) for p in phase])
    clean = FootswitchSensor(np.random.default_rng(1), 0.0)
    out = np.array([clean.sample(ti, l, r) for ti, (l, r) in zip(t, truth)])
    assert np.array_equal(out, truth)
    noisy = FootswitchSensor(np.random.default_rng(1), 0.5)
    out = np.array([noisy.sample(ti, l, r) for ti, (l, r) in zip(t, truth)])
    assert 60 <= noisy.glitches <= 140                  # Poisson, mean 100 in 200 s
    wrong = out != truth
    assert 0.0 < wrong.mean() < 0.1
    # both kinds: short spurious toggles, and whole stances with the switch left open
    rises_true = np.sum(np.diff(truth[:, 1].astype(int)) == 1)
    rises_seen = np.sum(np.diff(out[:, 1].astype(int)) == 1)
    assert rises_seen != rises_true
    runs = np.diff(np.flatnonzero(np.diff(np.concatenate([[0], wrong[:, 1].astype(int), [0]]))))
    assert runs.min() <= int(0.06 / DT) and runs.max() >= int(0.3 / DT)


def _lateral_amplitude(sid: str, **settings) -> tuple[float, float]:
    """(mean peak-to-peak lateral amplitude walked, the same of the intended pattern) [m]."""
    y, plant = _walk(sid, 16.0, robot_attached=False, **settings)
    y = y[int(4.0 / DT):]                      # past the start-up transient
    minima = (_lateral_minima_times(y, plant.subject.natural_cadence_hz) / DT).astype(int) - 1
    walked = np.mean([y[a:b].max() - y[a] for a, b in zip(minima[:-1], minima[1:])])
    pattern = plant.walker.nominal_pattern(np.linspace(0.0, 1.0, 400, endpoint=False))[:, 1]
    return walked, pattern.max() - pattern.min()


def test_a_weak_walker_falls_short_of_their_own_pattern_and_trainers_make_it_up():
    """Strength scales the force the person produces for their pattern: unimpaired UNI1 walks
    theirs unaided, SCI1 (strength 0.1) well short of it, and trainers bring SCI1 closer."""
    uni, uni_pattern = _lateral_amplitude('UNI1')
    sci, sci_pattern = _lateral_amplitude('SCI1')
    sci_trained, _ = _lateral_amplitude('SCI1', trainer_assist=0.6)
    assert uni / uni_pattern > 0.85
    assert sci / sci_pattern < 0.8 * (uni / uni_pattern)
    assert sci_trained > 1.15 * sci


# -- effort (slacking) -------------------------------------------------------------------------

def _efforts(plant, seconds: float, drive=None) -> np.ndarray:
    """The walker's effort per body part at the end of every cycle over ``seconds``."""
    walker, zero, out = plant.walker, np.zeros(10), []
    cycles = walker.cycles
    for _ in range(int(seconds / DT)):
        if drive is None:
            plant.step(zero, zero)
        else:
            drive(plant)
        if walker.cycles != cycles:
            cycles = walker.cycles
            out.append(walker.effort.copy())
    return np.array(out)


def test_a_helped_walker_does_less_and_one_alone_or_resisted_does_not():
    """Effort (walker docstring): alone the person drives their whole pattern (u = 1, no
    share of it supplied by anyone); trainers supply part of a weak walker's drive and the
    walker lets out less of their own, by more the more the trainers supply; a backdriven
    device resists and leaves the effort at 1."""
    alone = make_plant('subjects/SCI2.yaml', seed=5, settings=PlantSettings(robot_attached=False))
    assert np.all(_efforts(alone, 10.0) == 1.0)
    assert np.all(alone.walker.help_share == 0.0)
    helped = {}
    for assist in (0.3, 0.6):
        plant = make_plant('subjects/SCI2.yaml', seed=5,
                           settings=PlantSettings(robot_attached=False, trainer_assist=assist))
        helped[assist] = _efforts(plant, 16.0)[-3:].mean(axis=0)
        assert np.all(plant.walker.help_share > 0.1), plant.walker.help_share
    assert np.all(helped[0.6] < 0.85) and np.all(helped[0.6] > 0.0), helped
    assert np.all(helped[0.6] < helped[0.3] - 0.03), helped
    backdrive = make_plant('subjects/SCI2.yaml', seed=5, settings=PlantSettings(robot_attached=True))
    _pd_replay(backdrive, 12.0, backdrive.subject.natural_cadence_hz, 0.0,
               gains=(np.zeros(5), np.zeros(5)))
    assert backdrive.walker.effort[0] > 0.97, backdrive.walker.effort


def test_the_trainers_share_is_what_they_supplied_and_the_device_is_not_in_it():
    """trainer_share: the trainers' part of help_share alone. With the robot detached it is
    all of it; a backdriven device's drag is in help_share but not the trainers'; trainers at a
    weak walker's legs supply a large share and at an unimpaired one's hardly any (the request
    condition F answers, protocol.trainers_request); without trainers it is zero."""
    shares = {}
    for sid in ('SCI2', 'UNI2'):
        plant = make_plant(f'subjects/{sid}.yaml', seed=5,
                           settings=PlantSettings(robot_attached=False, trainer_assist=0.6))
        _efforts(plant, 10.0)
        np.testing.assert_allclose(plant.walker.trainer_share, plant.walker.help_share)
        shares[sid] = plant.walker.trainer_share[1:].mean()
    assert shares['SCI2'] > 0.1 and shares['UNI2'] < 0.05, shares
    assert shares['SCI2'] > 5 * abs(shares['UNI2']), shares
    dragged = make_plant('subjects/SCI2.yaml', seed=5, settings=PlantSettings(trainer_assist=0.6))
    _pd_replay(dragged, 8.0, dragged.subject.natural_cadence_hz, 0.0,
               gains=(np.zeros(5), np.zeros(5)))
    w = dragged.walker
    assert w.help_share[0] < w.trainer_share[0] - 0.01, (w.help_share, w.trainer_share)
    alone = make_plant('subjects/SCI2.yaml', seed=5, settings=PlantSettings(robot_attached=False))
    _efforts(alone, 5.0)
    assert np.all(alone.walker.trainer_share == 0.0)


def test_with_pam_in_the_pelvis_trainers_place_the_trainers_help_at_the_legs_only():
    """Condition E (paper III.B): PAM replays at the pelvis "in place of the trainer at the
    pelvis", the trainers assist the legs. With ``trainer_at_pelvis`` off they supply none of
    the pelvis's drive and pull no pelvis axis, and the legs' help is the trainers' as before
    (the walker's own pelvis motion changes what the legs need only a little); set at run time
    it is the constructor's, and back on it is as before."""
    shares = {}
    for at_pelvis in (True, False):
        plant = make_plant('subjects/SCI2.yaml', seed=5, settings=PlantSettings(
            robot_attached=False, trainer_assist=0.6, trainer_at_pelvis=at_pelvis))
        _efforts(plant, 10.0)
        shares[at_pelvis] = plant.walker.trainer_share.copy()
    assert shares[True][0] > 0.1 and shares[False][0] == 0.0, shares
    assert np.all(shares[False][1:] > 0.1), shares
    np.testing.assert_allclose(shares[False][1:], shares[True][1:], rtol=0.25)
    subject = load_subject('subjects/SCI2.yaml')
    inertia = np.ones(N_BODY)
    built = Walker(subject, inertia, np.random.default_rng(0), trainer_assist=0.6,
                   trainer_at_pelvis=False)
    switched = Walker(subject, inertia, np.random.default_rng(0), trainer_assist=0.6)
    on = switched._kt.copy()
    switched.set_trainer_at_pelvis(False)
    np.testing.assert_array_equal(switched._kt, built._kt)
    assert np.all(built._kt[:6] == 0.0) and np.all(built._dt[:6] == 0.0)
    np.testing.assert_array_equal(built._kt[6:], on[6:])
    switched.set_trainer_at_pelvis(True)
    np.testing.assert_array_equal(switched._kt, on)


def test_a_robot_that_carries_the_walker_takes_over_part_of_their_drive_and_gives_it_back():
    """PAM replaying the walker's own pattern a tenth of a cycle ahead of them (eq. (1),
    Table I gains; PAM led SCI1 so in Fig. 6) pushes with their drive and supplies part of a
    weak walker's pelvis drive: the pelvis effort falls. Lagging them, the same forces
    resist the drive and the effort stays. Detached again, the walker takes their whole drive
    back."""
    lagging = make_plant('subjects/SCI2.yaml', seed=5)
    _pd_replay(lagging, 12.0, lagging.subject.natural_cadence_hz, -0.05, track_walker=True,
               compensate_friction=True)
    assert lagging.walker.help_share[0] < 0.0 and lagging.walker.effort[0] == 1.0
    plant = make_plant('subjects/SCI2.yaml', seed=5)
    _pd_replay(plant, 16.0, plant.subject.natural_cadence_hz, 0.1, track_walker=True,
               compensate_friction=True)
    carried = plant.walker.effort.copy()
    assert carried[0] < 0.85, carried
    assert plant.walker.help_share[0] > 0.2, plant.walker.help_share
    assert np.all(carried[1:] == 1.0)          # POGO not attached: the legs drive themselves
    plant.set_attached(False, False)
    back = _efforts(plant, 16.0)
    assert back[-1, 0] > 0.98 and back[-1, 0] > carried[0] + 0.15, back[-1]


def test_effort_adaptation_rate_zero_never_slacks(tmp_path):
    path = _write(tmp_path, lambda d: d.update(model={'effort_adaptation_rate': 0}))
    plant = make_plant(str(path), seed=5, settings=PlantSettings(robot_attached=False,
                                                            trainer_assist=0.6))
    assert np.all(_efforts(plant, 6.0) == 1.0)
    assert np.all(plant.walker.help_share > 0.1)
    with pytest.raises(ConfigError, match='effort_adaptation_rate'):
        load_subject(_write(tmp_path, lambda d: d.update(model={'effort_adaptation_rate': -0.1})))


# -- lateral balance by foot placement (walker docstring, Lateral balance) -----------------------

def _cycle_sway(y: np.ndarray, phi: np.ndarray, walker) -> tuple[np.ndarray, float]:
    """Each walker cycle's lateral half range (after three to settle) and their mean over the
    half range of the walker's lateral pattern."""
    starts = np.nonzero(np.diff(phi) < -0.5)[0]
    amps = np.array([0.5 * np.ptp(y[a:b]) for a, b in zip(starts[3:-1], starts[4:])])
    pattern = walker.subject.pattern['y'].evaluate(np.linspace(0.0, 1.0, 400))
    return amps, amps.mean() / (0.5 * np.ptp(pattern))


def _stepping_plant(sid: str, **settings):
    return make_plant(f'subjects/{sid}.yaml', seed=5,
                      settings=PlantSettings(lateral_balance='foot_placement', **settings))


@pytest.mark.parametrize('sid', ['SCI2', 'UNI2'])
def test_a_stepping_walker_alone_sways_about_their_pattern_and_learns_no_device(sid):
    """Alone, the inverted pendulum steered by foot placement sways about the pattern's lateral
    amplitude (the calibrated margin), the feet to either side of the midline, and nothing
    teaches the person a device stiffness."""
    phases: list = []
    y, plant = _walk(sid, 20.0, phases=phases, robot_attached=False,
                     lateral_balance='foot_placement')
    w = plant.walker
    amps, ratio = _cycle_sway(y, phases[0], w)
    assert 0.8 < ratio < 1.6, ratio
    assert len(amps) >= 10 and w.device_stiffness == 0.0
    # The weight goes to the new foot in double support, timed so that the body turns near
    # the walker's phase 0 (the lateral minimum, section II.E; placed at heel strike instead,
    # the CoP damping brought the turn 7-8 % of a cycle early).
    phi_r = w.subject.right_heel_strike_phase
    delay = (w.step_phases[1] - phi_r) % 1.0
    assert 0.0 <= delay <= w.subject.stance_fraction - 0.5
    assert w.step_phases[0] == pytest.approx((w.step_phases[1] - 0.5) % 1.0)
    minima = _lateral_minima_times(y, w.subject.natural_cadence_hz)
    at_minima = phases[0][(minima / DT).astype(int) - 1]
    assert np.median(np.abs((at_minima + 0.5) % 1.0 - 0.5)) < 0.06
    assert np.all(w.muscle_stiffness[1] == 0.0) and w.muscle_stiffness[0] > 0.0


@pytest.mark.parametrize('sid', ['SCI2', 'UNI2'])
def test_a_device_that_holds_a_position_is_learned_and_narrows_the_steps(sid):
    """PAM replaying the walker's pattern at a constant speed (eq. (1), Table I: 2800 N/m
    laterally) answers a step off the routine with a restoring force: the person learns a
    stiffness and steps narrower (Donelan et al. 2004; IJmker et al. 2013). Backdriven, the
    same device answers with its mass and seals only: nothing learned, full-width steps."""
    learned, width = _device_learned(lambda: _stepping_plant(sid))
    assert learned['backdrive'] < 100.0 and 300.0 < learned['replay'] < 2.0 * GP[1], learned
    assert width['replay'] < 0.5 * width['backdrive'], width


def _device_learned(new_plant, track_walker: bool = False) -> tuple[dict, dict]:
    """The device stiffness a stepping walker has learned, and their mean step half width over
    the last 10 s, after 20 s of PAM backdriven and (a new plant) of PAM replaying at a
    constant speed 5 % below their cadence, or (``track_walker``) in their phase."""
    learned, width = {}, {}
    for name, gains in (('backdrive', (np.zeros(5), np.zeros(5))), ('replay', (GP, GD))):
        plant = new_plant()
        half_widths = []
        for _ in range(40):
            _pd_replay(plant, 0.5, 0.95 * plant.subject.natural_cadence_hz, 0.0, gains=gains,
                       track_walker=track_walker)
            half_widths.append(abs(plant.walker.foot_y - plant.walker.lateral_midline_m))
        learned[name] = plant.walker.device_stiffness
        width[name] = np.mean(half_widths[-20:])
    return learned, width


def test_with_the_stance_hip_the_device_is_learned_from_the_persons_own_step_noise():
    """hip_and_foot: the hip holds the pelvis, so its step-to-step deviations are mostly the
    device's doing (force and position move together) and a regression of the force on them
    learns no stiffness. What the person's own placement noise did teaches it: a device
    replaying in their phase (as in condition C) is learned, a backdriven one hardly, and the
    steps narrow; without the noise nothing is learned. (A strong hip moves the pelvis less
    with the noise and learns less in 20 s; not asserted.)"""
    subject = load_subject(_subject_path('SCI2'))
    settings = PlantSettings(lateral_balance='hip_and_foot')
    learned, width = _device_learned(lambda: make_plant(subject, seed=5, settings=settings),
                                     track_walker=True)
    assert learned['backdrive'] < 300.0, learned
    assert learned['replay'] > max(300.0, 3.0 * learned['backdrive']), learned
    assert width['replay'] < 0.85 * width['backdrive'], width
    silent = replace(subject, model=replace(subject.model, step_noise_sd_m=0.0))
    learned, _ = _device_learned(lambda: make_plant(silent, seed=5, settings=settings),
                                 track_walker=True)
    assert learned['replay'] < 100.0, learned


def test_the_stance_hip_holds_a_share_as_strong_as_the_person_and_the_weak_sway_less():
    """hip_and_foot: the stance hip's abductors hold ``stance_hip_share * strength`` of the
    lateral pattern by the muscle law, the steps the rest. The pendulum alone is not limited by
    strength; with the hip, a weak walker sways less of their pattern than a strong one."""
    ratios = {}
    for sid in ('SCI2', 'UNI2'):
        impedance = Walker(load_subject(f'subjects/{sid}.yaml'), np.ones(N_BODY),
                           np.random.default_rng(0))
        phases: list = []
        y, plant = _walk(sid, 20.0, phases=phases, robot_attached=False,
                         lateral_balance='hip_and_foot')
        w = plant.walker
        share = w.subject.model.stance_hip_share * w.strength
        assert w.hip_share == pytest.approx(share) and 0.0 < share <= 0.5
        k_own = impedance.muscle_stiffness[1] / impedance.inertia[1]
        assert w.muscle_stiffness[1] / w.inertia[1] == pytest.approx(share * k_own)
        ratios[sid] = _cycle_sway(y, phases[0], w)[1]
        # The same person balancing by foot placement alone: no hip, a full margin.
        alone = _stepping_plant(sid).walker
        assert alone.hip_share == 0.0 and alone.muscle_stiffness[1] == 0.0
    assert 0.5 < ratios['SCI2'] < ratios['UNI2'] < 1.6, ratios


def test_a_stance_hip_share_above_one_is_refused(tmp_path):
    with pytest.raises(ConfigError, match='stance_hip_share: a share, at most 1'):
        load_subject(_write(tmp_path, lambda d: d.update(model={'stance_hip_share': 1.5})))


def test_an_unknown_lateral_balance_is_refused_naming_the_choices():
    from pam_pogo_sim.plant_node import parameter_rules
    subject = load_subject('subjects/SCI2.yaml')
    with pytest.raises(ValueError, match='impedance, foot_placement'):
        Walker(subject, np.ones(N_BODY), np.random.default_rng(0), lateral_balance='stepping')
    rule = parameter_rules('geometry.yaml')['walker.lateral_balance']
    assert rule('foot_placement') is None and 'foot_placement' in rule('stepping')


def test_a_device_tracking_the_pattern_brings_the_body_toward_it_in_the_linear_response():
    """response_with_device: the body's first-harmonic response to the person's intent with a
    device's PD tracking the same pattern. No device: the response the person expects of their
    own body (a weak walker's falls short, an unimpaired one's hardly); a device as stiff as a
    wall: the pattern itself; PAM's lateral PD in between, nearer the pattern for the weaker."""
    kp, dp = 2800.0, 150.0                       # config/controller.yaml, lateral
    gap = {}
    for sid in ('SCI1', 'UNI2'):
        w = make_plant(f'subjects/{sid}.yaml', seed=1, settings=PlantSettings()).walker
        f = w.natural_cadence_hz
        own = w.response_with_device('y', 0.0, 0.0, f)
        assert own == w._own_response(1, 2.0 * np.pi * f, one_axis=True)
        pam = w.response_with_device('y', kp, dp, f)
        wall = w.response_with_device('y', 1e9, 1e7, f)
        assert abs(wall - 1.0) < 1e-3
        assert abs(pam - 1.0) < abs(own - 1.0)
        gap[sid] = abs(own - 1.0) - abs(pam - 1.0)
    assert gap['SCI1'] > gap['UNI2'] > 0.0
    stepping = make_plant('subjects/SCI2.yaml', seed=1,
                          settings=PlantSettings(lateral_balance='foot_placement')).walker
    with pytest.raises(ValueError, match='balances by stepping has no linear response'):
        stepping.response_with_device('y', kp, dp)


def test_the_lateral_mode_tool_prints_a_row_per_subject_file(tmp_path):
    """tools/lateral-mode on two subject files (one of them edited: a person weaker than any
    in config/): a row each, the lateral mode above the stride frequency, and the weaker
    walker's own response further below the pattern. A missing file: exit 2 naming it, and no
    table."""
    import os
    import subprocess
    import sys
    weak = _write(tmp_path, lambda d: d.update(impairment=0.95), 'UNI2')
    tool = Path(__file__).resolve().parent.parent / 'tools' / 'lateral-mode'
    env = dict(os.environ, PAM_POGO_TOOL_ENV='1')
    out = subprocess.run([sys.executable, str(tool), str(_subject_path('UNI2')), str(weak)],
                         capture_output=True, text=True, env=env, check=True, timeout=120)
    rows = {r[0]: r for r in (line.split() for line in out.stdout.splitlines())
            if r and r[0].startswith('UNI2')}
    assert sorted(rows) == ['UNI2', 'UNI2_edited']
    for r in rows.values():
        assert float(r[6]) > 1.2 * float(r[8])          # f_n against the cadence
    assert float(rows['UNI2_edited'][10]) < float(rows['UNI2'][10]) - 0.2      # own
    missing = subprocess.run([sys.executable, str(tool), str(_subject_path('UNI2')),
                              str(tmp_path / 'nobody.yaml')],
                             capture_output=True, text=True, env=env, timeout=120)
    assert missing.returncode == 2 and missing.stdout == ''
    assert 'nobody.yaml' in missing.stderr and 'not found' in missing.stderr


def _first_harmonic_ratio(sid_path, axis: str, seconds: float) -> tuple[float, object]:
    """Walking alone: |first harmonic of the body on ``axis``| over that of the intent."""
    plant = make_plant(str(sid_path), seed=7,
                       settings=PlantSettings(robot_attached=False, pogo_attached=False))
    w = plant.walker
    i = BODY_AXES.index(axis)
    zero = np.zeros(10)
    n = int(seconds / DT)
    body, intent, phase = np.empty(n), np.empty(n), np.empty(n)
    for k in range(n):
        plant.step(zero, zero)
        body[k], intent[k], phase[k] = plant.physics.qpos[i], w.q_star[i], w.phase
    keep = slice(n // 3, n)
    e = np.exp(-2j * np.pi * phase[keep])
    z_body = np.mean((body[keep] - body[keep].mean()) * e)
    z_intent = np.mean((intent[keep] - intent[keep].mean()) * e)
    return abs(z_body / z_intent), w


@pytest.mark.parametrize('axis', ['y', 'left_hip'])
def test_the_coupled_expectation_is_what_a_weak_walkers_body_does(tmp_path, axis):
    """expected_response_coupled 1: the person's expectation of their own response holds the
    segments' inertial coupling. For SCI1 (strength 0.1) walking alone, the body's first
    harmonic is what they then expect of it, where the one-axis expectation (the default)
    expects about twice the lateral sway."""
    alone, w0 = _first_harmonic_ratio(_subject_path('SCI1'), axis, 24.0)
    coupled, w1 = _first_harmonic_ratio(
        _with_model(tmp_path, 'SCI1', expected_response_coupled=1.0), axis, 24.0)
    f = w0.natural_cadence_hz
    one_axis = abs(w0.expected_response(axis, f))
    assert one_axis == pytest.approx(abs(w1.expected_response(axis, f, coupled=False)))
    expected = abs(w1.expected_response(axis, f))
    assert expected == pytest.approx(abs(w0.expected_response(axis, f, coupled=True)))
    assert expected == pytest.approx(coupled, abs=0.05)
    assert one_axis > alone + 0.2


def test_a_stepping_walker_keeps_the_one_axis_expectation_and_the_coupling_is_a_share(tmp_path):
    """A walker that balances by stepping has no linear lateral response: with the coupled
    expectation asked for they keep the one-axis one; above 1 is refused."""
    path = _with_model(tmp_path, 'SCI2', expected_response_coupled=1.0)
    w = make_plant(str(path), seed=1,
                   settings=PlantSettings(lateral_balance='foot_placement')).walker
    f = w.natural_cadence_hz
    for axis in ('rotation', 'left_hip'):
        i = BODY_AXES.index(axis)
        assert w._own_response(i, 2 * np.pi * f) == w._own_response(i, 2 * np.pi * f,
                                                                    one_axis=True)
    with pytest.raises(ConfigError, match='expected_response_coupled: a share, at most 1'):
        load_subject(_with_model(tmp_path, 'SCI2', expected_response_coupled=1.5))
