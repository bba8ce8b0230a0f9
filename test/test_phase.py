"""Unit tests of pam_pogo_core.phase on synthetic gait signals (no ROS)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from pam_pogo_core import phase
from pam_pogo_core.errors import TeachError
from pam_pogo_core.geometry import load_geometry

DT = 0.002


# ------------------------------------------------------------------ synthetic walker
def _base_pattern(phi: np.ndarray) -> np.ndarray:
    a = 2.0 * np.pi * np.asarray(phi, dtype=float)
    out = np.zeros(np.shape(phi) + (9,))
    out[..., 0] = 0.010 * np.sin(2 * a) + 0.002 * np.sin(a)          # forward, double frequency
    out[..., 1] = -0.030 * np.cos(a) + 0.004 * np.cos(2 * a + 0.5)    # lateral
    out[..., 2] = 0.008 * np.cos(2 * a)                                # vertical
    out[..., 3] = 0.08 * np.sin(a + 0.3)                               # rotation
    out[..., 4] = 0.05 * np.sin(a - 0.4)                               # obliquity
    out[..., 5] = 0.30 * np.sin(a + 1.0)                               # left hip
    out[..., 6] = 0.40 + 0.03 * np.sin(2 * a)                          # left knee cylinder
    out[..., 7] = 0.30 * np.sin(a + 1.0 + np.pi)                       # right hip
    out[..., 8] = 0.40 + 0.03 * np.sin(2 * a + np.pi)                  # right knee cylinder
    return out


_GRID = np.arange(100_000) / 100_000
_PHI_MIN = float(_GRID[np.argmin(_base_pattern(_GRID)[:, 1])])
HEEL_PHASE = 0.3   # right heel strike of the synthetic walker


def pattern(phi: np.ndarray) -> np.ndarray:
    """The synthetic walker's 9-D pose at gait phase phi (phase 0 = its lateral minimum)."""
    return _base_pattern((np.asarray(phi) + _PHI_MIN) % 1.0)


def pattern_rate(phi: np.ndarray) -> np.ndarray:
    h = 1e-5
    return (pattern((np.asarray(phi) + h) % 1.0) - pattern((np.asarray(phi) - h) % 1.0)) / (2 * h)


def synthetic_walk(duration_s: float, *, cadence_hz: float = 1.0, cv: float = 0.02,
                   noise_m: float = 3e-4, seed: int = 0, phase0: float = 0.0):
    """A walker with per-stride cadence variability: (t, position, velocity, phase, footswitch)."""
    rng = np.random.default_rng(seed)
    n = int(round(duration_s / DT))
    t = np.arange(n) * DT
    # Per-stride frequencies, expanded to samples by integrating the phase stride by stride.
    n_strides = int(duration_s * cadence_hz * 1.5) + 3
    f_stride = cadence_hz * (1.0 + cv * rng.standard_normal(n_strides))
    f_stride = np.clip(f_stride, 0.3 * cadence_hz, 3.0 * cadence_hz)
    durations = 1.0 / f_stride
    bounds = np.concatenate([[0.0], np.cumsum(durations)]) - (phase0 * durations[0])
    idx = np.clip(np.searchsorted(bounds, t, side='right') - 1, 0, n_strides - 1)
    phi = idx + (t - bounds[idx]) / durations[idx]
    freq = f_stride[idx]
    pos = pattern(phi % 1.0) + noise_m * rng.standard_normal((n, 9))
    vel = pattern_rate(phi % 1.0) * freq[:, None] + 10 * noise_m * rng.standard_normal((n, 9))
    right = ((phi - HEEL_PHASE) % 1.0) < 0.6
    return t, pos, vel, phi % 1.0, right


def rising_edges(t: np.ndarray, closed: np.ndarray) -> np.ndarray:
    return t[1:][closed[1:] & ~closed[:-1]]


@pytest.fixture(scope='module')
def taught():
    t, pos, vel, _, right = synthetic_walk(30.0, cadence_hz=0.9, seed=1)
    return phase.compute_mean_trajectory(t, pos, vel, heel_strikes=rising_edges(t, right),
                                         has_pogo=True)


# ------------------------------------------------------------------ teach
def test_mean_trajectory_recovers_the_taught_cycle(taught):
    mean, report = taught
    assert report.cycles_found >= 24
    assert report.cycles_used == report.cycles_found
    assert mean.period_s == pytest.approx(1 / 0.9, rel=0.02)
    truth = pattern(np.arange(mean.samples) / mean.samples)
    amp = 0.5 * (truth.max(axis=0) - truth.min(axis=0))
    # Within 5% of each axis's half-range (noise 0.3 mm, cadence variability 2%); a cycle start
    # off by 5% of the cycle would already give 30% on the stride-frequency axes.
    assert np.all(np.abs(mean.position - truth).max(axis=0) < 0.05 * amp)
    vtruth = pattern_rate(np.arange(mean.samples) / mean.samples) / mean.period_s
    vamp = 0.5 * (vtruth.max(axis=0) - vtruth.min(axis=0))
    assert np.all(np.abs(mean.velocity - vtruth).max(axis=0) < 0.05 * vamp)
    assert mean.has_pogo and mean.cycles == report.cycles_used
    assert mean.heel_strike_phase == pytest.approx(HEEL_PHASE, abs=0.01)


def test_cycle_starts_at_the_lateral_minimum(taught):
    mean, _ = taught
    k = int(np.argmin(mean.position[:, 1]))
    assert min(k, mean.samples - k) / mean.samples < 0.01


def test_treadmill_drift_is_removed_so_the_cycle_closes():
    t, pos, vel, _, _ = synthetic_walk(20.0, seed=2)
    pos[:, 0] += 0.004 * t            # walker drifting forward 4 mm/s on the belt
    vel[:, 0] += 0.004
    mean, _ = phase.compute_mean_trajectory(t, pos, vel)
    step_at_wrap = abs(mean.position[0, 0] - mean.position[-1, 0])
    typical_step = np.abs(np.diff(mean.position[:, 0])).max()
    assert step_at_wrap < 3 * typical_step
    assert abs(mean.velocity[:, 0].mean()) < 5e-4


def test_too_short_teach_is_rejected_with_the_reason():
    t, pos, vel, _, _ = synthetic_walk(3.5, seed=3)
    with pytest.raises(TeachError, match='too short.*cycles'):
        phase.compute_mean_trajectory(t, pos, vel)


def test_irregular_teach_is_rejected_with_the_reason():
    t, pos, vel, _, _ = synthetic_walk(40.0, cv=0.25, seed=4)
    with pytest.raises(TeachError, match='irregular'):
        phase.compute_mean_trajectory(t, pos, vel)


def test_standing_still_is_not_a_gait():
    t = np.arange(5000) * DT
    rng = np.random.default_rng(5)
    pos = 3e-4 * rng.standard_normal((t.size, 9))
    with pytest.raises(TeachError, match='no gait'):
        phase.compute_mean_trajectory(t, pos, np.zeros_like(pos))


def test_a_stumble_is_dropped_and_the_rest_averaged():
    t, pos, vel, _, _ = synthetic_walk(30.0, seed=6)
    # Freeze the walker for 0.7 s mid-teach: one cycle becomes 1.7 s long.
    i0, n = 7500, 350
    pos[i0:] = np.concatenate([np.repeat(pos[i0:i0 + 1], n, axis=0), pos[i0:-n]])
    vel[i0:i0 + n] = 0.0
    mean, report = phase.compute_mean_trajectory(t, pos, vel)
    assert report.dropped and 'period' in report.dropped[0][1]
    assert report.cycles_used == report.cycles_found - len(report.dropped)
    assert mean.period_s == pytest.approx(1.0, rel=0.03)


def test_non_increasing_time_is_rejected():
    t, pos, vel, _, _ = synthetic_walk(10.0, seed=7)
    t[100] = t[99]
    with pytest.raises(TeachError, match='increasing'):
        phase.compute_mean_trajectory(t, pos, vel)


def test_teach_buffer_grows_and_reports_overflow():
    buf = phase.TeachBuffer(max_samples=100, initial_samples=30)
    for i in range(120):
        buf.append(i * DT, np.full(9, i), np.full(9, -i))
    assert len(buf) == 100 and buf.overflowed
    assert buf.position[99, 0] == 99 and buf.velocity[50, 3] == -50
    assert buf.duration_s == pytest.approx(99 * DT)
    buf.clear()
    assert len(buf) == 0 and not buf.overflowed


# ------------------------------------------------------------------ files
def test_save_load_round_trip(taught, tmp_path):
    mean, _ = taught
    path = mean.save(tmp_path / 'ref.npz')
    back = phase.MeanTrajectory.load(path)
    np.testing.assert_array_equal(back.position, mean.position)
    np.testing.assert_array_equal(back.velocity, mean.velocity)
    assert back.period_s == mean.period_s and back.cycles == mean.cycles
    assert back.has_pogo and back.heel_strike_phase == mean.heel_strike_phase
    assert back.source == str(path)
    with np.load(path) as z:
        assert tuple(z['axis_names']) == phase.TASK_AXIS_NAMES
        assert tuple(z['axis_units'])[1] == 'm' and int(z['version']) == phase.FORMAT_VERSION


def test_save_refuses_to_overwrite(taught, tmp_path):
    mean, _ = taught
    path = tmp_path / 'ref.npz'
    path.write_bytes(b'precious')
    with pytest.raises(phase.MeanTrajectoryError, match='exists'):
        mean.save(path)
    assert path.read_bytes() == b'precious'
    mean.save(path, overwrite=True)
    assert phase.MeanTrajectory.load(path).samples == mean.samples
    with pytest.raises(phase.MeanTrajectoryError, match='.npz'):
        mean.save(tmp_path / 'ref.txt')
    assert [p.name for p in tmp_path.iterdir()] == ['ref.npz']   # no temporary left behind


def _write(path, **fields):
    base = dict(version=1, position=np.zeros((50, 9)), velocity=np.zeros((50, 9)), period_s=1.0,
                axis_names=np.array(phase.TASK_AXIS_NAMES),
                axis_units=np.array(phase.TASK_AXIS_UNITS))
    base.update(fields)
    base = {k: v for k, v in base.items() if v is not None}
    np.savez(path, **base)
    return path


@pytest.mark.parametrize('fields, match', [
    ({'position': None}, 'missing fields'),
    ({'version': 99}, 'version 99 not supported'),
    ({'axis_names': np.array(['a'] * 9)}, 'not the workcell axes'),
    ({'axis_units': np.array(['mm'] * 9)}, 'units'),
    ({'position': np.full((50, 9), np.nan)}, 'finite'),
    ({'velocity': np.zeros((40, 9))}, 'shape'),
    ({'position': np.zeros((50, 6)), 'velocity': np.zeros((50, 6))}, r'\(N, 9\)'),
    ({'period_s': -1.0}, 'period_s'),
    ({'position': np.zeros((5, 9)), 'velocity': np.zeros((5, 9))}, 'at least'),
])
def test_load_rejects_bad_files_clearly(tmp_path, fields, match):
    path = _write(tmp_path / 'bad.npz', **fields)
    with pytest.raises(phase.MeanTrajectoryError, match=match):
        phase.MeanTrajectory.load(path)


def test_load_rejects_missing_and_non_npz_files(tmp_path):
    with pytest.raises(phase.MeanTrajectoryError, match='no such file'):
        phase.MeanTrajectory.load(tmp_path / 'absent.npz')
    junk = tmp_path / 'junk.npz'
    junk.write_text('not a zip')
    with pytest.raises(phase.MeanTrajectoryError, match='not a mean-trajectory'):
        phase.MeanTrajectory.load(junk)


def test_planned_pattern_gets_its_velocity_from_the_positions():
    n = 400
    T = np.arange(n) / n
    pos = np.zeros((n, 9))
    pos[:, 1] = 0.02 * np.sin(2 * np.pi * T)
    mean = phase.MeanTrajectory.from_positions(pos, 1.25)
    expected = 0.02 * 2 * np.pi / 1.25 * np.cos(2 * np.pi * T)
    np.testing.assert_allclose(mean.velocity[:, 1], expected, atol=1e-4 * expected.max() * 10)
    assert mean.source == 'planner' and mean.cycles == 0


def test_pam_reteach_keeps_the_old_pogo_axes(taught):
    old, _ = taught
    t, pos, vel, _, _ = synthetic_walk(20.0, cadence_hz=1.1, seed=8)
    new, _ = phase.compute_mean_trajectory(t, pos, vel, config=phase.TeachConfig(samples=500))
    merged = new.with_pogo_from(old)
    assert merged.has_pogo and merged.samples == 500 and merged.period_s == new.period_s
    np.testing.assert_allclose(merged.position[:, 5], old.resampled(500).position[:, 5])
    np.testing.assert_allclose(merged.velocity[:, 5],
                               old.resampled(500).velocity[:, 5] * old.period_s / new.period_s)
    np.testing.assert_array_equal(merged.position[:, :5], new.position[:, :5])


# ------------------------------------------------------------------ eq. (2)
def test_phase_estimate_follows_a_walker_at_another_cadence(taught):
    mean, _ = taught
    est = phase.PhaseEstimator(mean)
    t, pos, vel, truth, _ = synthetic_walk(15.0, cadence_hz=0.97, seed=9)
    t_est = np.array([est.estimate(pos[i], vel[i])[0] for i in range(0, t.size, 5)])
    err = phase.wrap_phase(t_est - truth[::5])
    assert abs(err.mean()) < 0.005
    assert err.std() < 0.01


def test_phase_estimate_is_unit_free_and_weighted(taught):
    mean, _ = taught
    t, pos, vel, truth, _ = synthetic_walk(6.0, seed=10)
    # Corrupt the lateral position badly: with its weight at zero the estimate does not care.
    bad = pos.copy()
    bad[:, 1] = 0.03 * np.sin(2 * np.pi * 3.7 * t)
    w = np.ones(18)
    w[1] = 0.0
    est_w = phase.PhaseEstimator(mean, w)
    est_u = phase.PhaseEstimator(mean)
    e_w = phase.wrap_phase(np.array([est_w.estimate(bad[i], vel[i])[0] for i in range(0, t.size, 7)])
                           - truth[::7])
    e_u = phase.wrap_phase(np.array([est_u.estimate(bad[i], vel[i])[0] for i in range(0, t.size, 7)])
                           - truth[::7])
    assert np.abs(e_w).max() < 0.03
    assert np.sqrt(np.mean(e_u ** 2)) > 2 * np.sqrt(np.mean(e_w ** 2))
    # Unit-free: the same walk in millimetres (reference and state) gives the same estimate.
    mm = phase.MeanTrajectory(mean.position * 1000, mean.velocity * 1000, mean.period_s,
                              has_pogo=True)
    a = phase.PhaseEstimator(mean).estimate(pos[123], vel[123])[0]
    b = phase.PhaseEstimator(mm).estimate(pos[123] * 1000, vel[123] * 1000)[0]
    assert a == pytest.approx(b, abs=1e-9)


def test_pogo_signals_do_not_count_when_pogo_was_not_taught(taught):
    mean, _ = taught
    pam_only = phase.MeanTrajectory(mean.position, mean.velocity, mean.period_s, has_pogo=False)
    est = phase.PhaseEstimator(pam_only)
    assert not np.any(est.weights[phase.POGO_STATE])
    _, pos, vel, truth, _ = synthetic_walk(4.0, seed=11)
    pos[:, 5:9] = 5.0       # legs detached, cylinders at some unrelated length
    vel[:, 5:9] = 0.0
    e = phase.wrap_phase(np.array([est.estimate(pos[i], vel[i])[0] for i in range(0, 2000, 9)])
                         - truth[:2000:9])
    assert np.abs(e).max() < 0.03


def test_weights_are_validated(taught):
    mean, _ = taught
    with pytest.raises(ValueError, match='18'):
        phase.PhaseEstimator(mean, np.ones(9))
    with pytest.raises(ValueError, match='non-negative'):
        phase.PhaseEstimator(mean, -np.ones(18))
    with pytest.raises(ValueError, match='no signal'):
        phase.PhaseEstimator(mean, np.zeros(18))


# ------------------------------------------------------------------ eqs. (3)-(6)
@pytest.mark.parametrize('t_est, t_rep, e', [
    (0.30, 0.20, 0.10),      # eq. (5): replay lagging by 10%
    (0.20, 0.45, -0.25),     # eq. (5): replay leading by 25%
    (0.05, 0.90, 0.15),      # eq. (6) side: e = -0.85 -> +0.15 (skip forward over the wrap)
    (0.95, 0.10, -0.15),     # eq. (6): e = +0.85 -> -0.15
    (0.80, 0.10, -0.30),     # e = 0.7 > 0.5 -> e - 1
    (0.10, 0.80, 0.30),      # eq. (4): e = -0.7 -> e + 1
])
def test_timing_error_wraps_as_eqs_4_to_6(t_est, t_rep, e):
    assert phase.timing_error(t_est, t_rep) == pytest.approx(e)


def test_replay_timer_speed_law_and_saturation():
    timer = phase.ReplayTimer(1 / 1.2, gain=2.5, min_speed_ratio=0.0, max_speed_ratio=2.0)
    f0 = 1 / 1.2
    assert timer.speed(0.1) == pytest.approx(f0 + 0.25)
    assert timer.speed(-0.5) == 0.0                     # never backwards
    assert timer.speed(0.5) == pytest.approx(2 * f0)    # never too fast
    assert timer.speed(0.4, sync=False) == f0           # condition D
    timer.reset(0.99)
    timer.advance(f0, 0.024)                            # 0.99 + 0.02 -> wraps, keeps the rest
    assert timer.t_rep == pytest.approx(0.01)
    with pytest.raises(ValueError, match='backwards'):
        phase.ReplayTimer(1.0, min_speed_ratio=-0.1)


def test_sync_off_replays_exactly_one_cycle_per_period():
    timer = phase.ReplayTimer(1 / 1.1)
    timer.reset(0.0)
    wraps = 0
    for _ in range(int(round(3 * 1.1 / DT))):
        before = timer.t_rep
        timer.step(0.5, DT, sync=False)   # the estimate is ignored
        wraps += timer.t_rep < before
    # Three periods of replay advance the timer by exactly three cycles (within rounding).
    assert wraps + timer.t_rep == pytest.approx(3.0, abs=1e-6)


def _closed_loop(walker_hz: float, f0: float, sync: bool, duration_s: float, *,
                 step_at_s: float | None = None, step_hz: float | None = None):
    """Replay timer following an ideal phase estimate of a walker: the lag history."""
    timer = phase.ReplayTimer(f0)
    t_w = 0.0
    timer.reset(0.0)
    lags = []
    for k in range(int(duration_s / DT)):
        f = step_hz if step_at_s is not None and k * DT >= step_at_s else walker_hz
        e, _ = timer.step(t_w % 1.0, DT, sync)
        lags.append(e)
        t_w += f * DT
    return np.array(lags)


def test_sync_on_locks_and_sync_off_drifts():
    f0 = 1.0
    walker = 1.08   # 8% faster than taught
    off = _closed_loop(walker, f0, sync=False, duration_s=60.0)
    # Without sync the lag passes through half a cycle (it wraps) within 60 s.
    assert np.abs(off).max() > 0.49
    on = _closed_loop(walker, f0, sync=True, duration_s=60.0)
    tail = on[int(10 / DT):]
    # With sync a constant lag remains, (f_w - f0) / K, with no drift.
    assert tail.std() < 0.002
    assert tail.mean() == pytest.approx((walker - f0) / 2.5, abs=0.002)


def test_footswitch_baseline_tracks_clean_and_degrades_with_glitches():
    f0, walker = 1.0, 1.07
    rng = np.random.default_rng(12)

    def run(glitch_rate_hz: float) -> np.ndarray:
        timer = phase.ReplayTimer(f0)
        fs = phase.FootswitchSync(f0, HEEL_PHASE)
        timer.reset(0.0)
        t_w = 0.0
        errs = []
        glitch_until = -1.0
        for k in range(int(60.0 / DT)):
            t = k * DT
            closed = ((t_w - HEEL_PHASE) % 1.0) < 0.6
            if rng.random() < glitch_rate_hz * DT:
                glitch_until = t + 0.02
            if t < glitch_until:
                closed = not closed           # a bouncing switch
            fs.update(t, closed, timer.t_rep)
            errs.append(phase.timing_error(t_w % 1.0, timer.t_rep))
            timer.advance(fs.speed, DT)
            t_w += walker * DT
        return np.array(errs[int(10 / DT):])

    clean = run(0.0)
    glitchy = run(0.5)
    print(f'footswitch baseline lag SD: clean {clean.std():.4f}, glitchy {glitchy.std():.4f}')
    assert clean.std() < 0.05 and abs(clean.mean()) < 0.1
    assert glitchy.std() > 2 * clean.std()


def _heel_walk(duration_s: float, *, bias, chatter_hz: float = 0.0, seed: int = 3,
               cadence_hz=lambda t: np.full_like(t, 1.05)):
    """A walker's true phase, their right heel switch and an eq. (2) estimate that reads
    ``truth + bias(t)`` (the robot's motion, not theirs). Chatter: switch toggles of 10-60 ms
    at random times, in swing and in stance alike."""
    rng = np.random.default_rng(seed)
    n = int(duration_s / DT)
    t = np.arange(n) * DT
    truth = np.cumsum(cadence_hz(t) * DT) % 1.0
    closed = ((truth - HEEL_PHASE) % 1.0) < 0.6
    if chatter_hz:
        for start in rng.uniform(0.0, duration_s, int(chatter_hz * duration_s)):
            span = (t >= start) & (t < start + rng.uniform(0.01, 0.06))
            closed[span] = ~closed[span]
    return t, truth, closed, (truth + bias(t)) % 1.0


def _anchored_errors(t, truth, closed, t_state, period_s=1.0, strikes=None, **kw):
    """The anchored estimate's error against the true phase; ``strikes`` (an array), if given,
    is set True at the samples a heel strike was confirmed."""
    anchor = phase.HeelAnchor(HEEL_PHASE, period_s, **kw)
    out = np.empty(t.size)
    for i in range(t.size):
        struck = anchor.update(t[i], closed[i])
        if strikes is not None:
            strikes[i] = struck
        out[i] = phase.timing_error(anchor.phase(t[i], t_state[i]), truth[i])
    return out, anchor


def test_heel_anchor_follows_the_walker_where_the_state_reads_the_robot():
    # Eq. (2) off by a wandering 0-0.2 cycle (the body moved by the robot) and a walker whose
    # cadence wanders by 5 %: the heel strikes and the last stride's period follow the walker.
    t, truth, closed, t_state = _heel_walk(
        60.0, bias=lambda t: 0.1 + 0.1 * np.sin(0.3 * t),
        cadence_hz=lambda t: 1.05 * (1.0 + 0.05 * np.sin(0.2 * t)))
    err, anchor = _anchored_errors(t, truth, closed, t_state)
    raw = np.array([phase.timing_error(a, b) for a, b in zip(t_state, truth)])
    tail = t > 5.0
    print(f'heel anchor: error SD {err[tail].std():.4f} (eq. 2 alone {raw[tail].std():.4f}), '
          f'|mean| {abs(err[tail].mean()):.4f}, strikes {anchor.strikes}')
    assert raw[tail].std() > 0.05 and abs(raw[tail].mean()) > 0.05
    assert err[tail].std() < 0.01 and abs(err[tail].mean()) < 0.01
    assert anchor.strikes == pytest.approx(60.0 * 1.05, abs=2)   # one per stride


def test_heel_anchor_lead_and_trail_keep_eq_2_near_the_heel_and_clip_it_beyond():
    """lead L, trail T: a stride whose strike (and the one before) finds eq. (2) within L ahead
    of and T behind the heel-anchored phase is eq. (2)'s own; one that finds it further (the
    body read as the robot's) is kept within that window about the heel; T 0 (the default):
    such a stride is never behind the heel."""
    def errors(bias, strikes=False, **kw):
        t, truth, closed, t_state = _heel_walk(30.0, bias=bias)
        struck = np.zeros(t.size, bool)
        err, _ = _anchored_errors(t, truth, closed, t_state, strikes=struck, **kw)
        return (err[t > 3.0], struck[t > 3.0]) if strikes else err[t > 3.0]

    def const(b):
        return lambda t: np.full_like(t, b)

    lean = errors(const(0.04), lead=0.1)                        # ahead, within: eq. (2)
    assert lean.mean() == pytest.approx(0.04, abs=0.005) and lean.std() < 0.005
    behind = errors(const(-0.04), lead=0.1)                     # behind, trail 0: the heel
    assert np.abs(behind).max() < 0.01
    kept = errors(const(-0.04), lead=0.1, trail=0.1)            # behind, within the trail
    assert kept.mean() == pytest.approx(-0.04, abs=0.005)
    assert np.abs(errors(const(0.04))).max() < 0.01            # lead = trail = 0: heel alone
    for bias in (0.3, -0.3):      # eq. (2) a third of a cycle off, either way (wrapped)
        lost = errors(const(bias), lead=0.1, trail=0.05)
        assert lost.mean() == pytest.approx(0.1 if bias > 0 else -0.05, abs=0.005)
        assert lost.std() < 0.005
    # Wandering across the edges (by up to 0.1 cycle/s): at each strike never further ahead
    # than the lead, behind than the trail; a stride begun inside is eq. (2)'s, at most the
    # wander over a stride (0.95 s) beyond the edge by its end.
    wander, struck = errors(lambda t: 0.2 * np.sin(0.5 * t), strikes=True, lead=0.1, trail=0.1)
    assert struck.sum() > 20 and np.abs(wander[struck]).max() < 0.1 + 0.01
    assert np.abs(wander).max() < 0.1 + 0.1 / 1.05 + 0.01 and wander.std() > 0.03
    ahead, struck = errors(lambda t: 0.2 * np.sin(0.5 * t), strikes=True, lead=0.1)
    assert ahead[struck].min() > -0.01 and ahead[struck].max() < 0.1 + 0.01
    assert ahead.std() > 0.03
    for name in ('lead', 'trail'):
        for value in (-0.1, 0.5, float('nan')):
            with pytest.raises(ValueError, match=f'anchor {name} must be in'):
                phase.HeelAnchor(HEEL_PHASE, 1.0, **{name: value})


def test_heel_anchor_trusts_eq_2_again_only_after_two_strikes_within_the_window():
    """Eq. (2) behind the heel (a lost lock) at every strike but one, where its lean crosses
    the window on its way and drifts 0.1 behind by the stride's end: that stride is still kept
    at the heel. Two strikes in a row within the window trust eq. (2) again, for the stride
    after the second."""
    cadence = 1.05

    def bias(t):
        u = cadence * t - HEEL_PHASE            # strides since the first strike
        stride, within = np.floor(u), u % 1.0
        drift = 0.01 - 0.11 * np.clip((within - 0.2) / 0.8, 0.0, 1.0)
        b = np.full_like(t, -0.05)              # behind at the strike: kept at the heel
        b[stride == 5] = drift[stride == 5]     # one crossing amid strides behind
        b[(stride == 10) | (stride == 11)] = 0.02
        b[stride == 12] = drift[stride == 12]   # the crossing after two strikes within
        return b

    t, truth, closed, t_state = _heel_walk(20.0, bias=bias)
    err, _ = _anchored_errors(t, truth, closed, t_state, period_s=1 / cadence, lead=0.1)
    stride = np.floor(cadence * t - HEEL_PHASE)
    # Judged about 0.1 of a stride after each strike (the debounce): the stride's tail.
    tail = (cadence * t - HEEL_PHASE) % 1.0 > 0.15
    crossing = (stride == 5) & tail
    assert err[crossing].min() > -0.005 and err[crossing].max() < 0.02
    trusted = (stride == 11) & tail
    assert np.abs(err[trusted] - 0.02).max() < 1e-9
    after_two = (stride == 12) & tail
    assert err[after_two].min() < -0.09                       # eq. (2)'s own, drift and all
    behind = ((stride == 3) | (stride == 8)) & tail
    assert np.abs(err[behind]).max() < 0.005


def test_heel_anchor_leaves_a_walker_eq_2_sees_to_eq_2_despite_the_heels_spread():
    """A walker eq. (2) sees (its estimate 0.02 ahead of them, their own motion pulled toward a
    leading replay) whose stride period varies by 3 % from stride to stride: the heel-anchored
    phase is right at each strike and off by dead reckoning after it, often further ahead than
    eq. (2). With a lead of 0.1 and no trail the estimate is eq. (2)'s throughout: the anchor's
    own error shifts nothing (a clip against it at every sample would move it ahead)."""
    rng = np.random.default_rng(5)
    per_stride = 1.05 * (1.0 + 0.03 * rng.standard_normal(80))
    t, truth, closed, t_state = _heel_walk(
        60.0, bias=lambda t: np.full_like(t, 0.02),
        cadence_hz=lambda t: per_stride[(t * 1.05).astype(int)])
    heel, _ = _anchored_errors(t, truth, closed, t_state, period_s=1 / 1.05)
    err, anchor = _anchored_errors(t, truth, closed, t_state, period_s=1 / 1.05, lead=0.1)
    tail = t > 3.0
    ahead = (heel[tail] > 0.02).mean()
    print(f'the heel alone ahead of eq. (2) {ahead:.0%} of the time (error SD '
          f'{heel[tail].std():.4f}); anchored with a lead: error {err[tail].mean():.4f} '
          f'SD {err[tail].std():.5f}, strikes {anchor.strikes}')
    assert ahead > 0.05 and heel[tail].std() > 0.005
    assert np.abs(err[tail] - 0.02).max() < 1e-9 and anchor.strikes > 50


def test_heel_anchor_ignores_chatter_and_starts_as_eq_2():
    t, truth, closed, t_state = _heel_walk(40.0, bias=lambda t: np.full_like(t, 0.15),
                                           chatter_hz=1.0)
    err, anchor = _anchored_errors(t, truth, closed, t_state, period_s=1 / 1.05)
    # Before the first confirmed strike the estimate is eq. (2)'s own.
    first = np.argmax(np.abs(err - err[0]) > 1e-9)
    assert first > 0 and np.allclose(err[:first], phase.timing_error(0.15, 0.0))
    # 40 toggles of 10-60 ms in swing and stance: the estimate stays on the walker, to the
    # sample an edge is seen in (1.05 cycles/s x 2 ms, in the strike and in the period).
    tail = t > 3.0
    assert np.abs(err[tail]).max() < 0.01
    assert anchor.period_s == pytest.approx(1 / 1.05, abs=0.003)
    _, clean = _anchored_errors(t, truth, ((truth - HEEL_PHASE) % 1.0) < 0.6, t_state)
    # A toggle within the debounce before or after a strike costs that strike (about 1 in 5).
    assert 0.75 * clean.strikes <= anchor.strikes <= clean.strikes


def test_heel_anchor_learns_the_stride_period_and_skips_a_missed_strike():
    t, truth, closed, t_state = _heel_walk(20.0, bias=lambda t: np.zeros_like(t),
                                           cadence_hz=lambda t: np.full_like(t, 1.25))
    strikes = np.flatnonzero(closed[1:] & ~closed[:-1]) + 1
    missed = strikes[8]
    closed[missed:missed + int(0.4 / DT)] = False          # the eighth strike not seen
    anchor = phase.HeelAnchor(HEEL_PHASE, 1.0, gain=0.5)
    periods = []
    for i in range(t.size):
        if anchor.update(t[i], closed[i]):
            periods.append(anchor.period_s)
    # Half of each new period per strike: 1.0 -> 0.9 -> 0.85 -> ... -> 0.8 (1 / 1.25 Hz).
    assert periods[0] == 1.0 and periods[1] == pytest.approx(0.9, abs=0.002)
    assert periods[2] == pytest.approx(0.85, abs=0.002)
    assert periods[-1] == pytest.approx(0.8, abs=0.002)
    assert anchor.strikes == strikes.size - 2   # the first (no opening seen before it), the miss
    assert min(periods[7:]) > 0.79                      # the 1.6 s across the miss not taken
    anchor.reset()
    assert anchor.strikes == 0 and anchor.period_s == 1.0
    assert anchor.phase(5.0, 0.42) == 0.42
    for kw, match in [(dict(gain=0.0), 'gain'), (dict(gain=1.5), 'gain'),
                      (dict(debounce_s=-0.1), 'debounce'), (dict(debounce_s=1.5), 'debounce'),
                      (dict(gain=float('nan')), 'gain'),
                      (dict(period_ratio=1.0), 'period')]:
        with pytest.raises(ValueError, match=match):
            phase.HeelAnchor(HEEL_PHASE, 1.0, **kw)
    with pytest.raises(ValueError, match='heel-strike phase'):
        phase.HeelAnchor(float('nan'), 1.0)
    with pytest.raises(ValueError, match='period'):
        phase.HeelAnchor(HEEL_PHASE, 0.0)


def test_anchored_replay_holds_a_walker_whose_body_the_robot_moves(taught):
    """The robot moves the body entirely (its state is the reference at T_rep), the walker keeps
    their own 1.0 Hz against the taught 0.9: eq. (2) reads the robot, its error stays near 0
    and the replay runs off at f0; anchored at the heel strikes it follows the walker; with an
    anchor lead and trail, eq. (2)'s reading of the robot is kept to the trail's edge, and the
    replay stays that close to the walker; with no trail (the default) it is not let behind
    the heel at all."""
    mean, _ = taught
    ref_pos, ref_vel = np.empty(9), np.empty(9)
    lags = {}
    for label, name, lean in (('state', 'state', (0.0, 0.0)), ('anchored', 'anchored', (0.0, 0.0)),
                              ('window', 'anchored', (0.1, 0.1)),
                              ('lead', 'anchored', (0.1, 0.0))):
        eng = phase.ReplayEngine(mean, phase.ReplaySettings(anchor_lead=lean[0],
                                                            anchor_trail=lean[1]))
        body_pos, body_vel = mean.state[0, :9].copy(), mean.state[0, 9:].copy()
        t_w, out = 0.0, []
        for k in range(int(40.0 / DT)):
            t = k * DT
            eng.footswitch_sample(t, ((t_w - mean.heel_strike_phase) % 1.0) < 0.6)
            eng.step(t, body_pos, body_vel, replaying=True, sync=True, estimator=name)
            eng.reference(ref_pos, ref_vel)
            body_pos[:], body_vel[:] = ref_pos, ref_vel      # the robot moves the body
            out.append(phase.timing_error(eng.t_rep, t_w % 1.0))
            t_w += 1.0 * DT
        lags[label] = np.asarray(out[int(10.0 / DT):])
    print(f'robot-moved walker, replay lag: state |max| {np.abs(lags["state"]).max():.3f}, '
          f'anchored SD {lags["anchored"].std():.4f} max {np.abs(lags["anchored"]).max():.3f}, '
          f'lead and trail 0.1 mean {lags["window"].mean():.3f} SD {lags["window"].std():.4f}, '
          f'lead 0.1 alone mean {lags["lead"].mean():.3f} SD {lags["lead"].std():.4f}')
    # Eq. (2) sees no error inside the trail: the replay falls behind to its edge and is held
    # there, the trail plus the P-law's lag behind.
    p_lag = (1.0 - mean.nominal_speed) / 2.5
    assert lags['window'].std() < 0.02
    assert lags['window'].mean() == pytest.approx(-0.1 - p_lag, abs=0.005)
    assert np.abs(lags['state']).max() > 0.4                 # drifts through the cycle
    assert lags['anchored'].std() < 0.02 and np.abs(lags['anchored']).max() < 0.08
    # Locked with eqs. (3)-(6)'s constant lag, (f_walker - f0) / K behind.
    assert lags['anchored'].mean() == pytest.approx(-p_lag, abs=0.005)
    # No trail: eq. (2)'s robot-read lag is never taken, the replay as the heel alone holds it.
    assert lags['lead'].std() < 0.02
    assert lags['lead'].mean() == pytest.approx(-p_lag, abs=0.005)


# ------------------------------------------------------------------ output
def test_reference_output_scales_about_the_midrange_and_offsets(taught):
    mean, _ = taught
    out = phase.ReferenceOutput(mean)
    scale = np.ones(9)
    scale[1] = 1.5
    offset = np.zeros(9)
    offset[6] = -0.01
    out.set_shaping(scale, offset)
    pos = np.empty(9)
    vel = np.empty(9)
    ys, knees, vys = [], [], []
    for T in np.arange(0, 1, 0.001):
        out.evaluate(T, 2.0 / mean.period_s, pos, vel)
        ys.append(pos[1])
        knees.append(pos[6])
        vys.append(vel[1])
    ys, knees, vys = map(np.asarray, (ys, knees, vys))
    mid = mean.midrange[1]
    assert 0.5 * (ys.max() - ys.min()) == pytest.approx(1.5 * mean.amplitude[1], rel=0.01)
    assert 0.5 * (ys.max() + ys.min()) == pytest.approx(mid, abs=1e-4)
    assert knees.mean() == pytest.approx(mean.position[:, 6].mean() - 0.01, abs=1e-4)
    # At twice the nominal speed the velocity doubles (and scales with the amplitude).
    assert np.abs(vys).max() == pytest.approx(2 * 1.5 * np.abs(mean.velocity[:, 1]).max(), rel=0.02)
    # Interpolation: halfway between two samples.
    out.set_shaping(np.ones(9), np.zeros(9))
    out.evaluate(10.5 / mean.samples, mean.nominal_speed, pos, vel)
    np.testing.assert_allclose(pos, 0.5 * (mean.position[10] + mean.position[11]))


def test_shaping_is_validated_against_limits_and_the_device(taught):
    mean, _ = taught
    geom = load_geometry()
    lim = np.array([0.05, 0.05, 0.05, 0.2, 0.2, 0.2, 0.05, 0.2, 0.05])
    ok = dict(max_scale=2.0, max_offset=lim, pogo=False, geometry=geom)
    assert phase.shaping_problem(mean, np.ones(9), np.zeros(9), **ok) is None
    s = np.ones(9)
    s[1] = -1
    assert 'amplitude_scale[y]' in phase.shaping_problem(mean, s, np.zeros(9), **ok)
    s[1] = math.nan
    assert 'amplitude_scale[y]' in phase.shaping_problem(mean, s, np.zeros(9), **ok)
    o = np.zeros(9)
    o[6] = -0.2
    assert 'offset[left_knee]' in phase.shaping_problem(mean, np.ones(9), o, **ok)
    # Rotation amplitude 0.08 rad x 2 plus 0.2 rad offset is within limits; obliquity at
    # 0.05 rad x 2 + 0.2 = 0.3 rad passes the +-15 deg (0.26 rad) hard stop.
    o = np.zeros(9)
    o[4] = 0.2
    s = np.ones(9)
    s[4] = 2.0
    assert 'hard stop' in phase.shaping_problem(mean, s, o, **ok)


def test_replay_engine_runs_every_estimator(taught):
    mean, _ = taught
    eng = phase.ReplayEngine(mean)
    t, pos, vel, truth, right = synthetic_walk(12.0, cadence_hz=0.95, seed=13)
    ref_pos, ref_vel = np.empty(9), np.empty(9)
    errs = {name: [] for name in phase.ESTIMATORS}
    assert set(errs) == {'state', 'footswitch', 'anchored'}
    for name in errs:
        eng.realign()
        for i in range(t.size):
            eng.footswitch_sample(t[i], right[i])
            eng.step(t[i], pos[i], vel[i], replaying=True, sync=True, estimator=name)
            eng.reference(ref_pos, ref_vel)
            if t[i] > 6.0:
                errs[name].append(phase.timing_error(truth[i], eng.t_rep))
    for name, e in errs.items():
        e = np.asarray(e)
        assert np.std(e) < 0.05, name
        assert abs(np.mean(e)) < 0.1, name
    # Not replaying: nothing is integrated, and the next replay starts in phase.
    eng.step(t[0], pos[0], vel[0], replaying=False, sync=True)
    assert eng.speed == 0.0 and eng.t_rep == 0.0
