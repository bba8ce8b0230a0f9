"""Missed cycles: the plant counts the cycles it stepped without their valve command, the safety
node vents after ``missed_cycles_max`` of them in a row (docs/SAFETY.md "Realtime deadlines").

Through the lockstep graph, where the count is exact: a stopped controller leaves the plant
stepping with its valves closed once per ``lockstep_timeout_s``, and the vent lands on the very
sample whose run reaches the limit, on a loaded machine as on an idle one. The realtime
accounting (the same counters on the wall clock) is tested on the plant alone
(test_plant_node.py); a realtime graph on a shared 2-core VM misses runs of 10-60 cycles with
nothing stopped (issue 13), so it cannot tell a stopped controller from the machine.
"""
from __future__ import annotations

import os
import signal
import threading
import time

import pytest

pytestmark = pytest.mark.graph   # node processes over DDS (not in make test-quick)

NODES = ['plant', 'kinematics', 'controller', 'replay', 'safety']
WAIT = 30.0
LIMIT_CYCLES = 10           # the shipped missed_cycles_max


class Watcher:
    """Safety status, the plant's samples and its diagnostics, as a client of the graph sees
    them."""

    def __init__(self, client) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from pam_pogo_msgs.msg import CylinderStates, SafetyStatus
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        from pam_pogo_common import qos
        from pam_pogo_core import topics
        from rostest_helpers import TRANSITIONS
        self.client = client
        self.cond = threading.Condition()
        self.statuses: list = []
        self.deadlines: dict[str, int] = {}
        self.runs: dict[int, tuple[int, int]] = {}   # step -> (stamp ns, missed_cycles)
        self.vented: dict[int, bool] = {}            # step -> the plant's relief valves open
        n = client.node
        n.create_subscription(SafetyStatus, topics.SAFETY_STATUS, self._on_status, TRANSITIONS)
        n.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diag, qos.EVENTS)
        n.create_subscription(CylinderStates, topics.CYLINDER_STATES, self._on_cyl, QoSProfile(
            depth=5000, reliability=ReliabilityPolicy.RELIABLE))

    def _on_status(self, m) -> None:
        with self.cond:
            self.statuses.append(m)
            self.cond.notify_all()

    def _on_diag(self, m) -> None:
        for st in m.status:
            if st.name == 'plant: loop deadlines':
                with self.cond:
                    self.deadlines = {kv.key: int(kv.value) for kv in st.values
                                      if kv.key != 'waits_for'}
                    self.cond.notify_all()

    def _on_cyl(self, m) -> None:
        with self.cond:
            self.runs[int(m.step)] = (m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec,
                                      int(m.missed_cycles))
            self.vented[int(m.step)] = bool(m.vented)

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
def lockstep_graph(tmp_path_factory):
    from rostest_helpers import TestClient, own_graph
    # The watchdogs widened to their longest (0.1 s of sim time, 50 steps) so that the
    # missed-cycle monitor (10 steps) is the one that speaks. The plant keeps its shipped
    # lockstep_timeout_s (3 s, so a live controller that a loaded machine holds up is
    # waited for); the test shortens it only for the window in which it stops the controller.
    params = {'safety': {'missed_cycles_max': float(LIMIT_CYCLES),
                         'watchdog_timeout_s': [0.1, 0.1, 0.1, 0.1]}}
    with own_graph(tmp_path_factory, 'deadlines', NODES, params=params) as (graph, domain):
        with TestClient('deadlines', domain_id=domain) as client:
            w = Watcher(client)
            graph.bring_up()
            w.wait_until(lambda: w.status is not None and w.deadlines.get('cycles', 0) > 0,
                         'the safety status and the plant diagnostics')
            yield graph, w


def _arm(graph, w) -> None:
    """Arm (retrying while the streams settle)."""
    from std_srvs.srv import Trigger
    deadline = time.monotonic() + WAIT
    while True:
        n = len(w.statuses)
        res = w.client.call(Trigger, '/safety/reset', Trigger.Request(), WAIT)
        if res.success:
            w.wait_until(lambda: any(st.state == st.STATE_ARMED for st in w.statuses[n:]),
                         'ARMED')
            return
        assert time.monotonic() < deadline, f'{res.message}\n{graph.log_tail("safety", 20)}'
        time.sleep(0.1)


@pytest.mark.parametrize('safety_stall_s', [0.0, 0.4], ids=['safety_live', 'safety_stalled'])
def test_a_controller_that_stops_answering_vents_on_missed_cycles(lockstep_graph,
                                                                  safety_stall_s):
    """SIGSTOP the controller: the plant steps on without its commands (valves closed), counts
    every such cycle in the run it sends with each sample, and the safety node vents on the
    sample whose run reaches the limit, naming the fault; the diagnostics add up. The same
    when the safety node loses the CPU for a while as the run begins (SIGSTOP, 0.4 s): the
    plant waits for its heartbeat (lockstep_heartbeat_timeout_s), it does not vent on its
    dead-man, and the node judges every sample of the run."""
    from rostest_helpers import set_params
    graph, w = lockstep_graph
    pid = graph.procs['controller'].pid
    _arm(graph, w)
    time.sleep(0.3)                      # armed and pressurizing
    before = dict(w.deadlines)
    n = len(w.statuses)
    with w.cond:
        k0 = max(w.runs)                 # this run's samples come after this step
    # A silent controller costs the plant lockstep_timeout_s (wall) per step. The run must reach
    # the limit well within the DDS participant lease (3 s, fastdds.xml; announced every 1 s):
    # a participant silent that long has left the graph, and the plant then steps on
    # heartbeat-paced without counting missed cycles (at 50 ms a step and the 50 ms tick a
    # loaded machine took over 2 s for ten, and the watchdog spoke first). So 20 ms, set once
    # the controller is stopped (a live one a loaded machine holds up is never cut short).
    # Only the controller's timeout: the plant still waits up to lockstep_heartbeat_timeout_s
    # (3 s) for the safety heartbeat of each step. With one timeout for both, a safety node
    # that lost the CPU for 20 ms had the plant vent on its dead-man and step on without it,
    # and the node's depth-10 reader dropped the sample whose run reached the limit (it vented
    # on a run of 11, one fresh-clone suite in about fifteen).
    os.kill(pid, signal.SIGSTOP)
    try:
        res = set_params(w.client, 'plant', lockstep_timeout_s=0.02)[0]
        assert res.successful, res.reason
        if safety_stall_s:
            safety = graph.procs['safety'].pid
            os.kill(safety, signal.SIGSTOP)
            try:
                time.sleep(safety_stall_s)
            finally:
                os.kill(safety, signal.SIGCONT)
        w.wait_until(lambda: any(st.state == st.STATE_VENTED for st in w.statuses[n:]),
                     'the vent')
    finally:
        os.kill(pid, signal.SIGCONT)
        res = set_params(w.client, 'plant', lockstep_timeout_s=3.0)[0]
    assert res.successful, res.reason
    vent = next(st for st in w.statuses[n:] if st.state == st.STATE_VENTED)
    assert vent.fault_name == 'missed_cycles', vent.message
    assert f'{LIMIT_CYCLES} cycles in a row' in vent.message
    onset = vent.fault_stamp.sec * 1_000_000_000 + vent.fault_stamp.nanosec
    # (The status can reach this client before the sample it was judged on.)
    w.wait_until(lambda: any(run >= LIMIT_CYCLES for _, run in w.runs.values()),
                 'the sample whose run reached the limit')
    with w.cond:
        runs = {k: v for k, v in w.runs.items() if k > k0}
        vented = dict(w.vented)
    # The run climbs one a step from the first cycle without a command; the vent is dated on
    # that first sample of the run (the monitor's onset) and came on the one reaching the limit.
    first = min(k for k, (_, run) in runs.items() if run >= LIMIT_CYCLES)
    start = first - LIMIT_CYCLES + 1
    assert runs[start] == (onset, 1)
    assert [runs[k][1] for k in range(start, first + 1)] == list(range(1, LIMIT_CYCLES + 1))
    # Armed throughout the run: the plant did not vent before the safety node did.
    assert not any(vented[k] for k in range(start, first + 1)), graph.log_tail('plant', 10)
    # The plant's counts, at its next diagnostics (1 s).
    w.wait_until(lambda: w.deadlines.get('missed_cycles', 0) >=
                 before.get('missed_cycles', 0) + LIMIT_CYCLES, 'the next plant diagnostics')
    d = w.deadlines
    assert d['longest_missed_run'] >= LIMIT_CYCLES
    assert d['cycles'] >= d['missed_cycles'] >= d['late_commands'] == 0
    assert d['lockstep_missed_commands'] >= d['missed_cycles'] - before['missed_cycles']
    assert graph.alive('controller') and not graph.poll()
