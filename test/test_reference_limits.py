"""The replay node's shaping against what the safety node vents at (pam_pogo_core.replay):
a scaled reference too fast at the taught speed is refused by SetMode, one that would reach the
over-speed limits at the timer's top speed gets a lower top speed, and the hard-stop check
uses the safety node's limits where they are tighter than the device's stops; a running
replay's new shaping is blended in (shaping_ramp_s). ROS-free."""
from __future__ import annotations

import math

import numpy as np
import pytest

from pam_pogo_common.launcher import load_graph
from pam_pogo_core import phase, replay
from pam_pogo_core.errors import ConfigError
from pam_pogo_core.geometry import POGO_AXES, TASK_AXIS_NAMES, load_geometry
from pam_pogo_core.replay import ModeRequest, ReplayManager, ShapingLimits, manager_from_params
from pam_pogo_core.safety import SafetyConfig, config_from_file
from test_phase import pattern, synthetic_walk

Y = TASK_AXIS_NAMES.index('y')
KNEE = TASK_AXIS_NAMES.index('left_knee')
OBL = TASK_AXIS_NAMES.index('obliquity')
DT = 0.002


def _mean(period_s: float = 1.0) -> phase.MeanTrajectory:
    T = np.arange(500) / 500
    return phase.MeanTrajectory.from_positions(pattern(T), period_s, has_pogo=True,
                                                heel_strike_phase=0.3)


def _manager(ramp_s: float = 0.0, teach_samples: int = 1000, **limits) -> ReplayManager:
    """A manager replaying _mean(); ``ramp_s``: shaping_ramp_s (0 here: a new shaping at once,
    as the ceiling tests read it)."""
    m = ReplayManager(load_geometry(), phase.ReplaySettings(shaping_ramp_s=ramp_s),
                      phase.TeachConfig(), teach_max_samples=teach_samples,
                      limits=ShapingLimits(**limits))
    m.install(_mean())
    m.on_safety(True)
    return m


def _scale(axis: int, value: float) -> list[float]:
    s = [1.0] * 9
    s[axis] = value
    return s


def test_speed_ceiling_is_the_limit_over_the_scaled_peak():
    mean = _mean()
    peak = mean.peak_velocity
    lim = np.asarray(SafetyConfig.pelvis_velocity_limit + SafetyConfig.pogo_velocity_limit)
    # Unscaled, the pattern is far inside the limits: the settings' ceiling stays.
    assert phase.speed_ceiling(mean, np.ones(9), pogo=True, velocity_limit=lim,
                               max_speed_ratio=2.0) == (2.0, -1)
    s = np.ones(9)
    s[Y] = 2.0
    ratio, axis = phase.speed_ceiling(mean, s, pogo=False, velocity_limit=lim,
                                      max_speed_ratio=2.0)
    assert axis == Y and ratio == pytest.approx(lim[Y] / (2.0 * peak[Y]))
    # The legs count only when POGO replays them.
    s = np.ones(9)
    s[KNEE] = 2.0
    assert phase.speed_ceiling(mean, s, pogo=False, velocity_limit=lim,
                               max_speed_ratio=2.0) == (2.0, -1)
    ratio, axis = phase.speed_ceiling(mean, s, pogo=True, velocity_limit=lim,
                                      max_speed_ratio=2.0)
    assert axis == KNEE and ratio == pytest.approx(lim[KNEE] / (2.0 * peak[KNEE]))
    # A still axis (scale 0) sets nothing.
    assert phase.speed_ceiling(mean, np.zeros(9), pogo=True, velocity_limit=lim,
                               max_speed_ratio=2.0) == (2.0, -1)


def test_a_reference_too_fast_at_the_taught_speed_is_refused_and_nothing_changes():
    m = _manager(reference_velocity_fraction=0.5)
    assert m.set_mode(ModeRequest(mode='replay'))[0]
    before = (m.mode, m.scale.copy(), m.speed_ceiling)
    ok, why = m.set_mode(ModeRequest(mode='replay', amplitude_scale=_scale(Y, 2.0)))
    peak = m.mean.peak_velocity[Y]
    assert not ok
    assert 'y' in why and 'pelvis_velocity_limit' in why and '0.5 x' in why
    # The largest scale that fits is named: 0.5 x 0.6 m/s over the taught peak.
    assert f'{0.3 / peak:.3g}' in why
    assert (m.mode, m.speed_ceiling) == (before[0], before[2])
    np.testing.assert_array_equal(m.scale, before[1])
    # Just under that scale is accepted (the timer's room to catch up is what is left).
    ok, msg = m.set_mode(ModeRequest(mode='replay',
                                     amplitude_scale=_scale(Y, 0.95 * 0.3 / peak)))
    assert ok and 'capped at 1.05 x' in msg and '(y over-speed limit)' in msg
    # The legs: refused only when POGO replays them.
    m = _manager(reference_velocity_fraction=0.5)
    assert m.set_mode(ModeRequest(mode='replay', amplitude_scale=_scale(KNEE, 2.0)))[0]
    ok, why = m.set_mode(ModeRequest(mode='replay', pogo=True,
                                     amplitude_scale=_scale(KNEE, 2.0)))
    assert not ok and 'left_knee' in why and 'pogo_velocity_limit' in why


def test_the_timer_is_capped_so_the_reference_stays_under_the_over_speed_limit():
    m = _manager()
    lim = np.asarray(m.limits.velocity_limit)
    ok, msg = m.set_mode(ModeRequest(mode='replay', amplitude_scale=_scale(Y, 2.0)))
    cap = lim[Y] / (2.0 * m.mean.peak_velocity[Y])
    assert ok and m.speed_ceiling == pytest.approx(cap) and m.speed_ceiling_axis == Y
    assert f'capped at {cap:.2f} x' in msg
    # A walker half a cycle away drives eqs. (3)-(6) to saturation: the timer stops at the cap,
    # and the reference's lateral velocity never reaches the safety node's limit.
    _, pos, vel, _, _ = synthetic_walk(6.0, cadence_hz=1.6, cv=0.0, seed=2, phase0=0.5)
    speeds, vy = [], []
    for k in range(pos.shape[0]):
        m.step(k, k * DT, pos[k], vel[k], True)
        speeds.append(m.out.speed)
        vy.append(m.out.velocity[Y])
    speeds = np.asarray(speeds) / m.mean.nominal_speed
    assert speeds.max() == pytest.approx(cap, rel=1e-9)
    assert np.mean(speeds > cap - 1e-9) > 0.1         # it did saturate there
    assert np.abs(vy).max() < lim[Y]
    # Run-time settings (a new engine) keep the cap; a lower max_speed_ratio wins over it.
    m.replace_settings(phase.ReplaySettings(gain=3.0, shaping_ramp_s=0.0))
    assert m.engine.timer.u_max == pytest.approx(cap * m.mean.nominal_speed)
    m.replace_settings(phase.ReplaySettings(max_speed_ratio=1.2, shaping_ramp_s=0.0))
    assert m.speed_ceiling == 1.2 and m.speed_ceiling_axis == -1
    # Back to scale 1: the settings' own ceiling again.
    m.replace_settings(phase.ReplaySettings(shaping_ramp_s=0.0))
    ok, msg = m.set_mode(ModeRequest(mode='replay'))
    assert ok and 'capped' not in msg and m.speed_ceiling == 2.0
    assert m.engine.timer.u_max == pytest.approx(2.0 * m.mean.nominal_speed)


def test_the_safety_nodes_tighter_stop_refuses_what_the_device_would_allow():
    geom = load_geometry()
    tight = 0.8 * geom.obliquity_limit_rad
    # Obliquity amplitude 0.05 rad: an offset that keeps the peak between the two limits.
    offset = [0.0] * 9
    offset[OBL] = 0.5 * (tight + geom.obliquity_limit_rad) - 0.05
    m = _manager()
    assert m.set_mode(ModeRequest(mode='replay', offset=offset))[0]
    m = _manager(obliquity_limit_rad=tight)
    ok, why = m.set_mode(ModeRequest(mode='replay', offset=offset))
    assert not ok and "safety node's limit" in why and 'obliquity' in why
    assert f'{math.degrees(tight):.1f} deg' in why


def test_the_limits_come_from_the_safety_nodes_file(tmp_path):
    shipped = config_from_file('safety.yaml')
    values = load_graph('graph.yaml', domain_id=0).nodes['replay'].parameter_values()
    assert values['safety_file'] == 'safety.yaml' and values['reference_velocity_fraction'] == 1.0
    m = manager_from_params(load_geometry(), values)
    assert m.limits.velocity_limit == shipped.pelvis_velocity_limit + shipped.pogo_velocity_limit
    assert m.limits.obliquity_limit_rad == shipped.obliquity_limit_rad
    # A file as ROS reads it: '/**' then the node's own section, defaults for the rest.
    f = tmp_path / 'mine.yaml'
    f.write_text('/**:\n  ros__parameters:\n    pogo_velocity_limit: [4.0, 0.4, 4.0, 0.4]\n'
                 'safety:\n  ros__parameters:\n'
                 '    pelvis_velocity_limit: [0.5, 0.3, 0.5, 2.0, 1.5]\n')
    m = manager_from_params(load_geometry(), dict(values, safety_file=str(f)))
    assert m.limits.velocity_limit == (0.5, 0.3, 0.5, 2.0, 1.5, 4.0, 0.4, 4.0, 0.4)
    assert m.limits.rotation_limit_rad == SafetyConfig.rotation_limit_rad
    # Unusable files: refused with the file and the reason.
    f.write_text('replay:\n  ros__parameters:\n    feedback_gain: 1.0\n')
    with pytest.raises(ConfigError, match='no safety.ros__parameters'):
        config_from_file(str(f))
    f.write_text('safety:\n  ros__parameters:\n'
                 '    pelvis_velocity_limit: [0.5, 0.0, 0.5, 2.0, 1.5]\n')
    with pytest.raises(ConfigError, match=r'mine.yaml.*pelvis_velocity_limit\[1\]'):
        config_from_file(str(f))


def test_limits_changed_at_run_time_reshape_the_running_replay():
    """The safety node's limits set at run time (safety_with, then set_limits): the running
    replay's top speed follows at once; one that no longer fits even at the taught speed is
    named (it goes on: the safety node decides), and later requests are checked against them."""
    m = _manager()
    assert m.set_mode(ModeRequest(mode='replay', amplitude_scale=_scale(Y, 1.5)))[0]
    peak = m.mean.peak_velocity[Y]
    safety = SafetyConfig()
    # y at 1.2 x the scaled peak: the timer may run at most 1.2 x the taught speed.
    lim = list(safety.pelvis_velocity_limit)
    lim[Y] = 1.2 * 1.5 * peak
    lowered = replay.safety_with(safety, {'pelvis_velocity_limit': lim, 'unrelated': 3})
    assert lowered.pelvis_velocity_limit == tuple(lim)
    assert lowered.pogo_velocity_limit == safety.pogo_velocity_limit
    assert m.set_limits(m.limits.with_safety(lowered)) == ''
    assert m.speed_ceiling == pytest.approx(1.2) and m.speed_ceiling_axis == Y
    assert m.engine.timer.u_max == pytest.approx(1.2 * m.mean.nominal_speed)
    # Below the scaled peak: the replay no longer fits (named), the timer keeps its own top.
    lim[Y] = 0.9 * 1.5 * peak
    why = m.set_limits(m.limits.with_safety(replay.safety_with(safety,
                                                               {'pelvis_velocity_limit': lim})))
    assert 'pelvis_velocity_limit' in why and 'amplitude_scale[y]' in why
    assert m.mode == 'replay' and m.speed_ceiling == 2.0
    ok, why = m.set_mode(ModeRequest(mode='replay', amplitude_scale=_scale(Y, 1.5)))
    assert not ok and f'{lim[Y]:g} m/s' in why
    assert m.set_mode(ModeRequest(mode='replay'))[0]         # scale 1 fits under 1.35 x peak
    # Back up: the ceiling is the settings' again. Outside a replay nothing is to fit.
    assert m.set_limits(m.limits.with_safety(safety)) == '' and m.speed_ceiling == 2.0
    m.set_mode(ModeRequest(mode='backdrive'))
    assert m.set_limits(m.limits.with_safety(SafetyConfig(pelvis_velocity_limit=(0.01,) * 5))) \
        == ''
    assert not m.set_mode(ModeRequest(mode='replay'))[0]


@pytest.mark.parametrize('values, match', [
    ({'pelvis_velocity_limit': [0.6, 0.6]}, 'pelvis_velocity_limit needs 5'),
    ({'pogo_velocity_limit': [8.0, -0.8, 8.0, 0.8]}, r'pogo_velocity_limit\[1\]'),
    ({'rotation_limit_rad': 'wide'}, 'rotation_limit_rad'),
    ({'obliquity_limit_rad': 0.0}, 'obliquity_limit_rad'),
    ({'obliquity_limit_rad': True}, 'obliquity_limit_rad must be a number'),
    ({'pelvis_velocity_limit': [0.6, 0.6, float('nan'), 0.6, 0.6]},
     'pelvis_velocity_limit must be finite'),
])
def test_malformed_safety_limits_are_refused_by_name(values, match):
    with pytest.raises(ConfigError, match=match):
        replay.safety_with(SafetyConfig(), values)


def _replay(m: ReplayManager, seconds: float, k0: int = 0) -> dict[str, np.ndarray]:
    """Step ``m`` on a walker at the taught cadence: per step the reference, its velocity,
    T_rep and the replay speed."""
    _, pos, vel, _, _ = synthetic_walk(seconds, cadence_hz=1.0, cv=0.0, seed=4)
    out: dict[str, list] = {'x': [], 'v': [], 't': [], 'u': []}
    for i in range(pos.shape[0]):
        m.step(k0 + i, (k0 + i) * DT, pos[i], vel[i], True)
        out['x'].append(m.out.position.copy())
        out['v'].append(m.out.velocity.copy())
        out['t'].append(m.out.replay_time)
        out['u'].append(m.out.speed)
    return {k: np.asarray(v) for k, v in out.items()}


def test_a_running_replays_new_shaping_is_blended_in():
    """Scale and offset changed mid-replay (the trainers' request of Table IV (F)): the
    reference goes from the old shaping to the new one over shaping_ramp_s with a smoothstep,
    x = x_old + b (x_new - x_old), its velocity with the ramp's rate, so it never steps;
    without the ramp it steps by the whole change."""
    Z = TASK_AXIS_NAMES.index('z')
    scale, offset = _scale(Z, 1.5), [0.0] * 9
    offset[Y] = 0.03
    n0 = round(1.0 / DT)
    jumps = {}
    for ramp_s in (0.0, 0.5):
        m = _manager(ramp_s=ramp_s)
        assert m.set_mode(ModeRequest(mode='replay'))[0]
        before = _replay(m, 1.0)
        ok, msg = m.set_mode(ModeRequest(mode='replay', amplitude_scale=scale, offset=offset))
        assert ok and (('new shaping blended in over 0.5 s' in msg) == (ramp_s > 0)), msg
        after = _replay(m, 1.5, k0=n0)
        y = np.concatenate([before['x'][:, Y], after['x'][:, Y]])
        jumps[ramp_s] = np.abs(np.diff(y)).max()
        # Each reference against the two shapings at its own T_rep and speed.
        old, new = phase.ReferenceOutput(m.mean), m.engine.output
        old.set_shaping(np.ones(9), np.zeros(9))
        n = round(ramp_s / DT)
        xo, vo, xn, vn = (np.zeros(9) for _ in range(4))
        for i, (t, u) in enumerate(zip(after['t'], after['u'])):
            old.evaluate(t, u, xo, vo)
            new.evaluate(t, u, xn, vn)
            x = min(1.0, (i + 1) / n) if n else 1.0
            b, db = x * x * (3 - 2 * x), (6 * x * (1 - x) / ramp_s if x < 1 else 0.0)
            pam = slice(0, POGO_AXES.start)     # POGO is not replayed: the measured pose
            np.testing.assert_allclose(after['x'][i][pam], (xo + b * (xn - xo))[pam],
                                       atol=1e-12)
            np.testing.assert_allclose(after['v'][i][pam],
                                       (vo + b * (vn - vo) + db * (xn - xo))[pam], atol=1e-12)
        assert m.engine.output.scale[Z] == 1.5 and not m._ramp_active
    # Without the ramp the lateral reference steps by the 30 mm offset; with it the largest
    # step is the pattern's own motion plus a few tenths of a millimetre.
    assert jumps[0.0] > 0.029
    assert jumps[0.5] < 0.05 * jumps[0.0]


def test_the_ceiling_holds_the_larger_scale_while_blending():
    """During a ramp from a large scale to a small one the reference still moves at the old
    amplitude: the timer's top speed is that of the larger scale of each axis until the ramp
    ends, then the new shaping's own."""
    m = _manager(ramp_s=0.2)
    assert m.set_mode(ModeRequest(mode='replay', amplitude_scale=_scale(Y, 2.0)))[0]
    capped = m.speed_ceiling
    assert m.speed_ceiling_axis == Y and capped < 2.0
    _replay(m, 0.2)
    ok, msg = m.set_mode(ModeRequest(mode='replay'))
    assert ok and m.speed_ceiling == pytest.approx(capped) and 'capped' in msg
    _replay(m, 0.3, k0=100)
    assert m.speed_ceiling == 2.0 and m.speed_ceiling_axis == -1
    # Another request mid-ramp starts from the blend in force; a plant restart (steps from
    # 0 again: the controller re-engages) or a new mode ends the ramp.
    assert m.set_mode(ModeRequest(mode='replay', offset=[0.0, 0.01] + [0.0] * 7))[0]
    assert m._ramp_active
    _replay(m, 0.05)
    assert not m._ramp_active
    full = np.zeros(9), np.zeros(9)
    m.engine.output.evaluate(m.out.replay_time, m.out.speed, *full)
    np.testing.assert_allclose(m.out.position[:POGO_AXES.start], full[0][:POGO_AXES.start],
                               atol=1e-12)
    assert m.set_mode(ModeRequest(mode='replay', offset=[0.0, 0.02] + [0.0] * 7))[0]
    assert m._ramp_active
    # Sync off mid-blend, the shaping as requested: the blend goes on.
    assert m.set_mode(ModeRequest(mode='replay', sync=False, offset=[0.0, 0.02] + [0.0] * 7))[0]
    assert m._ramp_active
    assert m.set_mode(ModeRequest(mode='backdrive'))[0] and not m._ramp_active


def test_a_new_reference_installed_mid_replay_is_faded_in_without_a_step():
    """(E) -> (F): PAM replays while the legs are recorded, then replays the new PAM + POGO
    reference computed from that recording. Here the walker held its pelvis 20 mm to the side
    while recorded, so the new reference is 20 mm off the old one: without the fade the
    lateral reference steps by that; with it the reference starts on the old one's
    continuation (position and velocity) and ends on the new one, each step the formula
    x_new + p e + T q ev of the cubic Hermite fade, on PAM's axes only (POGO engages now: the
    controller fades it in)."""
    n_legs = round(8.0 / DT)
    shift = np.zeros(9)
    shift[Y] = 0.02
    jumps = {}
    for ramp_s in (0.0, 0.5):
        m = _manager(ramp_s=ramp_s, teach_samples=n_legs)
        assert m.set_mode(ModeRequest(mode='replay'))[0]
        _replay(m, 1.0)
        assert m.set_mode(ModeRequest(mode='replay', teach_pogo=True))[0]
        _, pos, vel, _, right = synthetic_walk(8.0, cadence_hz=1.0, cv=0.0, seed=5)
        k0 = round(1.0 / DT)
        for i in range(n_legs):
            m.add_footswitch(k0 + i, (k0 + i) * DT, bool(right[i]))
            m.step(k0 + i, (k0 + i) * DT, pos[i] + shift, vel[i], True)
        last_x, last_v = m.out.position.copy(), m.out.velocity.copy()
        old_mean = m.mean
        ok, msg = m.set_mode(ModeRequest(mode='replay', pogo=True))
        assert ok and m.mean is not old_mean and m.mean.has_pogo, msg
        assert ('new reference faded in over 0.5 s' in msg) == (ramp_s > 0), msg
        after = _replay(m, 1.0, k0=k0 + n_legs)
        pam = slice(0, POGO_AXES.start)
        first = after['x'][0]
        jumps[ramp_s] = abs(first[Y] - last_x[Y])
        if not ramp_s:
            continue
        # The first reference continues the last one sent, position and velocity.
        np.testing.assert_allclose(first[pam], (last_x + last_v * DT)[pam], atol=1e-12)
        np.testing.assert_allclose(after['v'][0][pam], last_v[pam], atol=1e-12)
        # Each reference against the new one at its own T_rep and speed plus the fade.
        new = m.engine.output
        xn, vn = np.zeros(9), np.zeros(9)
        new.evaluate(after['t'][0], after['u'][0], xn, vn)
        e, ev = (last_x + last_v * DT - xn)[pam], (last_v - vn)[pam]
        n = round(ramp_s / DT)
        for i, (t, u) in enumerate(zip(after['t'], after['u'])):
            new.evaluate(t, u, xn, vn)
            s = min(1.0, i / n)
            b, db = 3 * s * s - 2 * s ** 3, 6 * s * (1 - s)
            p, q, dq = 1 - b, s * (1 - s) ** 2, (1 - s) * (1 - 3 * s)
            np.testing.assert_allclose(after['x'][i][pam], xn[pam] + p * e + ramp_s * q * ev,
                                       atol=1e-12)
            np.testing.assert_allclose(after['v'][i][pam],
                                       vn[pam] - db / ramp_s * e + dq * ev, atol=1e-12)
        assert not m._fade_active
        # The legs are the new reference's from the first step (the controller fades them in).
        new.evaluate(after['t'][0], after['u'][0], xn, vn)
        np.testing.assert_allclose(first[POGO_AXES], xn[POGO_AXES], atol=1e-12)
    assert jumps[0.0] > 0.015                   # the walker's 20 mm, less what PAM held
    assert jumps[0.5] < 0.02 * jumps[0.0]
