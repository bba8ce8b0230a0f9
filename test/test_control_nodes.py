"""Kinematics and controller nodes in their own processes (as ``ros2 run`` starts them).

Node tests drive one node with a test client standing in for the rest of the graph; the graph
test runs the real plant, kinematics and controller processes in lockstep with a client that
plays the safety node (ARMED status, heartbeats) and the replay node (references).
"""
from __future__ import annotations

import re
import threading
import time

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from pam_pogo_msgs.msg import (ControllerStatus, CylinderStates, Heartbeat, KinematicState,
                               ReferenceState, SafetyStatus, ValveCommands)

from pam_pogo_common import qos
from pam_pogo_common.launcher import load_graph
from pam_pogo_control.kinematics_node import fill_kinematic_state
from pam_pogo_core import geometry as g, topics
from pam_pogo_core.control import TABLE_I_GAINS_P
from pam_pogo_core.timing import SAMPLE_PERIOD_S
from rostest_helpers import (TestClient, bring_up_feeding, refuses_bad_startup_parameter,
                             set_params, wait_matched)

pytestmark = pytest.mark.graph   # node processes over DDS (not in make test-quick)

DT = 0.002
WAIT = 90.0                 # generous wall-clock timeouts: the machine is shared
GEOM = g.load_geometry()


def _stamp(step: int) -> Time:
    sec, nsec = divmod(int(step) * 2_000_000, 1_000_000_000)
    return Time(sec=sec, nanosec=nsec)


def _cylinder_states(step: int, task: np.ndarray, pressure: float = 1.6e5) -> CylinderStates:
    msg = CylinderStates()
    msg.header.stamp = _stamp(step)
    msg.header.frame_id = 'pam_base'
    msg.step = step
    msg.length_m = g.cylinder_lengths(GEOM, task)
    msg.pressure_a_pa = np.full(10, pressure)
    msg.pressure_b_pa = np.full(10, pressure)
    msg.supply_pressure_pa = GEOM.supply_pressure_pa
    msg.vented = False
    return msg


class Collector:
    """Messages of one topic by step, with a condition to wait on."""

    def __init__(self, client: TestClient, msg_type, topic: str, profile=qos.LOOP) -> None:
        self.cond = threading.Condition()
        self.by_step: dict[int, list] = {}
        self.count = 0
        self.sub = client.node.create_subscription(msg_type, topic, self._on, profile)

    def _on(self, msg) -> None:
        with self.cond:
            self.by_step.setdefault(int(msg.step), []).append(msg)
            self.count += 1
            self.cond.notify_all()

    def wait(self, step: int, timeout: float = WAIT, n: int = 1):
        deadline = time.monotonic() + timeout
        with self.cond:
            while len(self.by_step.get(step, ())) < n:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f'no message for step {step} within {timeout} s')
                self.cond.wait(left)
            return self.by_step[step][n - 1]


def _wait_subscribed(client: TestClient, pub, what: str) -> None:
    client.wait_for(lambda: pub.get_subscription_count() > 0, WAIT, what)


# -- kinematics node --------------------------------------------------------------------------
# The stand-ins feed this out-of-band step while a node comes up (its activation waits for a
# sample); a test's own steps then start afresh (a step going back restarts the filters).
PRIME_STEP = 10 ** 8


@pytest.fixture
def kinematics(domain_id, tmp_path):
    graph = load_graph('graph.yaml', domain_id=domain_id, only=['kinematics'], log_dir=tmp_path)
    graph.start()
    try:
        with TestClient('kinematics_driver', domain_id=domain_id) as client:
            pub = client.node.create_publisher(CylinderStates, topics.CYLINDER_STATES, qos.LOOP)
            states = Collector(client, KinematicState, topics.KINEMATIC_STATE)
            prime = _cylinder_states(PRIME_STEP, np.array([0, 0, 0, 0, 0, 0, 0.40, 0, 0.40]))
            graph.configure()
            wait_matched(client, [pub, states.sub])
            bring_up_feeding(graph, lambda: pub.publish(prime), configure=False)
            states.wait(PRIME_STEP)
            yield client, pub, states, graph
    finally:
        assert graph.stop()['kinematics'] == 0, graph.log_tail('kinematics')


def test_kinematics_node_answers_every_sample_with_its_step_and_stamp(kinematics):
    client, pub, states, graph = kinematics
    task = np.array([0.02, -0.03, 0.01, 0.2, -0.05, 0.1, 0.40, -0.2, 0.35])
    vel = np.array([0.05, 0.1, -0.02, 0.3, 0.1, 0.5, 0.02, -0.5, -0.02])
    # Discovery: the first samples may be lost before the reader matches; wait for one.
    pub.publish(_cylinder_states(1, task))
    states.wait(1)
    # Lockstep pacing (the plant publishes k + 1 only after the loop answered k): LOOP QoS keeps
    # the last 10 samples, a free-running burst could overrun a slow reader.
    for k in range(2, 200):
        pub.publish(_cylinder_states(k, task + vel * k * DT))
        states.wait(k)
    last = states.wait(199)
    for k in range(2, 200):
        msg = states.wait(k)
        assert msg.step == k and msg.header.stamp == _stamp(k)
        assert msg.valid and msg.redundancy_ok
    np.testing.assert_allclose(last.position, task + vel * 199 * DT, atol=1e-7)
    np.testing.assert_allclose(last.velocity, vel, rtol=2e-3, atol=1e-5)
    jac = np.asarray(last.length_jacobian).reshape(10, 9)
    # (the filter delay meets a slowly changing J: a few 1e-4 m/s apart)
    np.testing.assert_allclose(jac @ vel, last.cylinder_velocity_mps, rtol=1e-2, atol=6e-4)
    assert last.header.frame_id == 'pam_base'
    # The chamber state of the sample is forwarded for the controller.
    np.testing.assert_array_equal(last.pressure_a_pa, np.full(10, 1.6e5))
    assert last.supply_pressure_pa == GEOM.supply_pressure_pa and not last.vented


def test_kinematics_node_reports_bad_input_without_nan(kinematics):
    client, pub, states, graph = kinematics
    task = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.40, 0.0, 0.40])
    pub.publish(_cylinder_states(1, task))
    good = states.wait(1)
    bad = _cylinder_states(2, task)
    lengths = np.array(bad.length_m)
    lengths[4] = np.nan
    bad.length_m = lengths
    pub.publish(bad)
    nan_out = states.wait(2)
    corrupted = _cylinder_states(3, task)
    lengths = np.array(corrupted.length_m)
    lengths[2] += 0.03                  # a lateral cylinder off by 3 cm: redundancy fails
    corrupted.length_m = lengths
    pub.publish(corrupted)
    states.wait(3)
    pub.publish(_cylinder_states(4, task))
    assert not nan_out.valid
    for field in ('position', 'velocity', 'task_force', 'cylinder_length_m',
                  'cylinder_velocity_mps', 'cylinder_force_n', 'length_jacobian'):
        assert np.all(np.isfinite(getattr(nan_out, field))), field
    np.testing.assert_array_equal(nan_out.position, good.position)
    trip = states.wait(3)
    assert trip.valid and not trip.redundancy_ok and trip.redundancy_residual_m > 1e-3
    back = states.wait(4)
    assert back.valid and back.redundancy_ok


def test_kinematics_parameters_are_validated(kinematics):
    client, pub, states, graph = kinematics
    res = set_params(client, 'kinematics', redundancy_bound_m=-1.0)
    assert not res[0].successful and 'positive' in res[0].reason
    res = set_params(client, 'kinematics', velocity_cutoff_hz=300.0)
    assert not res[0].successful and 'Nyquist' in res[0].reason
    res = set_params(client, 'kinematics', redundancy_bound_m=1e-5)
    assert res[0].successful
    # A tighter bound now fails a sample that carries a little potentiometer noise.
    task = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.40, 0.0, 0.40])
    noisy = _cylinder_states(1, task)
    lengths = np.array(noisy.length_m)
    lengths[2] += 2e-4
    noisy.length_m = lengths
    pub.publish(noisy)
    assert not states.wait(1).redundancy_ok


def test_kinematics_refuses_bad_startup_parameters(domain_id, tmp_path):
    refuses_bad_startup_parameter(domain_id, tmp_path, 'kinematics',
                                   {'velocity_filter_order': 3}, 'velocity_filter_order')


# -- controller node --------------------------------------------------------------------------
class ControllerDriver:
    """Stand-in for plant, kinematics, safety and replay around the controller process."""

    def __init__(self, client: TestClient) -> None:
        n = client.node
        self.client = client
        self.pub_kin = n.create_publisher(KinematicState, topics.KINEMATIC_STATE, qos.LOOP)
        self.pub_ref = n.create_publisher(ReferenceState, topics.REFERENCE, qos.LOOP)
        self.pub_safety = n.create_publisher(SafetyStatus, topics.SAFETY_STATUS, qos.LATCHED)
        self.valves = Collector(client, ValveCommands, topics.VALVE_COMMANDS)
        self.status = Collector(client, ControllerStatus, topics.CONTROLLER_STATUS)
        from pam_pogo_core.kinematics import KinematicsEstimator
        self.kin = KinematicsEstimator(GEOM)
        self.task = np.array([0.01, 0.0, 0.0, 0.0, 0.0, 0.1, 0.40, 0.1, 0.40])

    def bring_up(self, graph) -> None:
        """Configure the controller, match this client to it, and activate it: vented, with
        a backdrive reference and a kinematic state of an out-of-band step fed meanwhile."""
        self.arm(False)
        graph.configure()
        wait_matched(self.client, [self.pub_kin, self.pub_ref, self.pub_safety,
                                   self.valves.sub, self.status.sub])
        kin = self.sample(PRIME_STEP)

        def feed() -> None:
            self.reference(PRIME_STEP, pam=False)
            self.pub_kin.publish(kin)
        bring_up_feeding(graph, feed, configure=False)
        self.status.wait(PRIME_STEP)
        # The fed references are a stream gone quiet only after reference_timeout_s: the tests
        # start with no reference stream, as before the replay node sends any.
        time.sleep(float(REFERENCE_TIMEOUT_S) + 0.1)

    def arm(self, armed: bool = True) -> None:
        msg = SafetyStatus()
        msg.state = SafetyStatus.STATE_ARMED if armed else SafetyStatus.STATE_VENTED
        msg.message = 'test'
        self.pub_safety.publish(msg)

    def sample(self, step: int, *, task=None, vented: bool = False):
        task = self.task if task is None else task
        cyl = _cylinder_states(step, task)
        est = self.kin.update(step, cyl.length_m, cyl.pressure_a_pa, cyl.pressure_b_pa,
                              cyl.supply_pressure_pa, vented)
        return fill_kinematic_state(est, cyl.header.stamp, KinematicState())

    def reference(self, step: int, *, pam=True, pogo=False, offset=None) -> None:
        ref = ReferenceState()
        ref.header.stamp = _stamp(step)
        ref.step = step
        ref.pam_active = pam
        ref.pogo_active = pogo
        pos = self.task.copy()
        if offset is not None:
            pos += offset
        ref.position = pos
        self.pub_ref.publish(ref)


REFERENCE_TIMEOUT_S = 2.5
REFERENCE_WAIT_S = 1.5


@pytest.fixture
def controller(domain_id, tmp_path):
    # A late reference is waited for up to 1.5 s (2 s in config): the rule is under test, and on
    # a loaded machine this process can be held up for a second between the sample and its
    # reference. The stream counts as stopped after 2.5 s without a reference (longer than the
    # wait, or a reference waited for would end the stream it belongs to). The PD law applies
    # at once (no engagement fade: test_control's, and the run-time test below).
    graph = load_graph('graph.yaml', domain_id=domain_id, only=['controller'], log_dir=tmp_path,
                       params={'controller': {'reference_wait_s': REFERENCE_WAIT_S,
                                              'reference_timeout_s': REFERENCE_TIMEOUT_S,
                                              'engage_ramp_s': 0.0}})
    graph.start()
    try:
        with TestClient('controller_driver', domain_id=domain_id) as client:
            driver = ControllerDriver(client)
            driver.bring_up(graph)
            yield driver, graph
    finally:
        assert graph.stop()['controller'] == 0, graph.log_tail('controller')


def test_controller_is_safe_until_armed_then_backdrive(controller):
    drv, graph = controller
    drv.pub_kin.publish(drv.sample(1))
    status = drv.status.wait(1)
    valves = drv.valves.wait(1)
    assert status.mode == 'safe' and status.reason == 'safety not armed'
    assert valves.step == 1 and valves.header.stamp == _stamp(1)
    assert np.all(np.asarray(valves.valve_a) == 0.0) and np.all(np.asarray(valves.valve_b) == 0.0)
    drv.arm()
    drv.client.wait_for(lambda: _probe(drv, True), WAIT, 'controller to see ARMED')
    k = 10
    drv.pub_kin.publish(drv.sample(k))
    status = drv.status.wait(k)
    assert status.mode == 'backdrive' and not status.reference_used
    np.testing.assert_allclose(status.task_force_desired, [0, 0, 60.0, 0, 0, 0, 0, 0, 0])
    # The same step again (plant re-publishing): the same answer again.
    drv.pub_kin.publish(drv.sample(k))
    again = drv.valves.wait(k, n=2)
    np.testing.assert_array_equal(again.valve_a, drv.valves.wait(k).valve_a)
    # The plant's relief valves open: safe at once.
    drv.pub_kin.publish(drv.sample(11, vented=True))
    st = drv.status.wait(11)
    assert st.mode == 'safe' and st.reason == 'plant vented'
    # Vented again: safe at once.
    drv.arm(False)
    drv.client.wait_for(lambda: _probe(drv, False), WAIT, 'controller to see VENTED')


def _probe(drv: ControllerDriver, armed: bool) -> bool:
    """Feed one fresh sample; true once its answer shows the latched safety state arrived."""
    _probe.step += 1
    drv.pub_kin.publish(drv.sample(_probe.step))
    try:
        safe = drv.status.wait(_probe.step, timeout=2.0).mode == 'safe'
    except TimeoutError:
        return False
    return safe != armed


_probe.step = 100_000


def test_controller_follows_references_and_waits_for_the_late_one(controller):
    drv, graph = controller
    drv.arm()
    drv.client.wait_for(lambda: _probe(drv, True), WAIT, 'controller to see ARMED')
    base = 20000
    off = np.array([0.01, 0, 0, 0, 0, 0, 0, 0, 0])
    # Reference for step base arrives first: used as is.
    drv.reference(base, offset=off)
    time.sleep(0.2)
    drv.pub_kin.publish(drv.sample(base))
    st = drv.status.wait(base)
    assert st.mode == 'position' and st.reference_used and st.reference_step == base
    assert st.task_force_desired[0] == pytest.approx(0.01 * TABLE_I_GAINS_P[0], rel=1e-6)
    # The state arrives before its reference (replay late): the answer waits for it.
    drv.pub_kin.publish(drv.sample(base + 1))
    time.sleep(0.05)
    drv.reference(base + 1, offset=2 * off)
    st = drv.status.wait(base + 1)
    assert st.reference_step == base + 1
    assert st.task_force_desired[0] == pytest.approx(0.02 * TABLE_I_GAINS_P[0], rel=1e-6)
    # Reference never comes: after reference_wait_s the newest one is used.
    drv.pub_kin.publish(drv.sample(base + 2))
    st = drv.status.wait(base + 2)
    assert st.reference_used and st.reference_step == base + 1
    # POGO-only references control the POGO axes only.
    drv.reference(base + 3, pam=False, pogo=True, offset=np.r_[0.01, np.zeros(4), 0.1, 0, 0, 0])
    time.sleep(0.2)
    drv.pub_kin.publish(drv.sample(base + 3))
    st = drv.status.wait(base + 3)
    assert st.reason == 'position: POGO'
    assert st.task_force_desired[0] == 0.0 and st.task_force_desired[5] > 0
    # The stream stops: after reference_timeout_s, backdrive without waiting.
    time.sleep(REFERENCE_TIMEOUT_S + 0.5)
    drv.pub_kin.publish(drv.sample(base + 4))
    st = drv.status.wait(base + 4)
    assert st.mode == 'backdrive' and not st.reference_used


def test_controller_parameters_validated_at_run_time(controller):
    drv, graph = controller
    client = drv.client
    bad = [({'gains_p': [1.0] * 8}, '9 values'), ({'gains_d': [-1.0] + [1.0] * 8}, 'non-negative'),
           ({'weight_compensation_n': -3.0}, '[0.0, 300.0]'),
           ({'friction_compensation': 1.2}, '[0.0, 1.0]'),
           ({'engage_ramp_s': -0.5}, '[0.0, 10.0]'),
           # (the fixture waits 1.5 s for a late reference)
           ({'reference_timeout_s': 1.0}, 'must be longer than the wait for a late reference'),
           ({'reference_wait_s': 3.0}, 'must be longer than the wait for a late reference')]
    for values, reason in bad:
        res = set_params(client, 'controller', **values)
        assert not res[0].successful and reason in res[0].reason, (values, res[0].reason)
    # An engagement fade of two steps: 0, smoothstep(1/2) = 1/2, then the full 10 N.
    res = set_params(client, 'controller', gains_p=[1000.0] * 9, weight_compensation_n=45.0,
                     engage_ramp_s=2 * SAMPLE_PERIOD_S)
    assert res[0].successful
    drv.arm()
    client.wait_for(lambda: _probe(drv, True), WAIT, 'controller to see ARMED')
    k = 30000
    for i, expected in enumerate((0.0, 5.0, 10.0)):
        drv.reference(k + i, offset=np.r_[0.01, np.zeros(8)])
        time.sleep(0.2)
        drv.pub_kin.publish(drv.sample(k + i))
        st = drv.status.wait(k + i)
        assert st.reference_step == k + i
        assert st.task_force_desired[0] == pytest.approx(expected, rel=1e-6, abs=1e-9)
        assert st.task_force_desired[2] == pytest.approx(45.0, rel=1e-6)


def test_controller_refuses_bad_startup_parameters(domain_id, tmp_path):
    refuses_bad_startup_parameter(domain_id, tmp_path, 'controller', {'gains_p': [1.0, 2.0]},
                                   'gains_p')


# -- the lockstep loop: real plant, kinematics and controller processes ------------------------
class SafetyAndReplayStandIn:
    """Plays the safety node (heartbeat per sample, ARMED, plant reset) and the replay node
    (``reference(k + 1)`` published on kinematic state k)."""

    def __init__(self, client: TestClient, reference) -> None:
        n = client.node
        self.client = client
        self.reference = reference          # callable(step) -> ReferenceState or None
        self.hb_pub = n.create_publisher(Heartbeat, topics.SAFETY_HEARTBEAT, qos.LOOP)
        self.safety_pub = n.create_publisher(SafetyStatus, topics.SAFETY_STATUS, qos.LATCHED)
        self.ref_pub = n.create_publisher(ReferenceState, topics.REFERENCE, qos.LOOP)
        self.endpoints = [self.hb_pub, self.safety_pub, self.ref_pub]
        self.cond = threading.Condition()
        self.last_sample = -1
        self.position: dict[int, np.ndarray] = {}
        self.status: dict[int, ControllerStatus] = {}
        self._hb = Heartbeat()
        self._hb.node = '/safety'
        self.endpoints += [
            n.create_subscription(CylinderStates, topics.CYLINDER_STATES, self._on_sample,
                                  qos.LOOP),
            n.create_subscription(KinematicState, topics.KINEMATIC_STATE, self._on_kin,
                                  qos.LOOP),
            n.create_subscription(ControllerStatus, topics.CONTROLLER_STATUS, self._on_status,
                                  qos.LOOP)]

    def _on_sample(self, msg: CylinderStates) -> None:
        # last_sample first: the plant steps past k only on heartbeat k, so it is never more
        # than one step ahead of what last_sample says.
        with self.cond:
            self.last_sample = max(self.last_sample, int(msg.step))
            self.cond.notify_all()
        self._hb.header.stamp = msg.header.stamp
        self._hb.step = msg.step
        self.hb_pub.publish(self._hb)

    def _on_kin(self, msg: KinematicState) -> None:
        ref = self.reference(int(msg.step) + 1)
        if ref is not None:
            self.ref_pub.publish(ref)
        with self.cond:
            self.position[int(msg.step)] = np.asarray(msg.position).copy()
            self.cond.notify_all()

    def _on_status(self, msg: ControllerStatus) -> None:
        with self.cond:
            self.status[int(msg.step)] = msg
            self.cond.notify_all()

    def publish_armed(self) -> None:
        status = SafetyStatus()
        status.state = SafetyStatus.STATE_ARMED
        self.safety_pub.publish(status)

    def arm(self) -> None:
        """Re-arm the plant (heartbeat, then /plant/reset_vent) while it holds sample 0."""
        from std_srvs.srv import Trigger
        self.client.wait_for(lambda: self.last_sample >= 0, WAIT, 'the plant to publish')
        # The plant refuses a reset until a heartbeat has reached it: send one for its sample
        # and retry, as an operator would.

        def reset() -> bool:
            self._hb.step = self.last_sample
            self.hb_pub.publish(self._hb)
            time.sleep(0.05)
            return self.client.call(Trigger, topics.PLANT_RESET_VENT, Trigger.Request(),
                                    timeout=WAIT).success
        self.client.wait_for(reset, WAIT, 'the plant to accept the reset')

    def wait_step(self, step: int, timeout: float) -> None:
        """Until the plant's sample ``step`` and the kinematic state and controller status of
        step - 1 are in (they come on other topics: under load the next sample can be here
        before them)."""
        deadline = time.monotonic() + timeout
        with self.cond:
            while (self.last_sample < step or (step - 1) not in self.status
                   or (step - 1) not in self.position):
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f'step {step}: plant at sample {self.last_sample}, status and '
                                       f'kinematic state of step {step - 1} in: '
                                       f'{(step - 1) in self.status}, {(step - 1) in self.position}')
                self.cond.wait(min(left, 1.0))


def _plant_stop_line(graph) -> str:
    lines = [ln for ln in graph.log_tail('plant', 50).splitlines() if 'stopped at step' in ln]
    assert lines, graph.log_tail('plant', 50)
    return lines[-1]


def _backdrive_reference(step: int) -> ReferenceState:
    """What the replay node sends while not replaying: an inactive reference every step."""
    ref = ReferenceState()
    ref.header.stamp = _stamp(step)
    ref.step = step
    return ref


def _run_loop(domain_id, tmp_path, *, steps: int, reference=None, controller=None):
    """Plant, kinematics and controller in lockstep, armed from step 0.

    Brought up in the graph's order with this client as the safety and replay nodes (ARMED
    status latched before anything is configured, a reference for k + 1 on every kinematic
    state k): the plant and the kinematics are activated, the plant is armed (heartbeat,
    reset) while it holds sample 0, and the controller, activated last, closes the loop, so
    every run starts the same. ``deadman_timeout_s`` of 2 steps: the plant also waits for this
    client's heartbeat whenever the client falls 2 samples behind, so the client's readers
    (LOOP QoS, depth 10) never overflow and it sees every step.
    """
    graph = load_graph('graph.yaml', domain_id=domain_id,
                       only=['plant', 'kinematics', 'controller'], log_dir=tmp_path,
                       params={'plant': {'subject_file': 'subjects/UNI1.yaml', 'seed': 3,
                                         'lockstep_timeout_s': 3.0, 'deadman_timeout_s': 0.004},
                               'controller': controller or {}})
    graph.start()
    try:
        with TestClient('safety_replay_stand_in', domain_id=domain_id) as client:
            stand_in = SafetyAndReplayStandIn(client, reference or _backdrive_reference)
            stand_in.publish_armed()
            graph.configure()
            wait_matched(client, stand_in.endpoints)
            graph.activate(['plant', 'kinematics'])
            stand_in.arm()
            assert stand_in.last_sample == 0
            t0 = time.monotonic()
            graph.activate(['controller'])
            stand_in.wait_step(steps, timeout=steps * 0.1 + WAIT)
            rate = steps / (time.monotonic() - t0)
            with stand_in.cond:
                status, position = dict(stand_in.status), dict(stand_in.position)
    finally:
        codes = graph.stop()
        for name, code in codes.items():
            assert code == 0, (name, graph.log_tail(name))
    return status, position, rate, _plant_stop_line(graph)


def test_lockstep_loop_answers_every_step_and_backdrives(domain_id, tmp_path):
    steps = 700
    status, position, rate, plant_line = _run_loop(domain_id, tmp_path, steps=steps)
    print(f'lockstep plant + kinematics + controller: {rate:.0f} steps/s; {plant_line}')
    # The plant took every step with the controller's command for it: none missed. Stale ones
    # only answer the re-publishes of sample 0 while the plant waited for its first command
    # (each copy is answered; the plant takes the first).
    counts = {name: int(n) for n, name in re.findall(
        r' (\d+) (missed|stale|non-finite commands|re-publishes)', plant_line)}
    assert counts['missed'] == 0 and counts['non-finite commands'] == 0, plant_line
    assert counts['stale'] <= counts['re-publishes'], plant_line
    assert '0 dead-man' in plant_line
    seen = sorted(k for k in status if k <= steps)
    assert seen == list(range(seen[0], seen[-1] + 1)) and seen[0] == 0
    # Sample 0 was taken before the reset (it says vented): safe; from step 1 on, backdrive.
    assert status[0].mode == 'safe' and status[0].reason == 'plant vented'
    assert {status[k].mode for k in seen[1:]} == {'backdrive'}
    late = [status[k] for k in seen[250:]]
    # Zero-force tracking (plus friction and weight compensation) while the walker walks.
    err = np.array([s.force_error_n for s in late])
    assert np.percentile(np.abs(err[:, :6]), 95) < 15.0, np.percentile(np.abs(err), 95, axis=0)
    np.testing.assert_allclose([s.task_force_desired[2] for s in late], 60.0)
    y = np.array([position[k][1] for k in sorted(position)])
    assert y.max() - y.min() > 0.01


def test_lockstep_loop_is_deterministic_with_late_references(domain_id, tmp_path):
    """Two runs with the reference published one step ahead (as the replay node does) give the
    same forces step by step, whatever the machine's load: state k always uses reference k.

    Like the replay node, the stand-in publishes a reference every step, inactive (backdrive)
    before step 50 and position control from step 50 on. The bounded wait is the shipped 2 s
    (under the plant's 3 s lockstep timeout): this test's Python stand-in for the replay node
    may stall for a second on a loaded machine, and the rule, not the bound, is under test.
    """
    def reference(step: int):
        ref = ReferenceState()
        ref.header.stamp = _stamp(step)
        ref.step = step
        ref.pam_active = step >= 50
        w = 2 * np.pi * 0.8
        ref.position = np.r_[0.0, 0.01 * np.sin(w * step * DT), np.zeros(7)]
        ref.velocity = np.r_[0.0, 0.01 * w * np.cos(w * step * DT), np.zeros(7)]
        return ref
    steps = 500
    runs = [_run_loop(domain_id, tmp_path / f'run{i}', steps=steps, reference=reference,
                      controller={'reference_wait_s': 2.0, 'reference_timeout_s': 10.0})
            for i in range(2)]
    (s0, p0, _, line0), (s1, p1, _, line1) = runs
    assert ' 0 missed, ' in line0 and ' 0 missed, ' in line1
    # Sample 0 predates the reset (safe); backdrive; then position control on reference k for
    # every state k (the replay publishes ref k + 1 on state k).
    assert s0[0].mode == 'safe'
    assert {s0[k].mode for k in range(1, 50)} == {'backdrive'}
    pos = [k for k in range(1, steps) if s0[k].mode == 'position']
    assert pos == list(range(50, steps))
    wrong = [(k, s0[k].reference_step) for k in pos
             if not (s0[k].reference_used and s0[k].reference_step == k)]
    assert not wrong, wrong[:10]
    for k in range(steps):
        np.testing.assert_array_equal(s0[k].force_desired_n, s1[k].force_desired_n)
        np.testing.assert_array_equal(s0[k].force_measured_n, s1[k].force_measured_n)


def test_inactive_controller_sends_nothing_and_the_plant_closes_its_valves(domain_id, tmp_path):
    """The controller deactivated while the loop runs armed: no valve command at all from it,
    and the lockstep plant steps on its timeout with the valves closed (as with a dead
    controller); activated again, the loop runs through it again."""
    k0 = 300
    graph = load_graph('graph.yaml', domain_id=domain_id,
                       only=['plant', 'kinematics', 'controller'], log_dir=tmp_path,
                       params={'plant': {'subject_file': 'subjects/UNI1.yaml', 'seed': 3,
                                         'lockstep_timeout_s': 0.1, 'hold_at_step': k0}})
    graph.start()
    try:
        with TestClient('inactive_controller', domain_id=domain_id) as client:
            stand_in = SafetyAndReplayStandIn(client, _backdrive_reference)
            valves = Collector(client, ValveCommands, topics.VALVE_COMMANDS)
            stand_in.publish_armed()
            graph.configure()
            wait_matched(client, stand_in.endpoints + [valves.sub])
            graph.activate(['plant', 'kinematics'])
            stand_in.arm()
            graph.activate(['controller'])
            # Deactivated while the plant is held at step k0 (hold_at_step, set at start: no
            # timeouts), so no sample after k0 exists before the controller is inactive,
            # however the processes are scheduled; commands for k0 and before may still be on
            # their way.
            stand_in.wait_step(k0, timeout=WAIT)
            graph.manager.change_state('controller', 'deactivate')
            sent = valves.count
            res = set_params(client, 'plant', hold_at_step=-1)[0]
            assert res.successful, res.reason
            client.wait_for(lambda: stand_in.last_sample >= k0 + 10, WAIT,
                            'the plant stepping without the controller')
            with valves.cond:
                late = sorted(k for k in valves.by_step if k > k0)
            assert not late, f'an inactive controller published valve commands for {late}'
            assert graph.manager.get_state('controller') == 'inactive'
            graph.manager.change_state('controller', 'activate')
            k1 = stand_in.last_sample
            stand_in.wait_step(k1 + 200, timeout=WAIT)
            assert valves.count > sent + 150
    finally:
        codes = graph.stop()
    assert set(codes.values()) == {0}, codes
    line = _plant_stop_line(graph)
    missed = int(line.split(': ')[1].split(' missed')[0])
    assert missed >= 10, line
    assert 'stepping with valves closed' in graph.log_tail('plant', 50)
