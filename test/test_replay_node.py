"""Node tests of the replay node: its own process, driven by a test client that plays the
kinematics (KinematicState), the footswitches and the safety node (SafetyStatus, latched)."""
from __future__ import annotations

import re
import time

import numpy as np
import pytest
from pam_pogo_msgs.msg import (Footswitches, GaitPhase, KinematicState, MeanTrajectory, ModeState,
                               ReferenceState, SafetyStatus)
from pam_pogo_msgs.srv import FilePath, SetMode
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter as RclParameter
from rostest_helpers import TRANSITIONS, TestClient, bring_up_feeding, wait_matched
from test_phase import synthetic_walk

from pam_pogo_common import qos
from pam_pogo_common.launcher import load_graph
from pam_pogo_core import phase, topics
from pam_pogo_core.safety import SafetyConfig

pytestmark = pytest.mark.graph   # node processes over DDS (not in make test-quick)

DT = 0.002
TIMEOUT = 60.0
PRIME_STEP = 10 ** 8


class ReplayDriver:
    """Plays the replay node's inputs in lockstep with its GaitPhase answers."""

    def __init__(self, client: TestClient) -> None:
        self.client = client
        n = client.node
        self.pub_state = n.create_publisher(KinematicState, topics.KINEMATIC_STATE, qos.LOOP)
        self.pub_fs = n.create_publisher(Footswitches, topics.FOOTSWITCHES, qos.LOOP)
        self.pub_safety = n.create_publisher(SafetyStatus, topics.SAFETY_STATUS, qos.LATCHED)
        self.phases: dict[int, GaitPhase] = {}
        self.refs: dict[int, ReferenceState] = {}
        self.modes: list[ModeState] = []
        self.means: list[MeanTrajectory] = []
        self.endpoints = [
            self.pub_state, self.pub_fs, self.pub_safety,
            n.create_subscription(GaitPhase, topics.GAIT_PHASE,
                                  lambda m: self.phases.__setitem__(m.step, m), qos.LOOP),
            n.create_subscription(ReferenceState, topics.REFERENCE,
                                  lambda m: self.refs.__setitem__(m.step, m), qos.LOOP),
            n.create_subscription(ModeState, topics.MODE, self.modes.append, TRANSITIONS)]
        n.create_subscription(MeanTrajectory, topics.MEAN_TRAJECTORY, self.means.append,
                              qos.LATCHED)
        self.step = 0

    def bring_up(self, graph) -> None:
        """Configure the node, match this client, activate it with a sample of an out-of-band
        step fed meanwhile (the test's steps from 0 then read as a plant that restarted)."""
        graph.configure()
        wait_matched(self.client, self.endpoints)
        kin = KinematicState()
        kin.step = PRIME_STEP
        kin.valid = True
        fs = Footswitches()
        fs.step = PRIME_STEP

        def feed() -> None:
            self.pub_fs.publish(fs)
            self.pub_state.publish(kin)
        bring_up_feeding(graph, feed, configure=False)
        self.client.wait_for(lambda: PRIME_STEP in self.phases and self.mode is not None,
                             TIMEOUT, 'the primed answer and the latched mode')

    @property
    def mode(self) -> ModeState | None:
        return self.modes[-1] if self.modes else None

    def safety(self, state: int, fault: str = '') -> None:
        m = SafetyStatus()
        m.state = state
        m.fault_name = fault
        m.message = fault or 'ok'
        self.pub_safety.publish(m)

    def wait_mode(self, mode: str) -> ModeState:
        return self.client.wait_for(lambda: self.mode is not None and self.mode.mode == mode
                                    and self.mode, TIMEOUT, f'mode {mode}')

    def set_mode(self, mode: str, **kw) -> SetMode.Response:
        req = SetMode.Request()
        req.mode = mode
        for k, v in kw.items():
            setattr(req, k, v)
        return self.client.call(SetMode, topics.SET_MODE, req, timeout=TIMEOUT)

    def feed(self, pos: np.ndarray, vel: np.ndarray, right: np.ndarray | None = None,
             window: int = 4) -> range:
        """Publish the samples as consecutive plant steps, at most ``window`` unanswered."""
        first = self.step
        deadline = time.monotonic() + TIMEOUT + pos.shape[0] * 0.01
        for i in range(pos.shape[0]):
            k = self.step
            while k >= window and (k - window) not in self.phases:
                if time.monotonic() > deadline:
                    raise TimeoutError(f'replay node stopped answering at step {k - window}')
                time.sleep(0.0002)
            stamp_ns = k * 2_000_000
            if right is not None:
                f = Footswitches()
                f.header.stamp.sec, f.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
                f.step = k
                f.right = bool(right[i])
                f.left = not bool(right[i])
                self.pub_fs.publish(f)
            m = KinematicState()
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
            m.step = k
            m.position[:] = pos[i]
            m.velocity[:] = vel[i]
            m.valid = True
            m.redundancy_ok = True
            self.pub_state.publish(m)
            self.step += 1
        self.client.wait_for(lambda: (self.step - 1) in self.phases and self.step in self.refs,
                             TIMEOUT, 'the last answer')
        return range(first, self.step)


@pytest.fixture
def replay_node(domain_id, tmp_path):
    graph = load_graph('graph.yaml', domain_id=domain_id, only=['replay'], log_dir=tmp_path)
    graph.start()
    try:
        with TestClient('replay_test', domain_id=domain_id) as client:
            driver = ReplayDriver(client)
            driver.bring_up(graph)
            yield graph, client, driver
    finally:
        codes = graph.stop()
        log = graph.log_tail('replay', 40)
        assert codes['replay'] == 0, f'replay exited with {codes["replay"]}:\n{log}'


def _walk(seconds: float, **kw):
    t, pos, vel, truth, right = synthetic_walk(seconds, **kw)
    return pos, vel, truth, right


def _planned_reference(tmp_path, period_s=1.0, heel=float('nan')):
    n = 500
    T = np.arange(n) / n
    from test_phase import pattern
    mean = phase.MeanTrajectory.from_positions(pattern(T), period_s, heel_strike_phase=heel)
    return mean.save(tmp_path / 'planned.npz')


def test_mode_manager_refuses_bad_requests_and_follows_safety(replay_node, tmp_path):
    graph, client, d = replay_node
    # The graph starts vented: every request refused, nothing changes.
    assert d.mode.mode == 'vented'
    res = d.set_mode('backdrive')
    assert not res.success and 'vented' in res.message and res.mode == 'vented'
    d.safety(SafetyStatus.STATE_ARMED)
    d.wait_mode('backdrive')
    pos, vel, _, _ = _walk(0.2)
    d.feed(pos, vel)
    ref = d.refs[d.step]
    assert not ref.pam_active and not ref.pogo_active
    np.testing.assert_allclose(ref.position, pos[-1])
    assert not d.phases[d.step - 1].replaying and d.phases[d.step - 1].t_est == 0.0
    n_modes = len(d.modes)
    bad = [
        (dict(mode='replay'), 'no reference'),
        (dict(mode='dance'), 'unknown mode'),
        (dict(mode='teach', estimator='magic'), 'unknown estimator'),
        (dict(mode='backdrive', amplitude_scale=[1.0, float('nan')] + [1.0] * 7),
         r'amplitude_scale\[y\]'),
        (dict(mode='teach', offset=[0.0] * 6 + [-0.5, 0.0, 0.0]), r'offset\[left_knee\]'),
        (dict(mode='backdrive', teach_pogo=True), 'teach_pogo'),
        (dict(mode='cancel'), 'no teach recording'),
    ]
    for kw, why in bad:
        res = d.set_mode(**kw)
        assert not res.success, kw
        assert re.search(why, res.message), res.message
        assert res.mode == 'backdrive'
    # Loading: a broken file is refused with its reason; a planned pattern loads.
    junk = tmp_path / 'junk.npz'
    junk.write_text('nope')
    res = client.call(FilePath, topics.LOAD_REFERENCE, FilePath.Request(path=str(junk)))
    assert not res.success and 'not a mean-trajectory' in res.message
    assert len(d.modes) == n_modes and not d.mode.reference_available
    path = _planned_reference(tmp_path)
    res = client.call(FilePath, topics.LOAD_REFERENCE, FilePath.Request(path=str(path)))
    assert res.success, res.message
    client.wait_for(lambda: d.means, TIMEOUT, 'the latched mean trajectory')
    assert d.means[-1].samples == 500 and d.means[-1].source == str(path)
    client.wait_for(lambda: d.mode.reference_available, TIMEOUT, 'reference_available')
    for kw, why in [(dict(mode='replay', pogo=True), 'no taught POGO'),
                    (dict(mode='replay', estimator='footswitch'), 'heel-strike phase'),
                    (dict(mode='replay', estimator='anchored'), 'heel-strike phase'),
                    (dict(mode='replay', amplitude_scale=[1.0] * 4 + [6.0] + [1.0] * 4),
                     r'amplitude_scale\[obliquity\]'),
                    (dict(mode='replay', amplitude_scale=[1.0] * 4 + [2.0] + [1.0] * 4,
                          offset=[0.0] * 4 + [0.2] + [0.0] * 4), 'hard stop')]:
        res = d.set_mode(**kw)
        assert not res.success and re.search(why, res.message), res.message
    assert d.mode.mode == 'backdrive'
    # Twice the lateral amplitude would reach the shipped safety.yaml's 0.6 m/s over-speed
    # limit beyond 0.6 / (2 x the pattern's peak) of the taught speed: the timer stops there.
    peak = phase.MeanTrajectory.load(path).peak_velocity[1]
    res = d.set_mode('replay', amplitude_scale=[1.0, 2.0] + [1.0] * 7)
    assert res.success and f'capped at {0.6 / (2 * peak):.2f} x the taught' in res.message
    # Replay, then a vent: references go inactive at once, mode vented; re-arm: backdrive.
    assert d.set_mode('replay').success
    d.wait_mode('replay')
    pos, vel, _, _ = _walk(1.0, seed=3)
    d.feed(pos, vel)
    assert d.refs[d.step].pam_active
    d.safety(SafetyStatus.STATE_VENTED, 'operator_vent')
    vented = d.wait_mode('vented')
    assert 'operator_vent' in vented.message
    steps = d.feed(pos[:20], vel[:20])
    assert not any(d.refs[k + 1].pam_active for k in steps)
    assert not d.set_mode('replay').success
    d.safety(SafetyStatus.STATE_ARMED)
    d.wait_mode('backdrive')
    assert graph.alive('replay')


def test_shaping_follows_the_safety_nodes_limits_at_run_time(replay_node, tmp_path, domain_id):
    """The safety node's over-speed limits are its run-time parameters: the replay node reads
    them when it arms and follows every change it publishes (here a stand-in node named
    safety; the shipped safety.yaml, which the replay node starts from, allows these replays)."""
    graph, client, d = replay_node
    path = _planned_reference(tmp_path)
    peak = phase.MeanTrajectory.load(path).peak_velocity[1]
    low = [0.6, round(0.8 * peak, 4), 0.6, 2.5, 2.0]

    def stand_in(**kw) -> TestClient:
        node = TestClient('safety', domain_id=domain_id, **kw)
        for name, value in (('pelvis_velocity_limit', low),
                            ('pogo_velocity_limit', list(SafetyConfig.pogo_velocity_limit)),
                            ('rotation_limit_rad', SafetyConfig.rotation_limit_rad),
                            ('obliquity_limit_rad', SafetyConfig.obliquity_limit_rad)):
            node.node.declare_parameter(name, value)
        return node

    def logged(what: str, count: int = 1) -> str:
        return client.wait_for(lambda: graph.log_tail('replay', 200).count(what) >= count,
                               TIMEOUT, f'{count} x {what!r} in the replay log')

    # Its parameter events elsewhere: what the replay node learns, it learns by asking.
    with stand_in(cli_args=['--ros-args', '-r', '/parameter_events:=/not_heard']):
        d.safety(SafetyStatus.STATE_ARMED)
        d.wait_mode('backdrive')
        assert client.call(FilePath, topics.LOAD_REFERENCE,
                           FilePath.Request(path=str(path))).success
        logged('shaping limits read from /safety')
        res = d.set_mode('replay')
        assert not res.success and 'pelvis_velocity_limit' in res.message, res.message
        assert f'({low[1]:g} m/s)' in res.message
    # A safety node that publishes its changes: each is followed as it is accepted.
    with stand_in() as safety:
        n = safety.node
        client.wait_for(lambda: n._parameter_event_publisher.get_subscription_count() > 0,
                        TIMEOUT, "the replay node's parameter-event reader")
        n.set_parameters([RclParameter('pelvis_velocity_limit', value=[0.6] * 3 + [2.5, 2.0])])
        logged('shaping limits changed by /safety')
        res = d.set_mode('replay')
        assert res.success, res.message
        # Lowered under the running replay: it goes on (the safety node decides), named.
        n.set_parameters([RclParameter('pelvis_velocity_limit', value=low)])
        logged('the running replay no longer fits')
        assert d.mode.mode == 'replay'
        # Something no safety node would accept is not used.
        n.set_parameters([RclParameter('pelvis_velocity_limit', value=[0.6, 0.6])])
        logged('not used: safety: pelvis_velocity_limit needs 5 values')
        res = d.set_mode('replay', amplitude_scale=[1.0, 0.5] + [1.0] * 7)
        assert res.success, res.message
        assert not d.set_mode('replay').success
    # A node of that name without the safety node's limits is named, and changes nothing
    # (its parameter events elsewhere: its one limit must not arrive that way).
    with TestClient('safety', domain_id=domain_id,
                    cli_args=['--ros-args', '-r', '/parameter_events:=/not_heard']) as other:
        other.node.declare_parameter('pelvis_velocity_limit', [0.6] * 3 + [2.5, 2.0])
        d.safety(SafetyStatus.STATE_VENTED, 'operator_vent')
        d.wait_mode('vented')
        d.safety(SafetyStatus.STATE_ARMED)
        d.wait_mode('backdrive')
        logged('/safety does not declare all of pelvis_velocity_limit, pogo_velocity_limit')
        assert not d.set_mode('replay').success
    assert graph.alive('replay')


def test_teach_replay_and_reference_timing(replay_node, tmp_path):
    graph, client, d = replay_node
    d.safety(SafetyStatus.STATE_ARMED)
    d.wait_mode('backdrive')
    res = d.set_mode('teach', pogo=True)
    assert res.success, res.message
    pos, vel, _, right = _walk(2.5, cadence_hz=0.9, seed=21)
    d.feed(pos, vel, right)
    # Too short: refused, still teaching, the recording goes on.
    res = d.set_mode('backdrive')
    assert not res.success and 'too short' in res.message and res.mode == 'teach'
    pos, vel, _, right = _walk(9.0, cadence_hz=0.9, seed=22)
    d.feed(pos, vel, right)
    res = d.set_mode('replay', pogo=True)
    assert res.success, res.message
    assert 'new mean trajectory' in res.message
    client.wait_for(lambda: d.means and d.means[-1].has_pogo, TIMEOUT, 'the taught mean')
    m = d.means[-1]
    assert m.period_s == pytest.approx(1 / 0.9, rel=0.05) and m.cycles >= 5
    assert m.samples == 1000 and len(m.position) == 9000 and m.source == 'teach'
    mode = d.wait_mode('replay')
    assert mode.pogo and mode.reference_has_pogo
    assert mode.reference_period_s == pytest.approx(m.period_s)
    # Replay against a walker 5% faster than taught: T_est follows the walker's true phase.
    pos, vel, truth, right = _walk(6.0, cadence_hz=0.945, seed=23)
    steps = d.feed(pos, vel, right)
    err = np.array([phase.wrap_phase(d.phases[k].t_est - truth[i]) for i, k in enumerate(steps)])
    assert abs(err.mean()) < 0.01 and err.std() < 0.02
    last = steps[-1]
    ph = d.phases[last]
    assert ph.replaying and ph.sync and ph.estimator == GaitPhase.ESTIMATOR_STATE
    assert ph.nominal_speed == pytest.approx(1 / m.period_s)
    assert ph.speed == pytest.approx(ph.nominal_speed + 2.5 * ph.error, abs=1e-9)
    # The reference for step k+1 is stamped for k+1 and sits at T_rep(k) + u dt.
    ref = d.refs[last + 1]
    assert ref.header.stamp.sec * 1e9 + ref.header.stamp.nanosec == (last + 1) * 2_000_000
    assert ref.replay_time == pytest.approx((ph.t_rep + ph.speed * DT) % 1.0, abs=1e-9)
    assert ref.pam_active and ref.pogo_active
    # Sync stays locked after the initial alignment: the lag history has no drift.
    lags = np.array([d.phases[k].error for k in steps[len(steps) // 2:]])
    assert np.abs(lags).max() < 0.1
    # Sync off (condition D): constant speed f0, PAM only, POGO follows the measured state.
    assert d.set_mode('replay', sync=False).success
    steps = d.feed(pos[:200], vel[:200], right[:200])
    ph = d.phases[steps[-1]]
    assert not ph.sync and ph.speed == pytest.approx(ph.nominal_speed)
    ref = d.refs[steps[-1] + 1]
    assert ref.pam_active and not ref.pogo_active
    np.testing.assert_allclose(ref.position[5:], pos[199, 5:])
    # The footswitch baseline and the heel-anchored extension: selectable since the teach saw
    # heel strikes, each with its own code on /pam/gait_phase and the walker's phase.
    for estimator, code in (('footswitch', GaitPhase.ESTIMATOR_FOOTSWITCH),
                            ('anchored', GaitPhase.ESTIMATOR_ANCHORED)):
        assert d.set_mode('replay', estimator=estimator).success
        steps = d.feed(pos, vel, right)
        assert d.phases[steps[-1]].estimator == code
        err = np.array([phase.wrap_phase(d.phases[k].t_est - truth[i])
                        for i, k in enumerate(steps) if i > 2000])
        assert np.abs(err).max() < 0.1, estimator
    # Save (never overwriting) and load back.
    path = tmp_path / 'taught.npz'
    res = client.call(FilePath, topics.SAVE_REFERENCE, FilePath.Request(path=str(path)))
    assert res.success, res.message
    res = client.call(FilePath, topics.SAVE_REFERENCE, FilePath.Request(path=str(path)))
    assert not res.success and 'exists' in res.message
    res = client.call(FilePath, topics.LOAD_REFERENCE, FilePath.Request(path=str(path)))
    assert not res.success and 'backdrive first' in res.message
    assert d.set_mode('backdrive').success
    res = client.call(FilePath, topics.LOAD_REFERENCE, FilePath.Request(path=str(path)))
    assert res.success, res.message
    back = phase.MeanTrajectory.load(path)
    assert back.has_pogo and back.period_s == pytest.approx(m.period_s)
    np.testing.assert_allclose(back.position.ravel(), np.asarray(m.position))


def test_leg_teach_during_replay_and_cancel(replay_node, tmp_path):
    graph, client, d = replay_node
    d.safety(SafetyStatus.STATE_ARMED)
    d.wait_mode('backdrive')
    path = _planned_reference(tmp_path, period_s=1.0, heel=0.3)
    assert client.call(FilePath, topics.LOAD_REFERENCE, FilePath.Request(path=str(path))).success
    # Condition E: PAM replays while the legs are recorded; the next set_mode makes PAM + POGO.
    res = d.set_mode('replay', teach_pogo=True)
    assert res.success and 'recording the legs' in res.message, res.message
    pos, vel, _, right = _walk(8.0, seed=31)
    steps = d.feed(pos, vel, right)
    assert d.refs[steps[-1] + 1].pam_active and not d.refs[steps[-1] + 1].pogo_active
    res = d.set_mode('replay', pogo=True)
    assert res.success and 'new mean trajectory' in res.message, res.message
    client.wait_for(lambda: d.means[-1].has_pogo and d.means[-1].source == 'teach', TIMEOUT,
                    'the PAM + POGO mean')
    steps = d.feed(pos[:50], vel[:50], right[:50])
    assert d.refs[steps[-1] + 1].pogo_active
    # A teach can be cancelled: recording discarded, the reference kept.
    assert d.set_mode('backdrive').success
    assert d.set_mode('teach').success
    d.feed(pos[:500], vel[:500], right[:500])
    n_means = len(d.means)
    res = d.set_mode('cancel')
    assert res.success and res.mode == 'backdrive', res.message
    assert len(d.means) == n_means and d.wait_mode('backdrive').reference_has_pogo


def test_parameters_are_validated_and_applied(replay_node, tmp_path):
    graph, client, d = replay_node

    def set_param(name, value):
        pv = ParameterValue()
        if isinstance(value, list):
            pv.type, pv.double_array_value = ParameterType.PARAMETER_DOUBLE_ARRAY, value
        else:
            pv.type, pv.double_value = ParameterType.PARAMETER_DOUBLE, float(value)
        req = SetParameters.Request(parameters=[Parameter(name=name, value=pv)])
        return client.call(SetParameters, '/replay/set_parameters', req).results[0]

    assert not set_param('feedback_gain', -1.0).successful
    assert not set_param('max_speed_ratio', 0.9).successful
    r = set_param('weights', [1.0] * 9)
    assert not r.successful and '18' in r.reason
    assert not set_param('weights', [-1.0] * 18).successful
    for name in ('anchor_lead', 'anchor_trail'):
        r = set_param(name, 0.5)                # half a cycle: no bound at all
        assert not r.successful and name in r.reason
        assert set_param(name, 0.1).successful
    d.safety(SafetyStatus.STATE_ARMED)
    d.wait_mode('backdrive')
    path = _planned_reference(tmp_path)
    assert client.call(FilePath, topics.LOAD_REFERENCE, FilePath.Request(path=str(path))).success
    assert d.set_mode('replay').success
    pos, vel, _, _ = _walk(1.0, cadence_hz=1.1, seed=41)
    steps = d.feed(pos, vel)
    assert d.phases[steps[-1]].speed != pytest.approx(1.0)
    # K = 0: sync on but nothing to correct with, the timer runs at f0.
    assert set_param('feedback_gain', 0.0).successful
    steps = d.feed(pos, vel)
    assert all(d.phases[k].speed == pytest.approx(1.0) for k in steps)
    # A 20 mm lateral offset set mid-replay is blended in over shaping_ramp_s: the reference
    # moves less than 2 mm a step (its own motion and the ramp's), where it would jump 20 mm.
    assert not set_param('shaping_ramp_s', -0.1).successful
    assert not set_param('shaping_ramp_s', 11.0).successful
    assert set_param('shaping_ramp_s', 0.2).successful
    y = [d.refs[d.step].position[1]]
    res = d.set_mode('replay', offset=[0.0, 0.02] + [0.0] * 7)
    assert res.success and 'new shaping blended in over 0.2 s' in res.message, res.message
    steps = d.feed(pos[:200], vel[:200])
    y += [d.refs[k + 1].position[1] for k in steps]
    assert np.abs(np.diff(y)).max() < 0.002


def test_mode_cli_is_a_client_of_the_mode_service(replay_node, tmp_path, capsys, monkeypatch):
    from pam_pogo_control import mode_cli
    graph, client, d = replay_node
    dom = ['--domain-id', str(graph.domain_id), '--timeout', '30']
    assert mode_cli.main(['status'] + dom) == 0
    assert 'mode: vented' in capsys.readouterr().out
    assert mode_cli.main(['backdrive'] + dom) == 1
    assert 'refused' in capsys.readouterr().err
    d.safety(SafetyStatus.STATE_ARMED)
    d.wait_mode('backdrive')
    assert mode_cli.main(['replay'] + dom) == 1
    assert 'no reference' in capsys.readouterr().err
    # Relative paths mean the CLI's working directory, not the node's.
    path = _planned_reference(tmp_path, heel=0.3)
    monkeypatch.chdir(tmp_path)
    assert mode_cli.main(['load', path.name] + dom) == 0
    assert mode_cli.main(['replay', '--sync', 'off', '--scale', 'y=1.2', '--offset',
                          'knees=-0.01', '--assist', 'adaptive', '--gain-schedule',
                          'rotation_at_heel_strike'] + dom) == 0
    out = capsys.readouterr().out
    assert 'sync off' in out and 'assist adaptive' in out
    mode = d.wait_mode('replay')
    assert not mode.sync and mode.amplitude_scale[1] == pytest.approx(1.2)
    assert mode.offset[6] == mode.offset[8] == pytest.approx(-0.01) and mode.offset[0] == 0.0
    assert mode_cli.main(['status'] + dom) == 0
    out = capsys.readouterr().out
    assert 'mode: replay' in out and 'y=1.2' in out and 'left_knee=-0.01 m' in out
    assert 'assist: adaptive   gain schedule: rotation_at_heel_strike' in out
    assert mode_cli.main(['save', 'copy.npz'] + dom) == 0
    assert (tmp_path / 'copy.npz').is_file()
    assert mode_cli.main(['save', 'copy.npz'] + dom) == 1
    assert 'exists' in capsys.readouterr().err
    # Usage errors never reach the node.
    n = len(d.modes)
    assert mode_cli.main(['replay', '--scale', 'ankle=2'] + dom) == 2
    assert 'unknown axis' in capsys.readouterr().err
    assert mode_cli.main(['load'] + dom) == 2
    with pytest.raises(SystemExit):
        mode_cli.main(['fly'] + dom)
    assert len(d.modes) == n and d.mode.mode == 'replay'


def test_mode_cli_reports_a_missing_node(domain_id, capsys):
    from pam_pogo_control import mode_cli
    assert mode_cli.main(['teach', '--domain-id', str(domain_id), '--timeout', '1']) == 1
    assert 'no answer from the replay node' in capsys.readouterr().err


def test_assistance_reaches_the_reference_and_the_assist_topic(replay_node, tmp_path):
    """SetMode's assist and gain_schedule over DDS: each reference carries the schedule's
    multipliers at its phase times the level, /pam/assist reports each cycle with the schedule's
    table, a run-time ceiling that the schedule in force would break is refused."""
    from pam_pogo_core import assist
    from pam_pogo_msgs.msg import AssistState
    graph, client, d = replay_node
    states: list = []
    client.node.create_subscription(AssistState, topics.ASSIST, states.append, qos.EVENTS)
    d.safety(SafetyStatus.STATE_ARMED)
    d.wait_mode('backdrive')
    heel = 0.3
    path = _planned_reference(tmp_path, period_s=1.0, heel=heel)
    assert client.call(FilePath, topics.LOAD_REFERENCE, FilePath.Request(path=str(path))).success
    time.sleep(0.5)                                  # the assist subscription matched
    res = d.set_mode('replay', assist='adaptive', gain_schedule='lateral_support_in_swing')
    assert res.success and 'assist adaptive' in res.message, res.message
    mode = d.wait_mode('replay')
    assert mode.assist == 'adaptive' and mode.gain_schedule == 'lateral_support_in_swing'
    pos, vel, _, right = _walk(3.5, seed=51)
    steps = d.feed(pos, vel, right)
    client.wait_for(lambda: len(states) >= 3, TIMEOUT, 'three /pam/assist messages')
    lat = assist.load_schedules('gain_schedules.yaml')['lateral_support_in_swing']
    p, dd = np.empty(9), np.empty(9)
    y = 1
    for k in list(steps)[-300::41]:
        ref = d.refs[k + 1]
        lvl = [s for s in states if s.header.stamp.sec + 1e-9 * s.header.stamp.nanosec
               <= k * DT][-1].level
        lat.evaluate(ref.replay_time - heel, p, dd)
        assert ref.gain_scale_p[y] == pytest.approx(p[y] * lvl[y], rel=1e-9)
        assert ref.gain_scale_d[y] == pytest.approx(dd[y] * lvl[y], rel=1e-9)
        assert ref.gain_scale_p[0] == pytest.approx(lvl[0])   # x: not scheduled, a_0
    first = states[0]
    assert first.cycle == 0 and first.samples == 0 and np.all(np.array(first.level) == 1.0)
    assert first.gain_schedule == 'lateral_support_in_swing'
    assert first.schedule_origin == 'right_heel_strike'
    np.testing.assert_allclose(first.schedule_p, lat.p.ravel())
    assert states[-1].samples > 0 and states[-1].level[y] < 1.0   # on the pattern: it forgets
    # 1.5 x the gains times a level up to 2 is 3: a ceiling of 2.5 is refused now.
    pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=2.5)
    req = SetParameters.Request(parameters=[Parameter(name='max_gain_scale', value=pv)])
    r = client.call(SetParameters, '/replay/set_parameters', req).results[0]
    assert not r.successful and 'above max_gain_scale 2.5' in r.reason
    # A vent resets the level and says so.
    n = len(states)
    d.safety(SafetyStatus.STATE_VENTED, 'test_vent')
    d.wait_mode('vented')
    client.wait_for(lambda: len(states) > n, TIMEOUT, 'the reset on /pam/assist')
    assert states[-1].samples == 0 and np.all(np.array(states[-1].level) == 1.0)
