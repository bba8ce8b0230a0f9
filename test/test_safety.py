"""Unit tests of the ROS-free safety monitors and vent latch (pam_pogo_core.safety)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from pam_pogo_core.config import load_yaml
from pam_pogo_core.errors import ConfigError
from pam_pogo_core.geometry import load_geometry
from pam_pogo_core.safety import (MANUAL_SWITCHES, NODE_ONLY_PARAMETERS, STREAMS, FlagMonitor,
                                  LimitMonitor, RangeMonitor, SafetyConfig, SafetyState,
                                  SafetySupervisor)

DT = 0.002
NODE_ONLY = NODE_ONLY_PARAMETERS


@pytest.fixture(scope='module')
def geom():
    return load_geometry()


@pytest.fixture(scope='module')
def cfg(geom):
    return SafetyConfig.from_mapping({}, geom)


class Loop:
    """A nominal 500 Hz loop feeding all four streams; tests change a signal and step."""

    def __init__(self, sup: SafetySupervisor) -> None:
        self.sup = sup
        self.k = 0
        self.length = np.full(10, 0.60)
        self.length[6:] = 0.40
        self.p_a = np.full(10, 2.0e5)
        self.p_b = np.full(10, 2.0e5)
        self.supply = 401325.0
        self.vented = True
        self.position = np.zeros(9)
        self.velocity = np.zeros(9)
        self.residual = 1e-4
        self.valid = True
        self.controlling = False
        self.force_error = np.zeros(10)
        self.phase = [0.2, 0.2, 0.0, 1.0]
        self.silent: set[str] = set()
        self.wall = 0.0
        self.missed_cycles = 0          # the plant's run of unanswered cycles (realtime)

    @property
    def t(self) -> float:
        return self.k * DT

    def step(self, n: int = 1) -> list[bool]:
        """Run n cycles; return, per cycle, whether that cycle vented."""
        out = []
        for _ in range(n):
            t, sup, v = self.t, self.sup, False
            self.wall += DT
            if 'cylinder_states' not in self.silent:
                v |= sup.on_cylinder_states(t, self.length, self.p_a, self.p_b, self.supply,
                                            self.vented, self.wall, self.missed_cycles)
            if 'kinematic_state' not in self.silent:
                v |= sup.on_kinematic_state(t, self.position, self.velocity, self.residual,
                                            self.valid, self.wall)
            if 'controller_status' not in self.silent:
                v |= sup.on_controller_status(t, self.controlling, self.force_error, self.wall)
            if 'gait_phase' not in self.silent:
                v |= sup.on_gait_phase(t, self.phase, self.wall)
            if v:
                self.vented = True      # the plant follows the vent command
            out.append(v)
            self.k += 1
        return out

    def arm(self) -> None:
        ok, msg = self.sup.try_reset(self.t, self.wall)
        assert ok, msg
        self.sup.plant_reset_done(True, '', self.t)
        self.vented = False
        self.controlling = True


@pytest.fixture
def loop(cfg):
    lp = Loop(SafetySupervisor(cfg))
    lp.step(5)
    return lp


# --------------------------------------------------------------------------- configuration

def test_shipped_yaml_is_valid_and_matches_the_hard_stops(geom):
    params = load_yaml('safety.yaml')['safety']['ros__parameters']
    cfg = SafetyConfig.from_mapping({k: v for k, v in params.items() if k not in NODE_ONLY}, geom)
    assert cfg.watched_streams == STREAMS
    assert all(t <= 0.02 for t in cfg.watchdog_timeout_s)
    assert cfg.rotation_limit_rad == pytest.approx(geom.rotation_limit_rad)
    assert cfg.obliquity_limit_rad == pytest.approx(geom.obliquity_limit_rad)
    np.testing.assert_allclose(cfg.cylinder_length_min_m, geom.min_length_m - 0.005)
    np.testing.assert_allclose(cfg.cylinder_length_max_m, geom.max_length_m + 0.005)


@pytest.mark.parametrize('params, match', [
    ({'rotation_limit_rad': 0.8}, 'exceeds the mechanical hard stop'),
    ({'obliquity_limit_rad': 0.3}, 'exceeds the mechanical hard stop'),
    ({'chamber_pressure_min_pa': 150000.0}, 'below atmosphere'),
    ({'chamber_pressure_max_pa': 390000.0}, 'must exceed the supply'),
    ({'supply_pressure_max_pa': 400000.0}, 'outside'),
    ({'watched_streams': ['kinematic_state'], 'watchdog_timeout_s': [0.02]},
     'must include cylinder_states'),
    ({'watched_streams': ['cylinder_states', 'imu'], 'watchdog_timeout_s': [0.02, 0.02]},
     'unknown stream'),
    ({'watchdog_timeout_s': [0.02, 0.02]}, 'one timeout per watched stream'),
    ({'watchdog_timeout_s': [0.02, 0.02, 0.5, 0.02]}, 'controller_status'),
    ({'watchdog_timeout_s': [0.02, 0.0, 0.02, 0.02]}, r'must be in \(0'),
    ({'overspeed_window_s': -0.1}, 'overspeed_window_s'),
    ({'force_error_max_n': [80.0] * 9}, 'needs 10 values'),
    ({'pelvis_velocity_limit': [1.0, 1.0, 1.0, 0.0, 1.0]}, r'pelvis_velocity_limit\[3\]'),
    ({'redundancy_residual_max_m': float('nan')}, 'finite'),
    ({'rotation_limit_rad': 'big'}, 'must be a number'),
    ({'rotation_limt_rad': 0.5}, 'unknown parameter'),
    ({'cylinder_length_margin_m': -0.01}, 'non-negative'),
    ({'missed_cycles_max': 0.0}, 'missed_cycles_max'),
    ({'missed_cycles_max': 2.5}, 'whole number'),
    ({'missed_cycles_max': 51.0}, r'\[1, 50\]'),
])
def test_bad_configuration_is_refused_with_the_reason(geom, params, match):
    with pytest.raises(ConfigError, match=match):
        SafetyConfig.from_mapping(params, geom)


def test_reaction_time_is_window_or_timeout_plus_one_cycle(cfg):
    assert cfg.reaction_time_s('watchdog_controller_status') == pytest.approx(0.020)
    assert cfg.reaction_time_s('force_tracking') == pytest.approx(cfg.force_error_window_s + DT)
    assert cfg.reaction_time_s('operator_vent') == pytest.approx(DT)


# --------------------------------------------------------------------------- debouncing

def test_single_noisy_sample_does_not_trip_but_a_sustained_one_trips_at_the_window():
    m = LimitMonitor('x', [1.0], ['a'], ['m'], window_s=0.01, description='')
    seq = [0.5, 5.0, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5]
    assert not any(m.update(i * DT, np.array([v])) for i, v in enumerate(seq))
    m.clear()
    trips = [m.update(i * DT, np.array([2.0])) for i in range(10)]
    assert trips.index(True) == 5                       # onset at 0, 5 intervals of 2 ms
    assert m.onset_s == 0.0
    assert sum(trips) == 1                              # one trip per episode


def test_chattering_trips_only_if_it_holds_more_than_half_the_time():
    half = LimitMonitor('x', [1.0], ['a'], ['m'], window_s=0.01, description='')
    assert not any(half.update(i * DT, np.array([2.0 if i % 2 else 0.0])) for i in range(500))
    most = LimitMonitor('x', [1.0], ['a'], ['m'], window_s=0.01, description='')
    assert any(most.update(i * DT, np.array([0.0 if i % 4 == 0 else 2.0])) for i in range(500))


def test_zero_window_trips_on_the_first_bad_sample_and_nan_counts_as_bad():
    m = LimitMonitor('x', [1.0, 1.0], ['a', 'b'], ['m', 'm'], window_s=0.0, description='')
    assert not m.update(0.0, np.array([0.2, 0.3]))
    assert m.update(DT, np.array([0.2, np.nan]))
    assert m.label == 'b'


def test_range_and_flag_monitors_report_the_violated_bound():
    r = RangeMonitor('p', 1.0, 5.0, ['a', 'b', 'c'], 'Pa', window_s=0.0, description='')
    assert r.update(0.0, np.array([2.0, 0.5, 3.0]))
    assert (r.label, r.value, r.threshold) == ('b', 0.5, 1.0)
    r.clear()
    assert r.update(0.0, np.array([2.0, 3.0, 7.0]))
    assert (r.label, r.threshold) == ('c', 5.0)
    f = FlagMonitor('f', window_s=0.004, description='')
    assert [f.update(i * DT, True) for i in range(4)] == [False, False, True, False]


# --------------------------------------------------------------------------- latch and arming

def test_starts_vented_and_arming_needs_every_stream(cfg):
    lp = Loop(SafetySupervisor(cfg))
    assert lp.sup.state is SafetyState.VENTED
    ok, msg = lp.sup.try_reset(0.0)
    assert not ok
    for s in STREAMS:
        assert f'no {s} received yet' in msg
    lp.silent = {'gait_phase'}
    lp.step(5)
    ok, msg = lp.sup.try_reset(lp.t, lp.wall)
    assert not ok and 'gait_phase' in msg and 'kinematic_state' not in msg
    lp.silent = set()
    lp.step(2)
    lp.arm()
    assert lp.sup.state is SafetyState.ARMED
    assert lp.sup.try_reset(lp.t) == (True, 'already armed')


def test_arming_refused_when_streams_are_fresh_in_sim_time_but_stalled_on_the_wall(loop):
    ok, msg = loop.sup.try_reset(loop.t, loop.wall + 5.0)
    assert not ok and 'wall time' in msg


def test_fault_latches_until_reset_and_reset_is_refused_while_it_holds(loop, cfg):
    loop.arm()
    loop.step(5)
    loop.position[3] = -0.75                            # rotation past -40 deg
    vents = loop.step(4)
    assert vents == [False, False, True, False]         # 4 ms window, vented in that cycle
    sup = loop.sup
    assert sup.state is SafetyState.VENTED
    f = sup.latched
    assert (f.name, f.value, f.threshold, f.unit) == ('rotation_limit', -0.75, 0.6981, 'rad')
    assert f.onset_s == pytest.approx(10 * DT) and f.detected_s == pytest.approx(12 * DT)
    ok, msg = sup.try_reset(loop.t, loop.wall)
    assert not ok and 'rotation_limit' in msg
    assert sup.fault_active
    loop.position[3] = 0.1
    loop.step(1)
    assert sup.fault_active                             # counter still draining (4 ms window)
    loop.step(int(cfg.reset_clear_s / DT) - 5)
    ok, msg = sup.try_reset(loop.t, loop.wall)
    assert not ok and 'a reset needs 0.200 s clear' in msg
    loop.step(5)
    assert sup.state is SafetyState.VENTED              # latched though the condition cleared
    assert not sup.fault_active
    loop.arm()
    assert sup.latched is None and sup.state is SafetyState.ARMED


def test_first_fault_stays_latched_when_more_follow(loop):
    loop.arm()
    loop.position[4] = 0.3
    loop.step(3)
    assert loop.sup.latched.name == 'obliquity_limit'
    loop.residual = 0.01
    loop.step(10)
    assert loop.sup.latched.name == 'obliquity_limit'
    assert loop.sup.redundancy.holds and loop.sup.redundancy.trips == 1


def test_status_version_changes_on_every_state_change(loop):
    v0 = loop.sup.version
    loop.arm()
    assert loop.sup.version == v0 + 1
    loop.step(10)
    assert loop.sup.version == v0 + 1                   # nothing changed: no status to publish
    loop.sup.manual_vent('operator_vent', loop.t)
    assert loop.sup.version == v0 + 2


# --------------------------------------------------------------------------- each monitor

@pytest.mark.parametrize('name, change, expect_value', [
    ('kinematics_redundancy', lambda lp: setattr(lp, 'residual', 0.003), 0.003),
    ('kinematics_invalid', lambda lp: setattr(lp, 'valid', False), None),
    ('pelvis_overspeed', lambda lp: lp.velocity.__setitem__(1, -1.5), -1.5),
    ('pogo_overspeed', lambda lp: lp.velocity.__setitem__(7, 9.0), 9.0),
    ('rotation_limit', lambda lp: lp.position.__setitem__(3, 0.71), 0.71),
    ('obliquity_limit', lambda lp: lp.position.__setitem__(4, -0.27), -0.27),
    ('force_tracking', lambda lp: lp.force_error.__setitem__(8, -60.0), -60.0),
    ('chamber_pressure', lambda lp: lp.p_b.__setitem__(4, 5000.0), 5000.0),
    ('supply_pressure', lambda lp: setattr(lp, 'supply', 250000.0), 250000.0),
    ('cylinder_length', lambda lp: lp.length.__setitem__(2, 0.0), 0.0),
])
def test_each_monitor_trips_by_name_within_its_window(loop, cfg, name, change, expect_value):
    loop.arm()
    loop.step(3)
    onset = loop.t
    change(loop)
    vents = loop.step(int(cfg.force_error_window_s / DT) + 50)
    assert any(vents), f'{name} did not trip'
    tripped_at = onset + vents.index(True) * DT
    f = loop.sup.latched
    assert f.name == name
    assert f.onset_s == pytest.approx(onset)
    window = cfg.reaction_time_s(name) - DT
    assert tripped_at - onset == pytest.approx(window, abs=1e-9)
    if expect_value is not None:
        assert f.value == pytest.approx(expect_value)
    assert name in f.message
    ok, msg = loop.sup.try_reset(loop.t, loop.wall)
    assert not ok and name in msg
    if name == 'force_tracking':
        # Vented, the controller closes its valves: tracking cannot be judged, so it blocks a
        # reset only for the hold-off (see the next-but-one test for what follows re-arming).
        loop.step(int(cfg.reset_clear_s / DT))
        assert loop.sup.try_reset(loop.t, loop.wall)[0]


def test_force_fault_that_persists_trips_again_after_rearming(loop, cfg):
    loop.arm()
    loop.force_error[2] = 120.0                         # e.g. a blocked valve
    loop.step(int(cfg.force_error_window_s / DT) + 50)
    assert loop.sup.latched.name == 'force_tracking'
    loop.step(int(cfg.reset_clear_s / DT))
    loop.arm()
    vents = loop.step(int(cfg.force_error_window_s / DT) + 50)
    assert loop.sup.latched.name == 'force_tracking'
    assert vents.index(True) * DT == pytest.approx(cfg.force_error_window_s)


def test_overspeed_message_names_the_axis(loop):
    loop.arm()
    loop.velocity[3] = 5.0
    loop.step(10)
    f = loop.sup.latched
    assert f.name == 'pelvis_overspeed' and 'rotation' in f.message and 'rad/s' in f.message


def test_force_tracking_is_ignored_while_the_controller_is_safe_or_vented(loop):
    loop.force_error[:] = 500.0
    loop.step(300)
    assert loop.sup.latched is None                     # vented: not evaluated, no blocker
    ok, msg = loop.sup.try_reset(loop.t, loop.wall)
    assert ok, msg
    loop.sup.plant_reset_done(True, '', loop.t)
    loop.vented = False
    loop.controlling = False                            # controller not yet out of safe
    loop.step(300)
    assert loop.sup.state is SafetyState.ARMED
    loop.controlling = True
    loop.step(int(loop.sup.config.force_error_window_s / DT) + 50)
    assert loop.sup.latched.name == 'force_tracking'
    assert loop.sup.latched.message.startswith('force_tracking: |pogo_left_hip| = 500 N > 15 N')  # worst ratio


@pytest.mark.parametrize('stream, field', [
    ('cylinder_states', 'length'), ('cylinder_states', 'p_a'),
    ('kinematic_state', 'velocity'), ('controller_status', 'force_error'),
    ('gait_phase', 'phase'),
])
def test_non_finite_data_vents_in_the_same_call(loop, stream, field):
    loop.arm()
    getattr(loop, field)[1] = math.nan
    assert loop.step(1) == [True]
    assert loop.sup.latched.name == f'nonfinite_{stream}'
    ok, msg = loop.sup.try_reset(loop.t, loop.wall)
    assert not ok and f'nonfinite_{stream}' in msg


def test_invalid_kinematics_does_not_read_its_residual(loop):
    loop.arm()
    loop.valid = False
    loop.residual = math.nan                            # undefined when the solver failed
    loop.step(5)
    assert loop.sup.latched.name == 'kinematics_invalid'


@pytest.mark.parametrize('stream', ['kinematic_state', 'controller_status', 'gait_phase'])
def test_watchdog_trips_in_the_loop_when_a_node_stops(loop, cfg, stream):
    loop.arm()
    loop.step(3)
    last = loop.t - DT
    loop.silent = {stream}
    vents = loop.step(20)
    f = loop.sup.latched
    assert f.name == f'watchdog_{stream}'
    assert f.onset_s == pytest.approx(last)             # the node's last sign of life
    detected = last + DT + vents.index(True) * DT
    assert detected - last == pytest.approx(cfg.timeout(stream))
    assert f.threshold == cfg.timeout(stream)
    ok, msg = loop.sup.try_reset(loop.t, loop.wall)
    assert not ok and f'{stream} stale' in msg
    loop.silent = set()
    loop.step(1)
    assert loop.sup.try_reset(loop.t, loop.wall)[0]


def test_missed_cycles_vent_once_the_plants_run_reaches_the_limit(loop, cfg):
    """The plant's count of cycles stepped without their command (realtime deadlines): a run
    shorter than the limit is tolerated, the limit vents in that sample's call, named, with the
    run's first sample as onset; arming is refused until the commands are on time again."""
    n = int(cfg.missed_cycles_max)
    loop.arm()
    for run in range(1, n):                   # late, but not for long enough
        loop.missed_cycles = run
        assert not any(loop.step(1))
    loop.missed_cycles = 0
    loop.step(2)
    first = loop.t
    vents = []
    for run in range(1, n + 1):
        loop.missed_cycles = run
        vents += loop.step(1)
    assert vents == [False] * (n - 1) + [True]
    f = loop.sup.latched
    assert f.name == 'missed_cycles' and f.value == n and f.threshold == n
    assert f.onset_s == pytest.approx(first)
    assert f'{n} cycles in a row' in f.message
    assert cfg.reaction_time_s('missed_cycles') == pytest.approx(n * DT)
    assert not loop.sup.try_reset(loop.t, loop.wall)[0]
    loop.missed_cycles = 0
    loop.step(int(cfg.reset_clear_s / DT) + 1)
    assert loop.sup.try_reset(loop.t, loop.wall)[0]


def test_watchdog_timer_catches_the_plant_stream_stopping(loop, cfg):
    loop.arm()
    last = loop.t - DT
    loop.silent = set(STREAMS)
    t = last
    while not loop.sup.check_watchdogs(t):             # e.g. every /clock tick
        t += DT
        assert t < 1.0
    assert loop.sup.latched.name == 'watchdog_cylinder_states'
    assert t - last == pytest.approx(cfg.timeout('cylinder_states'))


def test_unwatched_streams_are_not_required(geom):
    cfg = SafetyConfig.from_mapping({'watched_streams': ['cylinder_states', 'kinematic_state'],
                                     'watchdog_timeout_s': [0.02, 0.02]}, geom)
    sup = SafetySupervisor(cfg)
    assert not sup.force.enabled
    lp = Loop(sup)
    lp.silent = {'controller_status', 'gait_phase'}
    # The loop must not feed streams that are not watched (the node does not subscribe).
    lp.step(3)
    assert sup.try_reset(lp.t, lp.wall)[0]


@pytest.mark.parametrize('switch', MANUAL_SWITCHES)
def test_manual_switch_vents_at_once_and_is_latched(loop, switch):
    loop.arm()
    assert loop.sup.manual_vent(switch, loop.t)
    assert loop.sup.latched.name == switch and loop.sup.state is SafetyState.VENTED
    loop.step(5)
    assert loop.sup.state is SafetyState.VENTED
    assert loop.sup.try_reset(loop.t, loop.wall)[0]     # nothing holds: reset accepted


def test_plant_that_vents_on_its_own_while_armed_trips_after_the_grace(loop, cfg):
    loop.arm()
    loop.step(5)
    loop.vented = True                                  # e.g. the plant's dead-man fired
    vents = loop.step(100)
    assert loop.sup.latched.name == 'plant_vented'
    assert vents.index(True) * DT == pytest.approx(cfg.plant_vent_grace_s)


def test_plant_vented_is_not_judged_until_the_plant_answers_the_reset(loop):
    assert loop.sup.try_reset(loop.t, loop.wall)[0]
    loop.step(200)                                      # plant still vented, answer pending
    assert loop.sup.state is SafetyState.ARMED
    assert loop.sup.plant_reset_done(False, 'safety heartbeat stale', loop.t)
    assert loop.sup.latched.name == 'plant_reset_refused'
    assert 'safety heartbeat stale' in loop.sup.latched.message


def test_plant_ignoring_the_vent_is_flagged(loop, cfg):
    loop.vented = False
    loop.step(int(cfg.plant_vent_grace_s / DT) + 2)
    assert loop.sup.plant_ignores_vent.active
    assert loop.sup.latched.name == 'plant_ignores_vent'
    assert loop.sup.state is SafetyState.VENTED


def test_clock_going_back_vents_and_needs_fresh_streams(loop):
    loop.arm()
    loop.step(100)
    loop.k = 0                                          # the plant restarted
    assert loop.step(1) == [True]
    assert loop.sup.latched.name == 'time_jump'
    loop.step(2)
    assert loop.sup.try_reset(loop.t, loop.wall)[0]


def test_reconfigure_keeps_the_latch_and_applies_new_thresholds(loop, geom):
    loop.arm()
    loop.position[3] = 0.5
    loop.step(5)
    assert loop.sup.state is SafetyState.ARMED
    loop.sup.reconfigure(SafetyConfig.from_mapping({'rotation_limit_rad': 0.4}, geom))
    assert loop.sup.state is SafetyState.ARMED
    loop.step(5)
    assert loop.sup.latched.name == 'rotation_limit'
    assert loop.sup.latched.threshold == 0.4
    with pytest.raises(ConfigError, match='cannot change at run time'):
        loop.sup.reconfigure(SafetyConfig.from_mapping(
            {'watched_streams': ['cylinder_states'], 'watchdog_timeout_s': [0.02]}, geom))


def test_peak_ratio_records_the_margin_used(loop):
    loop.arm()
    loop.velocity[0] = 0.5
    loop.step(3)
    loop.velocity[0] = 0.1
    loop.step(3)
    assert loop.sup.pelvis_speed.peak_ratio == pytest.approx(0.5 / loop.sup.config.pelvis_velocity_limit[0])
    # cylinder_states k is checked before controller_status k arrives: one sample of lag.
    assert loop.sup.streams['controller_status'].watchdog.peak_ratio == pytest.approx(DT / 0.02)


def test_reset_refused_between_the_peaks_of_an_oscillating_fault(loop, cfg):
    loop.arm()
    k0 = loop.k
    for i in range(200):                    # 6 Hz lateral oscillation peaking at 2x the limit
        loop.velocity[1] = 2.0 * math.sin(2 * math.pi * 6.0 * (loop.k - k0) * DT)
        loop.step(1)
        if loop.sup.state is SafetyState.VENTED and abs(loop.velocity[1]) < 0.5:
            break
    assert loop.sup.latched.name == 'pelvis_overspeed'
    assert not loop.sup.pelvis_speed.holds           # this sample is below the limit ...
    ok, msg = loop.sup.try_reset(loop.t, loop.wall)
    assert not ok and 'pelvis_overspeed' in msg     # ... but the fault has not gone away
    loop.velocity[1] = 0.0
    loop.step(int(cfg.reset_clear_s / DT) + 1)      # clear for the hold-off
    assert loop.sup.try_reset(loop.t, loop.wall)[0]


def test_peak_ratio_is_tracked_only_while_armed(loop):
    loop.velocity[0] = 0.5                              # vented: the walker moves the robot
    loop.step(3)
    assert math.isnan(loop.sup.pelvis_speed.peak_ratio)
    loop.velocity[0] = 0.0
    loop.arm()
    loop.velocity[0] = 0.3
    loop.step(3)
    assert loop.sup.pelvis_speed.peak_ratio == pytest.approx(0.3 / 0.6)


def test_an_approached_limit_warns_once_per_interval_and_not_while_vented(loop):
    mon = loop.sup.pelvis_speed
    loop.velocity[1] = 0.55                             # vented: nothing to warn of
    loop.step(3)
    assert mon.approach(0.8, 0.5) == ''
    loop.velocity[1] = 0.0
    loop.arm()
    loop.velocity[1] = -0.51                            # 85 % of 0.6 m/s, for one sample
    loop.step(1)
    loop.velocity[1] = 0.1
    loop.step(5)
    msg = mon.approach(0.8, 0.5)
    assert msg == ('pelvis_overspeed: |y| reached 0.51 m/s, 85 % of the 0.6 m/s limit, in the '
                   'last 0.5 s')
    assert mon.approach(0.8, 0.5) == ''                 # read: the next interval starts clean
    loop.velocity[1] = 0.45                             # 75 %: below the warning
    loop.step(2)
    assert mon.approach(0.8, 0.5) == ''
    assert loop.sup.state is SafetyState.ARMED


def test_each_numbered_vent_command_vents_the_plant_once_whichever_topic_brings_it_first():
    from pam_pogo_core.safety import VentCount
    ms = 1_000_000
    # Message first (#4 at 100 ms), then a heartbeat sent before it (count 3), then the one
    # counting it (count 4): one vent, not a second one after a reset in between (fc80).
    c = VentCount()
    assert c.on_heartbeat(3, 98 * ms)                  # the first count seen vents (start-up)
    assert c.on_command(4, 100 * ms)
    assert not c.on_heartbeat(3, 99 * ms)
    assert not c.on_heartbeat(4, 102 * ms)
    # The mirror: the heartbeat's count first, then its command's message.
    assert c.on_heartbeat(5, 110 * ms)
    assert not c.on_command(5, 108 * ms)
    # A jump of two: both messages were applied by it.
    assert c.on_heartbeat(7, 120 * ms)
    assert not c.on_command(6, 117 * ms) and not c.on_command(7, 118 * ms)
    # Unnumbered commands (another sender) always vent; resends are numbered anew and vent.
    assert c.on_command(0, 121 * ms)
    assert c.on_command(8, 130 * ms) and not c.on_heartbeat(8, 132 * ms)


def test_a_restarted_safety_node_numbering_anew_still_vents_the_plant():
    from pam_pogo_core.safety import VentCount
    s = 1_000_000_000
    c = VentCount()
    assert c.on_heartbeat(1, 1 * s) and c.on_heartbeat(4, 5 * s)   # old node: up to #4
    # New node: its start-up vent #1 (stamped later) vents, its heartbeats set the count anew,
    # and its next command vents from either topic.
    assert c.on_command(1, 9 * s)
    assert not c.on_heartbeat(1, 9 * s + 2)
    assert c.count == 1
    assert c.on_heartbeat(2, 10 * s)
    # A later command of the new node numbered like one the old node's heartbeat applied
    # (#4) is stamped long after it: it vents.
    assert c.on_heartbeat(3, 11 * s)
    assert c.on_command(4, 12 * s)
    # No heartbeat yet: count 0 is no vent, a count above it is.
    fresh = VentCount()
    assert not fresh.on_heartbeat(0, 1) and fresh.on_heartbeat(1, 2)
