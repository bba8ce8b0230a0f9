"""The safety node in its own process, driven in lockstep by a stand-in for the rest of the graph.

The stand-in publishes /clock and the four watched streams for step k, then waits for the safety
heartbeat of step k before it publishes k+1 (so the node sees sim time advance exactly as in a
lockstep graph); its plant follows /pam/vent and offers /plant/reset_vent.
"""
from __future__ import annotations

import re
import threading
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from pam_pogo_msgs.msg import (ControllerStatus, CylinderStates, GaitPhase, Heartbeat,
                               KinematicState, SafetyStatus, VentCommand)
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger

from pam_pogo_common import qos
from pam_pogo_common.launcher import load_graph
from pam_pogo_core import topics
from rostest_helpers import (TRANSITIONS, TestClient, bring_up_feeding,
                             refuses_bad_startup_parameter, set_params, wait_matched)

pytestmark = pytest.mark.graph   # node processes over DDS (not in make test-quick)

DT = 0.002
WAIT = 30.0         # generous wall-clock timeouts: the machine is shared


def _stamp(t: float, msg) -> None:
    ns = int(round(t * 1e9))
    msg.sec, msg.nanosec = divmod(ns, 1_000_000_000)


class StandIn:
    """Plant + kinematics + controller + replay, reduced to what the safety node watches."""

    def __init__(self, client: TestClient, *, realtime: bool = False) -> None:
        n = client.node
        self.client = client
        self.realtime = realtime
        self.cond = threading.Condition()
        self.k = 0
        self.silent: set[str] = set()
        self.length = np.full(10, 0.60)
        self.length[6:] = 0.40
        self.pressure = np.full(10, 2.0e5)
        self.position = np.zeros(9)
        self.velocity = np.zeros(9)
        self.force_error = np.zeros(10)
        self.vented = True
        self.heartbeats: list[int] = []
        self.vents: list[tuple[float, VentCommand]] = []
        self.statuses: list[SafetyStatus] = []
        self.diagnostics: list[DiagnosticArray] = []
        self.reset_vent_calls = 0
        self.pub = {
            'clock': n.create_publisher(Clock, topics.CLOCK, qos.LOOP),
            'cylinder_states': n.create_publisher(CylinderStates, topics.CYLINDER_STATES, qos.LOOP),
            'kinematic_state': n.create_publisher(KinematicState, topics.KINEMATIC_STATE, qos.LOOP),
            'controller_status': n.create_publisher(ControllerStatus, topics.CONTROLLER_STATUS,
                                                    qos.LOOP),
            'gait_phase': n.create_publisher(GaitPhase, topics.GAIT_PHASE, qos.LOOP),
        }
        self.endpoints = [
            *(p for name, p in self.pub.items() if not (realtime and name == 'clock')),
            n.create_subscription(Heartbeat, topics.SAFETY_HEARTBEAT, self._on_heartbeat,
                                  qos.LOOP),
            n.create_subscription(VentCommand, topics.VENT, self._on_vent, TRANSITIONS),
            n.create_subscription(SafetyStatus, topics.SAFETY_STATUS, self._on_status,
                                  TRANSITIONS)]
        n.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self.diagnostics.append,
                              qos.EVENTS)
        n.create_service(Trigger, topics.PLANT_RESET_VENT, self._on_reset_vent)

    # -- callbacks (spin thread) --
    def _on_heartbeat(self, msg: Heartbeat) -> None:
        with self.cond:
            self.heartbeats.append(msg.step)
            self.cond.notify_all()

    def _on_vent(self, msg: VentCommand) -> None:
        with self.cond:
            self.vents.append((time.monotonic(), msg))
            if msg.vent:
                self.vented = True
            self.cond.notify_all()

    def _on_status(self, msg: SafetyStatus) -> None:
        with self.cond:
            self.statuses.append(msg)
            self.cond.notify_all()

    def _on_reset_vent(self, request, response):
        self.reset_vent_calls += 1
        self.vented = False
        response.success = True
        response.message = 'stand-in plant re-armed'
        return response

    # -- helpers (test thread) --
    def bring_up(self, graph) -> None:
        """Configure the node, match this stand-in to it, and activate it while the sample of
        the current step is re-published (as a lockstep plant does until the loop closes):
        the streams it needs to activate, all but the controller's (which comes up later)."""
        graph.configure()
        wait_matched(self.client, self.endpoints)
        silent = self.silent
        self.silent = silent | {'controller_status'}

        def feed() -> None:
            if self.realtime:
                self.k = int(time.time() / DT)
            self.step(1, wait_heartbeat=False)
            self.k -= 1
        try:
            bring_up_feeding(graph, feed, configure=False)
        finally:
            self.silent = silent
        self.wait_until(lambda: self.status is not None, 'the latched safety status')

    @property
    def status(self) -> SafetyStatus | None:
        return self.statuses[-1] if self.statuses else None

    @property
    def armed(self) -> bool:
        return self.status is not None and self.status.state == SafetyStatus.STATE_ARMED

    def wait_until(self, predicate, what: str, timeout: float = WAIT):
        deadline = time.monotonic() + timeout
        with self.cond:
            while not predicate():
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f'timed out after {timeout} s waiting for {what}')
                self.cond.wait(min(left, 0.1))

    def wait_vent_after(self, t: float, timeout: float = WAIT) -> VentCommand:
        """The first vent command stamped at or after ``t`` [s]. The status and the vent are
        separate topics: seeing VENTED does not mean the vent has arrived yet."""
        def found():
            return next((m for _, m in self.vents
                         if m.vent and m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
                         >= t - 1e-6), None)
        self.wait_until(lambda: found() is not None, f'a vent command stamped >= {t:.3f} s',
                        timeout)
        with self.cond:
            return found()

    def step(self, n: int = 1, *, wait_heartbeat: bool = True) -> None:
        for _ in range(n):
            k, t = self.k, self.k * DT
            if not self.realtime:
                clock = Clock()
                _stamp(t, clock.clock)
                self.pub['clock'].publish(clock)
            if 'cylinder_states' not in self.silent:
                m = CylinderStates()
                _stamp(t, m.header.stamp)
                m.step = k
                m.length_m = self.length
                m.pressure_a_pa = self.pressure
                m.pressure_b_pa = self.pressure
                m.supply_pressure_pa = 401325.0
                m.vented = self.vented
                self.pub['cylinder_states'].publish(m)
            if 'kinematic_state' not in self.silent:
                m = KinematicState()
                _stamp(t, m.header.stamp)
                m.step = k
                m.position = self.position
                m.velocity = self.velocity
                m.redundancy_residual_m = 1e-4
                m.redundancy_ok = True
                m.valid = True
                self.pub['kinematic_state'].publish(m)
            if 'controller_status' not in self.silent:
                m = ControllerStatus()
                _stamp(t, m.header.stamp)
                m.step = k
                m.mode = 'backdrive' if self.armed else 'safe'
                m.force_error_n = self.force_error
                self.pub['controller_status'].publish(m)
            if 'gait_phase' not in self.silent:
                m = GaitPhase()
                _stamp(t, m.header.stamp)
                m.step = k
                m.replaying = False
                self.pub['gait_phase'].publish(m)
            if wait_heartbeat and 'cylinder_states' not in self.silent:
                self.wait_until(lambda: self.heartbeats and self.heartbeats[-1] >= k,
                                f'safety heartbeat of step {k}')
            self.k += 1

    def reset(self, timeout: float = WAIT) -> Trigger.Response:
        return self.client.call(Trigger, topics.SAFETY_RESET, Trigger.Request(), timeout)

    def arm(self) -> None:
        res = self.reset()
        assert res.success, res.message
        self.wait_until(lambda: self.armed, 'status ARMED')
        self.step(3)
        assert not self.vented


def quiet_domain(domain: int, monkeypatch: pytest.MonkeyPatch | None = None,
                 tries: int = 10) -> int:
    """``domain`` if no other ROS node is on it, else the next quiet one from conftest's
    allocator (set in the environment through ``monkeypatch``).

    Concurrent test runs on this machine draw from the same 100 domains; a foreign graph on
    ours feeds the safety node samples of another sim time. The probe waits a discovery
    period (localhost) for any participant.
    """
    import rclpy
    from rclpy.context import Context

    from conftest import _next_domain
    for _ in range(tries):
        ctx = Context()
        rclpy.init(context=ctx, domain_id=domain)
        try:
            probe = rclpy.create_node('safety_domain_probe', context=ctx)
            time.sleep(1.0)
            others = [n for n, _ in probe.get_node_names_and_namespaces()
                      if n != 'safety_domain_probe']
            probe.destroy_node()
        finally:
            rclpy.try_shutdown(context=ctx)
        if not others:
            if monkeypatch is not None:
                monkeypatch.setenv('ROS_DOMAIN_ID', str(domain))
            return domain
        print(f'\nROS domain {domain} is in use by {others[:5]}; trying another')
        domain = _next_domain()
    raise RuntimeError('no quiet ROS domain found')


@pytest.fixture
def safety(domain_id, tmp_path, monkeypatch):
    domain_id = quiet_domain(domain_id, monkeypatch)
    graph = load_graph('graph.yaml', domain_id=domain_id, only=['safety'], log_dir=tmp_path)
    graph.start()
    with TestClient('safety_stand_in', domain_id=domain_id) as client:
        stand_in = StandIn(client)
        stand_in.bring_up(graph)
        try:
            yield graph, stand_in
        finally:
            tail = graph.log_tail('safety', 30)
            assert not graph.poll(), f'safety node died:\n{tail}'
            codes = graph.stop(timeout=5.0)
            assert_clean_exit(graph, codes)


# rclpy's executor can raise while SIGINT tears the context down under it (a wait set on a
# context already shut down, or a message taken from a subscription being destroyed). That is
# run_node's (pam_pogo_common.node_main) to absorb; reported. Until then such an exit is not
# counted against the safety node; any other non-zero exit is.
_SHUTDOWN_RACES = ('the given context is not valid', 'Unable to convert call argument')


def assert_clean_exit(graph, codes: dict) -> None:
    for name, rc in codes.items():
        if rc == 0:
            continue
        log = graph.log_tail(name, 40)
        assert rc == 1 and any(r in log for r in _SHUTDOWN_RACES), \
            f'{name} exited with {rc}:\n{log}'


def _set_param(client: TestClient, name: str, value: float):
    return set_params(client, 'safety', **{name: value})[0]


def test_starts_vented_arms_only_with_every_stream_and_heartbeats_each_sample(safety):
    graph, s = safety
    s.wait_until(lambda: s.status is not None and s.vents, 'latched status and vent')
    assert s.status.state == SafetyStatus.STATE_VENTED and s.status.fault_active
    assert s.vents[-1][1].vent and s.vents[-1][1].reason == 'start-up'
    # Active, it has heard the streams it waited for, not yet the controller's.
    res = s.reset()
    assert not res.success and 'no controller_status received yet' in res.message
    assert 'cylinder_states' not in res.message
    # Every stream but the replay's, longer than its watchdog timeout: still refused, naming it.
    s.silent = {'gait_phase'}
    s.step(15)
    res = s.reset()
    assert not res.success and 'gait_phase' in res.message
    assert 'kinematic_state' not in res.message
    s.silent = set()
    s.step(5)
    s.arm()
    assert s.reset_vent_calls == 1
    s.wait_until(lambda: not s.vents[-1][1].vent, 'the vent released')
    assert s.vents[-1][1].reason == 'reset'
    assert s.status.fault_name == '' and not s.status.fault_active
    first = len(s.heartbeats)
    s.step(50)
    assert s.heartbeats[first:] == list(range(s.k - 50, s.k))   # one per sample, in order
    assert s.reset().message == 'already armed'


def test_in_loop_fault_vents_in_the_same_sample_and_latches(safety):
    graph, s = safety
    s.step(5)
    s.arm()
    n_vents = len(s.vents)
    s.position[3] = 0.75                                 # rotation past +40 deg
    onset_k = s.k
    t_sent = time.monotonic()
    s.step(1)                                            # first bad sample: window not yet over
    s.step(2)                                            # 4 ms window: trips on sample onset+2
    s.wait_until(lambda: len(s.vents) > n_vents, 'vent command')
    t_vent, vent = s.vents[-1]
    assert vent.vent and vent.reason == 'rotation_limit'
    detected_t = vent.header.stamp.sec + vent.header.stamp.nanosec * 1e-9
    assert detected_t == pytest.approx((onset_k + 2) * DT)
    s.wait_until(lambda: s.status.state == SafetyStatus.STATE_VENTED, 'status VENTED')
    st = s.status
    assert (st.fault_name, st.fault_value, st.fault_threshold) == ('rotation_limit', 0.75, 0.6981)
    assert st.fault_stamp.sec + st.fault_stamp.nanosec * 1e-9 == pytest.approx(onset_k * DT)
    assert st.fault_active and 'rotation_limit' in st.message
    print(f'\nsafety node: rotation fault sample -> vent received {1e3 * (t_vent - t_sent):.1f} ms '
          'wall (3 lockstep samples incl. the 4 ms window)')
    res = s.reset()
    assert not res.success and 'rotation_limit' in res.message
    s.position[3] = 0.1
    s.step(3)
    res = s.reset()
    assert not res.success and 'a reset needs 0.200 s clear' in res.message   # hold-off
    s.step(100)
    assert s.status.state == SafetyStatus.STATE_VENTED  # latched after the condition cleared
    s.arm()
    assert s.reset_vent_calls == 2


@pytest.mark.parametrize('switch', ['operator_vent', 'patient_vent'])
def test_manual_switch_vents_at_once(safety, switch):
    graph, s = safety
    s.step(5)
    s.arm()
    n_vents = len(s.vents)
    res = s.client.call(Trigger, f'/safety/{switch}', Trigger.Request(), WAIT)
    assert res.success
    s.wait_until(lambda: len(s.vents) > n_vents and s.status.fault_name == switch,
                 'vent and status')
    assert s.vents[-1][1].vent and s.vents[-1][1].reason == switch
    assert s.status.state == SafetyStatus.STATE_VENTED
    s.step(3)
    assert s.vented and s.status.state == SafetyStatus.STATE_VENTED
    # Pressed again without sim time advancing: a distinct command (a newer stamp), so a
    # plant that drops repeated commands still sees it.
    before = s.vents[-1][1].header.stamp
    assert s.client.call(Trigger, f'/safety/{switch}', Trigger.Request(), WAIT).success
    s.wait_until(lambda: len(s.vents) > n_vents + 1, 'second vent')
    after = s.vents[-1][1].header.stamp
    assert (after.sec, after.nanosec) > (before.sec, before.nanosec)
    s.arm()


def test_watchdogs_in_sim_time_controller_and_plant_streams(safety):
    graph, s = safety
    s.step(5)
    s.arm()
    # The controller stops: the in-loop watchdog trips 20 ms of sim time after its last status.
    last = s.k - 1
    s.silent = {'controller_status'}
    s.step(15)
    s.wait_until(lambda: s.status.state == SafetyStatus.STATE_VENTED, 'watchdog vent')
    st = s.status
    assert st.fault_name == 'watchdog_controller_status'
    onset = st.fault_stamp.sec + st.fault_stamp.nanosec * 1e-9
    assert onset == pytest.approx(last * DT)
    vent = s.wait_vent_after(onset)
    latency = vent.header.stamp.sec + vent.header.stamp.nanosec * 1e-9 - onset
    assert latency == pytest.approx(0.020)
    print(f'\nsafety node: controller_status stopped -> vent after {1e3 * latency:.1f} ms sim time')
    res = s.reset()
    assert not res.success and 'controller_status stale' in res.message
    s.silent = set()
    s.step(2)
    s.arm()
    # The plant's own stream stops while /clock runs on: the node-clock timer catches it.
    last = s.k - 1
    s.silent = {'cylinder_states'}
    # /clock runs on to exactly the tick at which the 20 ms timeout is reached and stays there
    # (re-published, as a plant does while it waits): the node's time source keeps only the
    # newest /clock (depth 1, best effort), so a node that missed the ticks in between still
    # meets the timeout on the right one, never on a later one.
    for _ in range(10):
        s.step(1, wait_heartbeat=False)
    tick = Clock()
    _stamp((s.k - 1) * DT, tick.clock)
    deadline = time.monotonic() + WAIT
    while s.status.state != SafetyStatus.STATE_VENTED and time.monotonic() < deadline:
        s.pub['clock'].publish(tick)
        time.sleep(0.05)
    s.wait_until(lambda: s.status.state == SafetyStatus.STATE_VENTED, 'plant watchdog vent')
    assert s.status.fault_name == 'watchdog_cylinder_states'
    vent = s.wait_vent_after(last * DT)
    latency = vent.header.stamp.sec + vent.header.stamp.nanosec * 1e-9 - last * DT
    assert latency == pytest.approx(0.020)             # on the /clock tick that reaches it
    print(f'safety node: cylinder_states stopped -> vent after {1e3 * latency:.1f} ms sim time')


def test_parameters_are_validated_on_set_and_diagnostics_list_every_monitor(safety):
    graph, s = safety
    s.step(5)
    s.arm()
    bad = _set_param(s.client, 'rotation_limit_rad', 1.2)
    assert not bad.successful and 'mechanical hard stop' in bad.reason
    good = _set_param(s.client, 'rotation_limit_rad', 0.3)
    assert good.successful, good.reason
    s.diagnostics.clear()
    s.position[3] = 0.35
    s.position[4] = 0.9 * 0.2618          # obliquity at 90 % of its limit: warned, not vented
    s.step(4)
    s.wait_until(lambda: s.status.fault_name == 'rotation_limit', 'the new limit to trip')
    assert s.status.fault_threshold == pytest.approx(0.3)

    def obliquity_warnings():
        return [st for arr in list(s.diagnostics) for st in arr.status
                if st.name == 'safety: obliquity_limit' and st.level == DiagnosticStatus.WARN]
    s.wait_until(lambda: obliquity_warnings(), 'the obliquity warning', timeout=WAIT)
    assert re.search(r'\|obliquity\| reached 0\.236 rad, 90 % of the 0\.2618 rad limit',
                     obliquity_warnings()[0].message), obliquity_warnings()[0].message
    s.diagnostics.clear()
    s.wait_until(lambda: len(s.diagnostics) >= 1, 'diagnostics', timeout=WAIT)
    arr = s.diagnostics[-1]
    names = {st.name: st for st in arr.status}
    for expected in ('safety: state', 'safety: watchdog_controller_status',
                     'safety: nonfinite_cylinder_states', 'safety: kinematics_redundancy',
                     'safety: pelvis_overspeed', 'safety: force_tracking',
                     'safety: rotation_limit', 'safety: chamber_pressure',
                     'safety: operator_vent', 'safety: patient_vent'):
        assert expected in names, expected
    assert names['safety: rotation_limit'].level == DiagnosticStatus.ERROR
    assert names['safety: obliquity_limit'].level == DiagnosticStatus.OK
    assert names['safety: state'].level == DiagnosticStatus.ERROR
    values = {kv.key: kv.value for kv in names['safety: rotation_limit'].values}
    assert values['threshold'] == '0.3' and values['latched'] == 'True'


def test_bad_startup_parameter_refuses_to_start(domain_id, tmp_path):
    refuses_bad_startup_parameter(domain_id, tmp_path, 'safety',
                                  {'chamber_pressure_max_pa': 300000.0},
                                  'chamber_pressure_max_pa')


def test_realtime_wall_clock_watchdog(domain_id, tmp_path, monkeypatch):
    """Realtime: no /clock; a wall-clock timer catches every stream stopping at once.

    The watchdog runs at its largest allowed timeout here (0.1 s; the config's is 20 ms): these
    VMs lose the CPU for up to 100 ms, and a Python publisher that loses it leaves a gap the
    watchdog rightly calls a fault. Under test is that the wall timer names the last sign of
    life and vents no earlier than the timeout; how fast it vents at 20 ms is a benchmark figure
    (``safety.node_fault_to_vent_*``, bench/bench_safety.py), not a unit test's. A run in which
    the publisher itself stalled past the timeout before the stop is the node working as
    specified on a gap the test did not mean to make; it is repeated, and printed.
    """
    timeout_s = 0.1
    domain_id = quiet_domain(domain_id, monkeypatch)
    graph = load_graph('graph.yaml', domain_id=domain_id, only=['safety'], log_dir=tmp_path,
                       time_mode='realtime',
                       params={'safety': {'watchdog_timeout_s': [timeout_s] * 4}})
    graph.start()
    try:
        with TestClient('safety_stand_in_rt', domain_id=domain_id) as client:
            s = StandIn(client, realtime=True)
            s.bring_up(graph)
            running = threading.Event()
            last_stamp = [0.0]

            def publish_at_500_hz() -> None:
                while running.is_set():
                    t = time.time()
                    s.k = int(t / DT)        # stamps in system time, the node's clock
                    s.step(1, wait_heartbeat=False)
                    last_stamp[0] = s.k * DT
                    time.sleep(DT)

            for attempt in range(5):
                running.set()
                pump = threading.Thread(target=publish_at_500_hz, daemon=True)
                pump.start()
                try:
                    for _ in range(20):
                        n = len(s.statuses)
                        res = s.reset()
                        if res.success:
                            break
                        time.sleep(0.2)
                    assert res.success, res.message
                    s.wait_until(lambda: any(st.state == SafetyStatus.STATE_ARMED
                                             for st in s.statuses[n:]), 'ARMED')
                    time.sleep(0.2)
                finally:
                    running.clear()
                    pump.join(timeout=5.0)
                stopped = last_stamp[0]
                s.wait_until(lambda: s.status.state == SafetyStatus.STATE_VENTED,
                             'wall watchdog vent')
                onset = s.status.fault_stamp.sec + s.status.fault_stamp.nanosec * 1e-9
                if onset >= stopped - 0.01:
                    break
                print(f'\nrealtime attempt {attempt}: the publisher stalled past {timeout_s} s '
                      f'and tripped {s.status.fault_name} before the stop')
            assert s.status.fault_name.startswith('watchdog_'), s.status.fault_name
            assert stopped - 0.01 <= onset <= stopped + 1e-6     # the last sign of life
            vent = s.wait_vent_after(onset)
            latency = vent.header.stamp.sec + vent.header.stamp.nanosec * 1e-9 - onset
            print(f'\nsafety node (realtime): streams stopped -> vent after {1e3 * latency:.1f} ms '
                  f'wall ({s.status.fault_name}, watchdog {timeout_s} s)')
            assert latency >= timeout_s
        assert not graph.poll()
    finally:
        codes = graph.stop(timeout=5.0)
    assert_clean_exit(graph, codes)
