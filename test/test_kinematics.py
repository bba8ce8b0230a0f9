"""Kinematics core: Pinocchio tripod solver, redundancy check, velocity filter, bad input."""
from __future__ import annotations

import numpy as np
import pytest

from pam_pogo_core import geometry as g
from pam_pogo_core.errors import ConfigError
from pam_pogo_core.kinematics import (REASONS, KinematicsEstimator, PamPogoKinematics,
                                      VelocityFilter)
from pam_pogo_core.pneumatics import net_force


@pytest.fixture(scope='module')
def geom() -> g.Geometry:
    return g.load_geometry()


@pytest.fixture(scope='module')
def solver(geom: g.Geometry) -> PamPogoKinematics:
    return PamPogoKinematics(geom)


def _workspace_poses(geom: g.Geometry, n: int, seed: int) -> np.ndarray:
    """Random 9-D task positions over the paper's workspace whose lengths are within stroke."""
    rng = np.random.default_rng(seed)
    hip_lo, hip_hi = geom.hip_flexion_range_rad
    knee_lo = geom.pogo_cylinder.min_length_m
    knee_hi = geom.pogo_cylinder.max_length_m
    out = []
    while len(out) < n:
        t = np.array([rng.uniform(-0.125, 0.125), rng.uniform(-0.125, 0.125),
                      rng.uniform(-0.10, 0.10), rng.uniform(-np.radians(40), np.radians(40)),
                      rng.uniform(-np.radians(15), np.radians(15)),
                      rng.uniform(hip_lo, hip_hi), rng.uniform(knee_lo, knee_hi),
                      rng.uniform(hip_lo, hip_hi), rng.uniform(knee_lo, knee_hi)])
        lengths = g.cylinder_lengths(geom, t)
        if np.all(lengths >= geom.min_length_m) and np.all(lengths <= geom.max_length_m):
            out.append(t)
    return np.array(out)


def test_pinocchio_model_is_the_plant_geometry(geom, solver):
    # The Pinocchio forward model and geometry.pam_lengths (what the plant uses) agree exactly.
    for t in _workspace_poses(geom, 50, seed=3):
        np.testing.assert_allclose(solver.pam_lengths(t[:5]), g.pam_lengths(geom, t[:5]),
                                   atol=1e-12)


def test_round_trip_over_the_workspace(geom, solver):
    poses = _workspace_poses(geom, 1500, seed=1)
    worst = np.zeros(9)
    for t in poses:
        sol = solver.solve(g.cylinder_lengths(geom, t))
        assert sol.converged
        worst = np.maximum(worst, np.abs(sol.position - t))
        assert sol.residual_rms_m < 1e-9
    lin = [0, 1, 2, 6, 8]
    ang = [3, 4, 5, 7]
    assert worst[lin].max() < 1e-4, worst          # 0.1 mm
    assert np.degrees(worst[ang].max()) < 0.05, worst


def test_noisy_readings_stay_within_accuracy(geom, solver):
    rng = np.random.default_rng(7)
    for t in _workspace_poses(geom, 200, seed=2):
        noisy = g.cylinder_lengths(geom, t) + rng.normal(0.0, 2e-5, g.N_CYL)
        sol = solver.solve(noisy)
        assert sol.converged
        assert np.abs(sol.position[[0, 1, 2]] - t[[0, 1, 2]]).max() < 1e-3
        assert sol.residual_rms_m < 1e-4


def test_length_jacobian_matches_finite_differences(geom, solver):
    for t in _workspace_poses(geom, 20, seed=4):
        sol = solver.solve(g.cylinder_lengths(geom, t))
        jac = sol.length_jacobian.copy()
        num = np.zeros_like(jac)
        h = 1e-6
        for j in range(9):
            e = np.zeros(9)
            e[j] = h
            diff = g.cylinder_lengths(geom, t + e) - g.cylinder_lengths(geom, t - e)
            num[:, j] = diff / (2 * h)
        np.testing.assert_allclose(jac, num, atol=1e-7)


def test_trilateration_finds_the_ball_joints(geom, solver):
    t = np.array([0.05, -0.04, 0.03, 0.3, -0.1, 0.0, 0.4, 0.0, 0.4])
    ball = solver.trilaterate(g.cylinder_lengths(geom, t)[:6])
    np.testing.assert_allclose(ball, g.apex_points(geom, t[:5])[[0, 3]], atol=1e-12)


def _left_null(solver, lengths):
    jac = solver.solve(lengths).length_jacobian[:6, :5]
    u = np.linalg.svd(jac)[0]
    return np.abs(u[:, 5])


def test_wrong_belt_width_trips_the_redundancy_check(geom):
    # Readings of a belt 1 cm wider than configured: inconsistent with every 5-DOF pose.
    est = KinematicsEstimator(geom, redundancy_bound_m=1e-3)
    wide = g.Geometry(**{**geom.__dict__, 'apex_local_m': geom.apex_local_m * (0.21 / 0.20)})
    lengths = g.cylinder_lengths(wide, np.zeros(9) + [0, 0, 0, 0, 0, 0, 0.4, 0, 0.4])
    out = est.update(1, lengths, np.full(10, 2e5), np.full(10, 2e5))
    assert out.valid and not out.redundancy_ok
    assert out.redundancy_residual_m > 1e-3


def test_single_corrupted_cylinder_trips_the_check(geom, solver):
    """A corruption trips the check wherever the geometry makes it observable.

    Six lengths sense five DOF: the only consistency condition is along the left null vector
    n of the length Jacobian, so an error e on cylinder i shows as an RMS misfit of about
    |n_i| e / sqrt(6). The lateral cylinders (2, 5) always have |n_i| > 0.12; the rear ones
    have |n_i| ~ 0.15 near the neutral pose but it vanishes at some extreme poses, where a
    rear-cylinder error moves the ball joint along the belt-width-preserving direction.
    """
    bound = 1e-3
    est = KinematicsEstimator(geom, redundancy_bound_m=bound)
    p = np.full(10, 2e5)
    step = 0
    rng = np.random.default_rng(11)
    checked = 0
    for t in _workspace_poses(geom, 300, seed=5):
        clean = g.cylinder_lengths(geom, t)
        null = _left_null(solver, clean)
        for i in range(6):
            delta = 0.03 * rng.choice([-1.0, 1.0])
            bad = clean.copy()
            bad[i] += delta
            if bad[i] < geom.min_length_m[i] or bad[i] > geom.max_length_m[i]:
                continue
            step += 1
            out = est.update(step, bad, p, p)
            predicted = null[i] * 0.03 / np.sqrt(6.0)
            if i in (2, 5):
                assert not out.redundancy_ok, (t, i)       # lateral: everywhere
            if predicted > 2.0 * bound:
                checked += 1
                assert not out.redundancy_ok, (t, i, predicted)
            step += 1
            assert est.update(step, clean, p, p).redundancy_ok
    assert checked > 600
    # Near the neutral pose every single cylinder is observable.
    for i in range(6):
        bad = g.cylinder_lengths(geom, np.array([0, 0, 0, 0, 0, 0, 0.4, 0, 0.4]))
        bad[i] += 0.03
        step += 1
        assert not est.update(step, bad, p, p).redundancy_ok, i


@pytest.mark.parametrize('garbage', [np.nan, np.inf, -np.inf])
def test_non_finite_input_is_reported_and_the_last_good_pose_held(geom, garbage):
    est = KinematicsEstimator(geom)
    t = np.array([0.02, 0.01, -0.01, 0.1, 0.05, 0.1, 0.4, -0.1, 0.38])
    good = g.cylinder_lengths(geom, t)
    p = np.full(10, 2e5)
    for k in range(20):
        est.update(k, good, p, p)
    held = est.estimate.position.copy()
    bad = good.copy()
    bad[3] = garbage
    out = est.update(20, bad, p, p)
    assert not out.valid and out.reason == 'non_finite_length'
    np.testing.assert_array_equal(out.position, held)
    assert not out.redundancy_ok
    bad_p = p.copy()
    bad_p[7] = garbage
    out = est.update(21, good, bad_p, p, garbage, True)
    assert not out.valid and out.reason == 'non_finite_pressure'
    # Forwarded chamber state: pressures held with the pose, the supply when finite, vent flag.
    np.testing.assert_array_equal(out.pressure_a_pa, p)
    assert out.supply_pressure_pa == 0.0 and out.vented
    assert est.reason_counts['non_finite_length'] == 1
    assert est.reason_counts['non_finite_pressure'] == 1
    for arr in (out.position, out.velocity, out.task_force, out.cylinder_force_n,
                out.cylinder_length_m, out.cylinder_velocity_mps, out.length_jacobian):
        assert np.all(np.isfinite(arr))
    out = est.update(22, good, p, p)
    assert out.valid


def test_fuzzed_garbage_never_yields_nan(geom):
    est = KinematicsEstimator(geom)
    rng = np.random.default_rng(0)
    p = np.full(10, 2e5)
    seen = set()
    for k in range(3000):
        kind = k % 6
        if kind == 0:
            lengths = rng.uniform(-1.0, 2.0, 10)
        elif kind == 1:
            lengths = rng.uniform(0.44, 0.76, 10)             # in stroke, inconsistent
        elif kind == 2:
            lengths = 10.0 ** rng.uniform(-300, 300, 10) * rng.choice([-1, 1], 10)
        elif kind == 3:
            lengths = g.cylinder_lengths(geom, np.array([0, 0, 0, 0, 0, 0, .4, 0, .4]))
            lengths[rng.integers(10)] = rng.choice([np.nan, np.inf, 0.0, 1e9])
        elif kind == 4:
            lengths = np.r_[rng.uniform(0.46, 0.74, 6), np.full(4, 0.35)]
        else:
            lengths = g.cylinder_lengths(geom, np.array([0.05, -0.05, 0.03, 0.3, 0.1, 0.3,
                                                         0.4, 0.3, 0.4]))
        out = est.update(k, lengths, p, p)
        seen.add(out.reason)
        for arr in (out.position, out.velocity, out.task_force, out.cylinder_force_n,
                    out.length_jacobian, out.cylinder_velocity_mps):
            assert np.all(np.isfinite(arr)), (k, lengths)
        assert np.isfinite(out.redundancy_residual_m)
    assert {'out_of_stroke', 'non_finite_length', ''} <= seen
    assert set(est.reason_counts) == set(REASONS)


def test_hip_beyond_linkage_reach_is_invalid(geom, solver):
    est = KinematicsEstimator(geom)
    lengths = g.cylinder_lengths(geom, np.array([0, 0, 0, 0, 0, 0, 0.4, 0, 0.4]))
    lengths[6] = solver.hip_length_range_m[1] + 0.01       # within stroke, beyond the dead point
    assert lengths[6] < geom.pogo_cylinder.max_length_m
    out = est.update(0, lengths, np.full(10, 2e5), np.full(10, 2e5))
    assert not out.valid and out.reason == 'hip_out_of_reach'


def test_hip_angle_matches_geometry(geom, solver):
    q = np.linspace(*geom.hip_flexion_range_rad, 101)
    lengths = geom.hip_cylinder.length(q)
    np.testing.assert_allclose(solver.hip_angle(lengths), q, atol=1e-6)
    np.testing.assert_allclose(solver.hip_angle(lengths), geom.hip_cylinder.angle(lengths),
                               atol=1e-6)


@pytest.mark.parametrize('order', [1, 2])
def test_velocity_filter_tracks_a_ramp_and_attenuates_at_cutoff(order):
    dt, fc = 0.002, 20.0
    filt = VelocityFilter(2, dt, fc, order)
    for k in range(400):
        v = filt.update(np.array([0.3 * k * dt, -2.0 * k * dt]))
    np.testing.assert_allclose(v, [0.3, -2.0], rtol=1e-6)
    # Sine at the cutoff: the derivative's amplitude is attenuated by -3 dB (bilinear, prewarped).
    filt = VelocityFilter(1, dt, fc, order)
    n = 4000
    t = np.arange(n) * dt
    x = 0.01 * np.sin(2 * np.pi * fc * t)
    out = np.array([filt.update(np.array([xi]))[0] for xi in x])
    tail = slice(n // 2, n)
    amp = np.sqrt(2.0) * np.std(out[tail])
    raw_amp = 0.01 * 2 * np.pi * fc * np.sinc(fc * dt)  # backward difference of the sine
    assert amp / raw_amp == pytest.approx(1 / np.sqrt(2), rel=0.03)
    # Well below cutoff it passes, well above it blocks (2nd order more so).
    for f, lo, hi in ((2.0, 0.97, 1.01), (100.0, 0.0, 0.25 if order == 1 else 0.06)):
        filt = VelocityFilter(1, dt, fc, order)
        x = np.sin(2 * np.pi * f * t)
        out = np.array([filt.update(np.array([xi]))[0] for xi in x])
        ratio = np.sqrt(2.0) * np.std(out[tail]) / (2 * np.pi * f * np.sinc(f * dt))
        assert lo <= ratio <= hi, (f, ratio)


def test_velocity_filter_rejects_bad_settings():
    with pytest.raises(ConfigError, match='Nyquist'):
        VelocityFilter(3, 0.002, 300.0)
    with pytest.raises(ConfigError, match='order'):
        VelocityFilter(3, 0.002, 20.0, order=3)
    with pytest.raises(ConfigError, match='period'):
        VelocityFilter(3, 0.0, 20.0)


def test_estimator_velocity_steps_and_gaps(geom):
    est = KinematicsEstimator(geom, velocity_cutoff_hz=40.0)
    dt = 0.002
    v_true = np.array([0.1, -0.05, 0.02, 0.2, -0.1, 0.5, 0.03, -0.4, -0.02])
    x0 = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.1, 0.4, 0.1, 0.4])
    p = np.full(10, 2e5)
    step = 0
    for step in range(0, 300):
        out = est.update(step, g.cylinder_lengths(geom, x0 + v_true * step * dt), p, p)
    np.testing.assert_allclose(out.velocity, v_true, rtol=1e-3, atol=1e-5)
    jac = out.length_jacobian
    np.testing.assert_allclose(out.cylinder_velocity_mps, jac @ v_true, rtol=5e-3, atol=1e-4)
    # A repeated step (plant re-publishing) changes nothing.
    before = out.velocity.copy()
    again = est.update(step, g.cylinder_lengths(geom, x0 + v_true * (step + 5) * dt), p, p)
    np.testing.assert_array_equal(again.velocity, before)
    # A skipped sample: the derivative spans the gap, no spike.
    step += 2
    out = est.update(step, g.cylinder_lengths(geom, x0 + v_true * step * dt), p, p)
    np.testing.assert_allclose(out.velocity, v_true, rtol=2e-3, atol=1e-5)
    # Step backwards (plant reset): filters restart from zero velocity.
    out = est.update(3, g.cylinder_lengths(geom, x0), p, p)
    assert out.valid
    np.testing.assert_array_equal(out.velocity, np.zeros(9))


def test_forces_from_pressures_and_virtual_work(geom):
    est = KinematicsEstimator(geom)
    rng = np.random.default_rng(2)
    t = np.array([0.03, -0.02, 0.01, 0.2, 0.05, 0.2, 0.40, -0.1, 0.37])
    p_a = rng.uniform(1.1e5, 4.0e5, 10)
    p_b = rng.uniform(1.1e5, 4.0e5, 10)
    out = est.update(0, g.cylinder_lengths(geom, t), p_a, p_b)
    f = net_force(p_a, p_b, geom.area_a_m2, geom.area_b_m2, geom.atmosphere_pa)
    np.testing.assert_allclose(out.cylinder_force_n, f)
    # Virtual work: the task force does the work of the cylinder forces on a small motion.
    dq = rng.normal(0, 1e-6, 9)
    dl = g.cylinder_lengths(geom, t + dq) - g.cylinder_lengths(geom, t)
    assert out.task_force @ dq == pytest.approx(f @ dl, rel=1e-4)
