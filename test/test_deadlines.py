"""Realtime deadlines: the plant counts the cycles it stepped without their valve command, the
safety node vents after ``missed_cycles_max`` of them in a row (docs/SAFETY.md)."""
from __future__ import annotations

import os
import signal
import threading
import time

import pytest

# Node processes over DDS (not in make test-quick), in realtime: a second test file running beside
# it on a 2-core machine trips the deadlines before the controller is stopped (solo: make test
# runs it after the rest, alone).
pytestmark = [pytest.mark.graph, pytest.mark.solo]

NODES = ['plant', 'kinematics', 'controller', 'replay', 'safety']
WAIT = 30.0
# The test's limit: 25 cycles (50 ms). A stall of the shared machine that long during the short
# armed window before the controller is stopped is rare, and such an attempt is retried (it is
# told apart by its onset, before the stop); the shipped limit is checked in the core tests.
LIMIT_CYCLES = 25
STOP_S = 0.3


class Watcher:
    """Safety status, vents and the plant's diagnostics, as a client of the graph sees them."""

    def __init__(self, client) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from pam_pogo_msgs.msg import CylinderStates, SafetyStatus

        from pam_pogo_common import qos, topics
        self.client = client
        self.cond = threading.Condition()
        self.statuses: list = []
        self.deadlines: dict[str, int] = {}
        self.newest_t = 0.0
        self.max_run = 0
        n = client.node
        n.create_subscription(SafetyStatus, topics.SAFETY_STATUS, self._on_status, qos.LATCHED)
        n.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diag, qos.EVENTS)
        n.create_subscription(CylinderStates, topics.CYLINDER_STATES, self._on_cyl, qos.LOOP)

    def _on_status(self, m) -> None:
        with self.cond:
            self.statuses.append(m)
            self.cond.notify_all()

    def _on_diag(self, m) -> None:
        for st in m.status:
            if st.name == 'plant: loop deadlines':
                with self.cond:
                    self.deadlines = {kv.key: int(kv.value) for kv in st.values}
                    self.cond.notify_all()

    def _on_cyl(self, m) -> None:
        self.newest_t = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
        self.max_run = max(self.max_run, int(m.missed_cycles))

    @property
    def status(self):
        return self.statuses[-1] if self.statuses else None

    def wait_until(self, predicate, what: str, timeout: float = WAIT) -> None:
        deadline = time.monotonic() + timeout
        with self.cond:
            while not predicate():
                left = deadline - time.monotonic()
                assert left > 0, f'timed out waiting for {what}'
                self.cond.wait(min(left, 0.1))


@pytest.fixture(scope='module')
def realtime_graph(tmp_path_factory):
    from conftest import _next_domain
    from rostest_helpers import TestClient
    from test_safety_node import quiet_domain

    from pam_pogo_common.launcher import load_graph
    domain = quiet_domain(_next_domain())
    log_dir = tmp_path_factory.mktemp('deadlines')
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv('ROS_DOMAIN_ID', str(domain))
        mp.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        # The watchdogs widened to their longest (0.1 s) so that the deadline monitor is the one
        # that speaks: in realtime on a shared VM the plant itself stalls 20 ms now and then, and
        # the replay node (not watched here) was seen to stall 100 ms.
        # Normal scheduling (realtime_priority 0): under graph.yaml's SCHED_FIFO this graph took
        # the CPU from the test running beside it (make test runs two at a time): a lockstep
        # protocol there crawled at 4 steps/s and its plant's dead-man vented.
        params = {name: {'realtime_priority': 0} for name in NODES}
        params['safety'].update({
            'missed_cycles_max': float(LIMIT_CYCLES),
            'watched_streams': ['cylinder_states', 'kinematic_state', 'controller_status'],
            'watchdog_timeout_s': [0.1, 0.1, 0.1]})
        graph = load_graph('graph.yaml', domain_id=domain, only=NODES, log_dir=log_dir,
                           time_mode='realtime', params=params)
        graph.start()
        try:
            with TestClient('deadlines', domain_id=domain) as client:
                w = Watcher(client)
                graph.bring_up()
                w.wait_until(lambda: w.status is not None and w.deadlines.get('cycles', 0) > 0,
                             'the safety status and the plant diagnostics')
                yield graph, w
        finally:
            graph.stop(timeout=5.0)


def _arm(graph, w) -> float:
    """Arm (retrying while the streams settle); the time it was armed (the plant's clock)."""
    from std_srvs.srv import Trigger
    deadline = time.monotonic() + WAIT
    while True:
        n = len(w.statuses)
        res = w.client.call(Trigger, '/safety/reset', Trigger.Request(), WAIT)
        if res.success:
            w.wait_until(lambda: any(st.state == st.STATE_ARMED for st in w.statuses[n:]),
                         'ARMED')
            return w.newest_t
        assert time.monotonic() < deadline, f'{res.message}\n{graph.log_tail("safety", 20)}'
        time.sleep(0.1)


def test_a_controller_that_stops_answering_vents_on_missed_cycles(realtime_graph):
    """SIGSTOP the controller for 0.3 s in realtime: the plant steps on without its commands,
    counts every one of those cycles, and the safety node vents once the run reaches the limit,
    naming the fault; the counts add up (late commands are among the missed ones)."""
    graph, w = realtime_graph
    pid = graph.procs['controller'].pid
    for attempt in range(8):
        _arm(graph, w)
        time.sleep(0.1)                  # armed and pressurizing
        before = dict(w.deadlines)
        n = len(w.statuses)
        stopped_at = w.newest_t
        os.kill(pid, signal.SIGSTOP)
        try:
            time.sleep(STOP_S)
        finally:
            os.kill(pid, signal.SIGCONT)
        w.wait_until(lambda: any(st.state == st.STATE_VENTED for st in w.statuses[n - 1:]),
                     'the vent')
        vent = next(st for st in w.statuses[n - 1:] if st.state == st.STATE_VENTED)
        onset = vent.fault_stamp.sec + vent.fault_stamp.nanosec * 1e-9
        if onset >= stopped_at - 0.005:
            break
        print(f'\nattempt {attempt}: the shared machine tripped {vent.fault_name} before the '
              'controller was stopped; again')
    assert vent.fault_name == 'missed_cycles', vent.message
    assert f'{LIMIT_CYCLES} cycles in a row' in vent.message
    assert w.max_run >= LIMIT_CYCLES
    # The plant's counts, a diagnostics period (1 s) after the stop.
    w.wait_until(lambda: w.deadlines.get('cycles', 0) > before['cycles'] + 600,
                 'the next plant diagnostics')
    d = w.deadlines
    assert d['missed_cycles'] - before['missed_cycles'] >= 0.8 * STOP_S / 0.002
    assert d['longest_missed_run'] >= LIMIT_CYCLES
    assert d['cycles'] >= d['missed_cycles'] >= d['late_commands'] >= 0
    assert d['never_answered'] == d['missed_cycles'] - d['late_commands']
    assert graph.alive('controller') and not graph.poll()
