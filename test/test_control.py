"""Control core: eq. (1) PD, force distribution, nonlinear force tracking, modes, references.

The physics evidence (force tracking with the pelvis held, backdrive with the walker walking,
position hold against a step disturbance) drives the plant's own physics (pam_pogo_sim.physics)
in-process with the kinematics and control cores, step by step as the lockstep graph does.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from pam_pogo_core import geometry as g
from pam_pogo_core.config import config_dir
from pam_pogo_core.control import (TABLE_I_GAINS_D, TABLE_I_GAINS_P, Controller,
                                   ForceDistributor, ForceTracker, Reference, ReferenceSelector,
                                   cylinder_force_limits, task_pd)
from pam_pogo_core.errors import ConfigError
from pam_pogo_core.kinematics import KinematicsEstimator, PamPogoKinematics
from pam_pogo_core.loop import ControlLoop
from pam_pogo_core.pneumatics import CylinderBank, valve_flow_in

DT = 0.002


@pytest.fixture(scope='module')
def geom() -> g.Geometry:
    return g.load_geometry()


def _jacobian(geom, task):
    return PamPogoKinematics(geom).solve(g.cylinder_lengths(geom, task)).length_jacobian.copy()


POSE = np.array([0.03, -0.02, 0.01, 0.2, 0.05, 0.2, 0.40, -0.1, 0.37])


# -- eq. (1) and Table I ---------------------------------------------------------------------
def test_pd_restores_toward_the_reference():
    x_d = np.zeros(9)
    x = np.full(9, 0.01)
    tau = task_pd(x, np.zeros(9), x_d, np.zeros(9), np.array(TABLE_I_GAINS_P),
                  np.array(TABLE_I_GAINS_D))
    # Displaced in +: pushed back in -, with G_P of Table I (printed eq. (1) lacks the minus).
    np.testing.assert_allclose(tau, -0.01 * np.array(TABLE_I_GAINS_P))
    tau = task_pd(np.zeros(9), np.full(9, 0.2), x_d, np.zeros(9), np.array(TABLE_I_GAINS_P),
                  np.array(TABLE_I_GAINS_D))
    np.testing.assert_allclose(tau, -0.2 * np.array(TABLE_I_GAINS_D))
    # Table I in task-axis order: forward 3000, lateral 2800, upward 3000 N/m, ...
    assert TABLE_I_GAINS_P[:3] == (3000.0, 2800.0, 3000.0)
    assert TABLE_I_GAINS_D[5:] == (5.0, 30.0, 5.0, 30.0)


def test_controller_yaml_carries_table_i():
    data = yaml.safe_load(Path(config_dir(), 'controller.yaml').read_text())
    params = data['controller']['ros__parameters']
    assert tuple(params['gains_p']) == TABLE_I_GAINS_P
    assert tuple(params['gains_d']) == TABLE_I_GAINS_D
    assert 40.0 <= params['weight_compensation_n'] <= 80.0


# -- force distribution ----------------------------------------------------------------------
def test_min_norm_distribution_realizes_the_task_force_without_internal_force(geom):
    jac = _jacobian(geom, POSE)
    dist = ForceDistributor(geom, force_limit_fraction=1.0)
    tau = np.array([40.0, -30.0, 60.0, 5.0, -3.0, 4.0, 20.0, -2.0, -15.0])
    f = dist.distribute(jac, tau).copy()
    assert not dist.saturated.any()
    np.testing.assert_allclose(jac.T @ f, tau, atol=1e-9)
    # The internal force direction n (J_pam^T n = 0) moves nothing; f has no component on it.
    jp = jac[:6, :5]
    n = np.linalg.svd(jp)[0][:, 5]
    np.testing.assert_allclose(jp.T @ n, 0.0, atol=1e-12)
    assert abs(n @ f[:6]) < 1e-9 * np.linalg.norm(f[:6])
    # Any other solution f + c n fights internally and is larger.
    for c in (-20.0, 5.0, 50.0):
        other = f[:6] + c * n
        np.testing.assert_allclose(jp.T @ other, tau[:5], atol=1e-9)
        assert np.linalg.norm(other) > np.linalg.norm(f[:6])
    # All six PAM cylinders share the load (the redundant one is used, not idle).
    assert np.all(np.abs(f[:6]) > 0.5)
    # POGO: hip torque / (dl/dq), knee force direct.
    np.testing.assert_allclose(f[[6, 8]], tau[[5, 7]] / jac[[6, 8], [5, 7]])
    np.testing.assert_allclose(f[[7, 9]], tau[[6, 8]])


def test_saturation_scales_pam_together_and_clips_pogo(geom):
    jac = _jacobian(geom, POSE)
    dist = ForceDistributor(geom, force_limit_fraction=0.9)
    lo, hi = cylinder_force_limits(geom, fraction=0.9)
    tau = np.array([2000.0, 0.0, 0.0, 0.0, 0.0, 0.0, 5000.0, 0.0, 0.0])
    f = dist.distribute(jac, tau).copy()
    assert dist.saturated[:6].any() and dist.saturated[7] and not dist.saturated[9]
    assert np.all(f <= hi + 1e-9) and np.all(f >= lo - 1e-9)
    # Direction of the PAM task force kept: a pure forward force, scaled down.
    achieved = jac[:6, :5].T @ f[:6]
    assert achieved[0] > 0
    np.testing.assert_allclose(achieved[1:], 0.0, atol=1e-6 * achieved[0])
    assert f[7] == pytest.approx(hi[7])
    # The limits are the supply pressure on one side, atmosphere on the other.
    gauge = geom.supply_pressure_pa - geom.atmosphere_pa
    assert hi[0] == pytest.approx(0.9 * gauge * geom.area_a_m2[0])
    assert lo[0] == pytest.approx(-0.9 * gauge * geom.area_b_m2[0])


# -- force tracker ---------------------------------------------------------------------------
def test_tracker_inverts_the_valve_model(geom):
    # With the pressure-sum target met and no saturation, the commanded spools produce exactly
    # the chamber pressure rates that give dF/dt = Fdot_d + k_f (F_d - F) (valve lag
    # compensation off so the spool is the model input).
    tr = ForceTracker(geom, valve_lag_compensation=False, force_gain=100.0, pressure_sum_gain=0.0)
    prm = tr.params
    p_a = np.full(10, 1.7e5)
    p_b = np.full(10, 1.6e5)
    length = 0.5 * (geom.min_length_m + geom.max_length_m)
    v = np.linspace(-0.2, 0.2, 10)
    f_d = tr.net_force(p_a, p_b) + np.linspace(-30, 30, 10)
    fdot_d = np.linspace(-200, 200, 10)
    a, b = tr.command(f_d, fdot_d, p_a, p_b, length, v)
    assert np.all(np.abs(a) < 1) and np.all(np.abs(b) < 1)
    x = length - geom.min_length_m
    va = geom.dead_volume_m3 + geom.area_a_m2 * x
    vb = geom.dead_volume_m3 + geom.area_b_m2 * (geom.max_length_m - length)
    k = prm.gamma * prm.rt
    pa_dot = (k * valve_flow_in(a, p_a, prm) - prm.gamma * p_a * geom.area_a_m2 * v) / va
    pb_dot = (k * valve_flow_in(b, p_b, prm) + prm.gamma * p_b * geom.area_b_m2 * v) / vb
    f_dot = geom.area_a_m2 * pa_dot - geom.area_b_m2 * pb_dot
    np.testing.assert_allclose(f_dot, fdot_d + 100.0 * (f_d - tr.net_force(p_a, p_b)),
                               rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(pa_dot + pb_dot, 0.0, atol=1e-3)     # sum held (k_s = 0)


def test_tracker_commands_are_bounded_for_any_pressures(geom):
    tr = ForceTracker(geom)
    rng = np.random.default_rng(3)
    length = 0.5 * (geom.min_length_m + geom.max_length_m)
    for _ in range(300):
        p_a = rng.uniform(0.3e5, 6e5, 10)
        p_b = rng.uniform(0.3e5, 6e5, 10)
        f_d = rng.uniform(-500, 500, 10)
        a, b = tr.command(f_d, rng.uniform(-1e4, 1e4, 10), p_a, p_b,
                          length + rng.uniform(-0.2, 0.2, 10), rng.uniform(-2, 2, 10))
        assert np.all(np.isfinite(a)) and np.all(np.isfinite(b))
        assert np.all(np.abs(a) <= 1.0) and np.all(np.abs(b) <= 1.0)


def _held_tracking(geom, freqs, *, amplitude=50.0, bias=20.0, cycles=4, settle_s=0.4,
                   **tracker):
    """Gain and phase of the net force vs a sine of desired force, cylinders at fixed length.

    The chambers are the plant's CylinderBank (the plant integrates exactly this), the sensors
    the plant's pressure noise; the pistons are held (pelvis held), so only the air moves.
    """
    from pam_pogo_sim.sensors import CylinderSensors, SensorSettings
    rng = np.random.default_rng(0)
    bank = CylinderBank(geom)
    sensors = CylinderSensors(geom, rng, SensorSettings())
    tr = ForceTracker(geom, **tracker)
    length = 0.5 * (geom.min_length_m + geom.max_length_m)
    zero = np.zeros(10)
    meas_len = np.zeros(10)
    p_a = np.zeros(10)
    p_b = np.zeros(10)
    out = []
    for f in freqs:
        n_settle = int(settle_s / DT)
        n = int(cycles / f / DT)
        t = np.arange(n_settle + n) * DT
        wave = np.where(t < settle_s, 0.0, np.sin(2 * np.pi * f * (t - settle_s)))
        rate = np.where(t < settle_s, 0.0, 2 * np.pi * f * np.cos(2 * np.pi * f * (t - settle_s)))
        measured = np.zeros(n_settle + n)
        for k in range(n_settle + n):
            sensors.sample(length, bank.p, meas_len, p_a, p_b)
            force = tr.net_force(p_a, p_b)
            measured[k] = force[0]
            fd = np.full(10, bias + amplitude * wave[k])
            a, b = tr.command(fd, np.full(10, amplitude * rate[k]), p_a, p_b, length, zero)
            bank.step(length, zero, a, b, False, DT)
        tail = slice(n_settle + n // 4, None)        # skip the first quarter (transient)
        e = np.exp(-2j * np.pi * f * t[tail])
        ratio = ((measured[tail] - bias) @ e) / (amplitude * wave[tail] @ e)
        out.append(ratio)
    return np.array(out)


def test_force_sine_tracked_1_to_10_hz_pelvis_held(geom):
    freqs = [1.0, 2.0, 5.0, 10.0]
    ratio = _held_tracking(geom, freqs)
    gain = np.abs(ratio)
    lag_deg = -np.degrees(np.angle(ratio))
    assert np.all(np.abs(gain - 1.0) < 0.1), gain
    assert np.all(lag_deg < 20.0), lag_deg
    # Coarse -3 dB bandwidth: still above -3 dB at 5 Hz and 10 Hz (paper: 5-10 Hz).
    assert np.all(gain[freqs.index(5.0):] > 1 / np.sqrt(2))


def test_force_tracking_degrades_gracefully_with_valve_model_error(geom):
    # The controller believes the valves are half as large as they are: more aggressive, still
    # tracking (the feedback k_f absorbs it), and a factor 2 the other way lags but tracks.
    for scale in (0.5, 2.0):
        ratio = _held_tracking(geom, [2.0], valve_area_scale=scale)
        assert abs(abs(ratio[0]) - 1) < 0.25, (scale, ratio)


def test_pressure_sum_is_regulated_not_built_up(geom):
    # Backdrive on a moving piston: zero force, both chambers held near the mean pressure.
    bank = CylinderBank(geom)
    tr = ForceTracker(geom, mean_pressure_pa=1.6e5)
    mid = 0.5 * (geom.min_length_m + geom.max_length_m)
    for k in range(int(4.0 / DT)):
        t = k * DT
        length = mid + 0.08 * np.sin(2 * np.pi * 1.0 * t)
        v = 0.08 * 2 * np.pi * np.cos(2 * np.pi * 1.0 * t) * np.ones(10)
        a, b = tr.command(np.zeros(10), np.zeros(10), bank.p_a.copy(), bank.p_b.copy(), length, v)
        bank.step(length, v, a, b, False, DT)
        if t > 1.0:
            assert np.all(np.abs(bank.force()) < 8.0), bank.force()
            assert np.all(np.abs(bank.p.sum(axis=0) - 3.2e5) < 2.5e4), bank.p.sum(axis=0)


# -- modes and the controller step -----------------------------------------------------------
def _kin(geom, task=POSE):
    est = KinematicsEstimator(geom)
    out = est.update(0, g.cylinder_lengths(geom, task), np.full(10, 1.6e5), np.full(10, 1.6e5))
    return out


def _step(ctl, kin, *, step=1, armed=True, valid=True, vented=False, reference=None):
    return ctl.step(step=step, armed=armed, kinematics_valid=valid, vented=vented,
                    position=kin.position, velocity=kin.velocity,
                    length_jacobian=kin.length_jacobian, cylinder_length=kin.cylinder_length_m,
                    cylinder_velocity=kin.cylinder_velocity_mps,
                    force_measured=kin.cylinder_force_n, pressure_a=np.full(10, 1.6e5),
                    pressure_b=np.full(10, 1.6e5), supply_pa=4.0e5, reference=reference)


def test_safe_mode_closes_every_valve(geom):
    ctl = Controller(geom)
    kin = _kin(geom)
    for kwargs, reason in ((dict(armed=False), 'safety not armed'),
                           (dict(vented=True), 'plant vented'),
                           (dict(valid=False), 'kinematics invalid')):
        ref = Reference(1, True, True, kin.position + 0.01, np.zeros(9))
        out = _step(ctl, kin, reference=ref, **kwargs)
        assert out.mode == 'safe' and out.reason == reason
        assert np.all(out.valve_a == 0.0) and np.all(out.valve_b == 0.0)
        assert np.all(out.force_desired_n == 0.0)


def test_non_finite_inputs_never_reach_the_valves(geom):
    ctl = Controller(geom)
    kin = _kin(geom)
    bad = Reference(1, True, True, np.full(9, np.nan), np.zeros(9))
    out = _step(ctl, kin, reference=bad)
    assert out.mode == 'backdrive' and out.reason == 'backdrive: reference not finite'
    assert np.all(np.isfinite(out.valve_a)) and np.all(np.isfinite(out.valve_b))
    kin.velocity[3] = np.inf            # flagged valid, but is not
    out = _step(ctl, kin, step=2)
    assert out.mode == 'safe' and out.reason == 'kinematic state not finite'
    assert np.all(out.valve_a == 0.0) and np.all(np.isfinite(out.force_error_n))


def test_backdrive_is_weight_compensation_only(geom):
    ctl = Controller(geom, weight_compensation_n=55.0)
    kin = _kin(geom)
    out = _step(ctl, kin)
    assert out.mode == 'backdrive' and not out.reference_used
    np.testing.assert_allclose(out.task_force_desired, [0, 0, 55.0, 0, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(kin.length_jacobian.T @ out.force_desired_n,
                               out.task_force_desired, atol=1e-9)
    # A reference without active flags is backdrive too.
    out = _step(ctl, kin, step=2, reference=Reference(2, False, False, kin.position + 0.05,
                                                      np.zeros(9)))
    assert out.mode == 'backdrive'
    assert out.task_force_desired[0] == 0.0


def test_position_only_where_the_reference_says(geom):
    ctl = Controller(geom, weight_compensation_n=60.0, engage_ramp_s=0.0)   # no fade-in
    kin = _kin(geom)
    x_d = kin.position + np.array([0.01, 0.0, 0.0, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0])
    out = _step(ctl, kin, reference=Reference(7, True, False, x_d, np.zeros(9)))
    assert out.mode == 'position' and out.reason == 'position: PAM'
    assert out.reference_used and out.reference_step == 7
    assert out.task_force_desired[0] == pytest.approx(0.01 * TABLE_I_GAINS_P[0])
    assert out.task_force_desired[2] == pytest.approx(60.0)
    assert out.task_force_desired[5] == 0.0                  # POGO in backdrive
    out = _step(ctl, kin, step=2, reference=Reference(8, False, True, x_d, np.zeros(9)))
    assert out.reason == 'position: POGO'
    assert out.task_force_desired[0] == 0.0
    assert out.task_force_desired[5] == pytest.approx(0.1 * TABLE_I_GAINS_P[5])


def test_engaging_fades_the_pd_force_in_per_joint_group(geom):
    """Bumpless transfer: a group coming under position control starts at the backdrive's
    force (zero PD force, though the reference is away and the body moving) and reaches the
    full PD law of eq. (1) after engage_ramp_s, smoothly; the other group is not disturbed."""
    ramp_steps = 50
    ctl = Controller(geom, weight_compensation_n=60.0, engage_ramp_s=ramp_steps * DT)
    kin = _kin(geom)
    kin.velocity[:] = 0.05
    x_d = kin.position + np.r_[0.01, 0.0, 0.0, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0]
    full = task_pd(kin.position, kin.velocity, x_d, np.zeros(9), np.array(TABLE_I_GAINS_P),
                   np.array(TABLE_I_GAINS_D))

    def run(first, n, pam, pogo):
        return np.array([_step(ctl, kin, step=k, reference=Reference(k, pam, pogo, x_d,
                                                                     np.zeros(9)))
                         .task_force_desired.copy() for k in range(first, first + n)])

    pam = run(100, 80, True, False)
    assert pam[0, 0] == 0.0 and pam[0, 2] == 60.0           # the first engaged step: backdrive's
    frac = pam[:, 0] / full[0]
    s = np.minimum(np.arange(80) / ramp_steps, 1.0)
    np.testing.assert_allclose(frac, s * s * (3 - 2 * s), atol=1e-12)   # smoothstep
    np.testing.assert_allclose(pam[ramp_steps:, :5], np.tile(full[:5], (80 - ramp_steps, 1))
                               + np.r_[0, 0, 60.0, 0, 0])
    assert np.diff(frac).max() <= 1.5 / ramp_steps + 1e-12  # no step anywhere
    # POGO engages while PAM is under position control: PAM keeps its full force.
    both = run(180, ramp_steps + 1, True, True)
    assert both[0, 5] == 0.0 and both[-1, 5] == pytest.approx(full[5])
    np.testing.assert_allclose(both[:, 0], full[0])
    # Backdrive (no reference) for one step, or safe: the next engagement fades in again.
    _step(ctl, kin, step=300)
    assert run(301, 1, True, True)[0, 0] == 0.0
    assert run(302, 1, True, True)[0, 0] > 0.0
    _step(ctl, kin, step=303, armed=False)
    assert run(304, 1, True, True)[0, 5] == 0.0
    # A plant that restarts its step count re-engages from its new step.
    assert run(5, 1, True, True)[0, 0] == 0.0
    assert run(5 + ramp_steps, 1, True, True)[0, 0] == pytest.approx(full[0])
    # 0 disables the fade.
    ctl.set_engage_ramp(0.0)
    _step(ctl, kin, step=400)
    assert run(401, 1, True, False)[0, 0] == pytest.approx(full[0])


@pytest.mark.parametrize('kwargs, match', [
    (dict(gains_p=[1.0] * 8), 'gains_p'),
    (dict(gains_d=[-1.0] + [1.0] * 8), 'non-negative'),
    (dict(weight_compensation_n=-5.0), 'weight_compensation'),
    (dict(gains_p=[np.nan] * 9), 'gains_p'),
    (dict(friction_compensation=1.5), 'friction_compensation'),
    (dict(engage_ramp_s=-0.1), 'engage_ramp_s'),
    (dict(engage_ramp_s=np.inf), 'engage_ramp_s'),
])
def test_bad_settings_are_rejected(geom, kwargs, match):
    with pytest.raises(ConfigError, match=match):
        Controller(geom, **kwargs)


def test_rejected_runtime_setting_changes_nothing(geom):
    ctl = Controller(geom)
    before = ctl.gains_p.copy()
    with pytest.raises(ConfigError):
        ctl.set_gains([1.0] * 9, [1.0] * 3)
    np.testing.assert_array_equal(ctl.gains_p, before)


def test_friction_compensation_follows_the_seal_model(geom):
    kin = _kin(geom)
    v = np.linspace(-0.3, 0.3, 10)
    kin.cylinder_velocity_mps[:] = v
    plain = _step(Controller(geom), kin).force_desired_n.copy()
    comp = _step(Controller(geom, friction_compensation=0.5), kin).force_desired_n
    coulomb = np.array([geom.cylinder_spec(i).friction_n for i in range(10)])
    viscous = np.array([geom.cylinder_spec(i).viscous_n_s_per_m for i in range(10)])
    np.testing.assert_allclose(comp - plain, 0.5 * (coulomb * np.tanh(v / 0.01) + viscous * v))


# -- lockstep reference rule -----------------------------------------------------------------
def test_reference_selector_rule():
    sel = ReferenceSelector(wait_s=0.02, active_window_s=0.5)
    assert sel.select(5, now=0.0, waited=False) == ('none', None)     # no stream: no waiting
    sel.add(5, 'r5', now=1.0)
    sel.add(6, 'r6', now=1.001)
    assert sel.select(5, now=1.01, waited=False) == ('use', 'r5')
    assert sel.select(7, now=1.01, waited=False) == ('wait', None)   # active stream, late ref
    assert sel.select(7, now=1.03, waited=True) == ('use', 'r6')     # after the wait: newest
    assert sel.select(7, now=2.0, waited=False) == ('none', None)    # stream gone: backdrive
    sel.add(0, 'restart', now=3.0)                                   # replay restarted
    assert sel.select(0, now=3.0, waited=False) == ('use', 'restart')
    assert sel.select(1, now=3.01, waited=True) == ('use', 'restart')


# -- physics evidence (the plant's physics in-process) ---------------------------------------
class _Loop:
    """Plant physics + kinematics + controller, one lockstep step per call."""

    def __init__(self, subject='UNI1', *, attached=True, seed=1, **controller):
        from pam_pogo_sim.physics import PlantSettings, make_plant
        self.geom = g.load_geometry()
        self.plant = make_plant(f'subjects/{subject}.yaml', seed=seed,
                                settings=PlantSettings(robot_attached=attached))
        self.plant.vented = not attached        # armed when attached
        self.loop = ControlLoop(KinematicsEstimator(self.geom), Controller(self.geom, **controller))
        self.zero = np.zeros(10)

    def step(self, reference=None, *, ideal=False):
        o = self.plant.out
        est, c = self.loop.step(o, armed=not o.vented, reference=reference)
        if ideal:
            # An ideal force source in place of the pneumatics (same mechanism, same PD).
            self.plant.step(self.zero, self.zero, ideal_force=c.force_desired_n.copy())
        else:
            self.plant.step(c.valve_a, c.valve_b)
        return est, c


def _amplitude(signal):
    return 0.5 * (np.percentile(signal, 99) - np.percentile(signal, 1))


def test_backdrive_keeps_the_walkers_motion_and_dissipates():
    """Fig. 8 B: in backdrive the walker moves almost as if unattached; the device dissipates."""
    n, skip = int(12.0 / DT), int(3.0 / DT)
    amp = {}
    for attached in (False, True):
        loop = _Loop('UNI1', attached=attached, friction_compensation=0.8)
        y, rot, work_true, work_est, modes = [], [], 0.0, 0.0, set()
        for k in range(n):
            est, c = loop.step()
            o = loop.plant.out
            y.append(o.position[1])
            rot.append(o.position[3])
            if k > 0:                       # sample 0 was taken before arming
                modes.add(c.mode)
            if k >= skip:
                work_true += o.robot_power_w * DT
                work_est += est.cylinder_force_n[:6] @ est.cylinder_velocity_mps[:6] * DT
        amp[attached] = (_amplitude(np.array(y[skip:])), _amplitude(np.array(rot[skip:])))
        if attached:
            assert modes == {'backdrive'}
            device_work = work_true
    lateral_ratio = amp[True][0] / amp[False][0]
    rotation_ratio = amp[True][1] / amp[False][1]
    print(f'backdrive: lateral {lateral_ratio:.3f}, rotation {rotation_ratio:.3f} of the '
          f'unattached walker; device work {device_work:.1f} J (pressure-only estimate '
          f'{work_est:.1f} J) over {(n - skip) * DT:.0f} s')
    assert lateral_ratio >= 0.8
    assert rotation_ratio >= 0.8
    assert device_work < 0.0


def _step_response(axis, force, *, ideal=False, gains_d=TABLE_I_GAINS_D):
    loop = _Loop('UNI1', friction_compensation=0.8, gains_d=gains_d)
    disturbance = np.zeros(12)
    # A passive person: only the step disturbance acts on the body, not the walker's muscles.
    loop.plant.walker.step = lambda q, qd, power, dt, device_force=None: disturbance
    for _ in range(250):
        loop.step()
    x0 = loop.loop.kinematics.estimate.position.copy()
    ref = Reference(0, True, False, x0.copy(), np.zeros(9))
    dev = []
    for k in range(int(3.5 / DT)):
        t = k * DT
        disturbance[axis] = force if 0.5 <= t < 2.0 else 0.0
        ref.step = loop.plant.out.step
        loop.step(ref, ideal=ideal)
        dev.append(loop.plant.out.position[axis] - x0[axis])
    dev = np.array(dev)
    held = dev[int(1.95 / DT)]
    after = dev[int(2.0 / DT):]
    overshoot = -after.min() / held
    beyond = np.nonzero(np.abs(after) > 0.1 * abs(held))[0]
    settle = beyond[-1] * DT if beyond.size else 0.0
    return held, overshoot, settle, after[-1]


def test_position_mode_holds_a_pose_against_a_step_disturbance():
    """PD of eq. (1), Table I: static stiffness G_P, and the damping of the Table I gains.

    The pneumatic loop is compared with an ideal force source running the same PD on the same
    mechanism: equal deflection, overshoot and settling mean the inner force loop is transparent
    and the damping is the Table I gains'. Doubling G_D visibly damps the response more.
    """
    force = 50.0                            # N, lateral step disturbance
    held, overshoot, settle, final = _step_response(1, force)
    assert held == pytest.approx(force / TABLE_I_GAINS_P[1], rel=0.15)    # ~18 mm
    assert abs(final) < 1e-3                                              # back to the pose
    ideal = _step_response(1, force, ideal=True)
    assert overshoot == pytest.approx(ideal[1], abs=0.04)
    assert settle == pytest.approx(ideal[2], rel=0.15, abs=0.05)
    stiffer_d = _step_response(1, force, gains_d=np.array(TABLE_I_GAINS_D) * 2.0)
    assert stiffer_d[1] < overshoot - 0.03
    print(f'position hold: deflection {held * 1e3:.1f} mm (F/G_P {force / 2800 * 1e3:.1f} mm), '
          f'overshoot {overshoot:.2f} (ideal PD {ideal[1]:.2f}, 2 G_D {stiffer_d[1]:.2f}), '
          f'settling {settle:.2f} s (ideal {ideal[2]:.2f} s)')
