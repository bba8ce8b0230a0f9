"""A lockstep session is the same on a loaded machine as on an idle one (protocol.py docstring):
the driver makes every change while the plant is held at a step it chose beforehand."""
from __future__ import annotations

import subprocess
import sys
import threading

import numpy as np
import pytest

# Node processes over DDS; solo: it loads both cores on purpose for one of its two runs.
pytestmark = [pytest.mark.graph, pytest.mark.solo]

ORDER = ['A', 'B', 'C']
DURATIONS = {'A': 1.0, 'B': 9.0, 'C': 3.0, 'D': 3.0, 'E': 3.0, 'F': 3.0}


class Samples:
    """Every CylinderStates the test sees: step -> (lengths, pressures a, pressures b, vented)."""

    def __init__(self, node) -> None:
        from pam_pogo_msgs.msg import CylinderStates
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        from pam_pogo_core import topics
        self.lock = threading.Lock()
        self.by_step: dict[int, tuple] = {}
        node.create_subscription(CylinderStates, topics.CYLINDER_STATES, self._on, QoSProfile(
            depth=20000, reliability=ReliabilityPolicy.RELIABLE))

    def _on(self, m) -> None:
        with self.lock:
            self.by_step[int(m.step)] = (m.length_m.copy(), m.pressure_a_pa.copy(),
                                         m.pressure_b_pa.copy(), bool(m.vented))


def _session(tmp_path, domain: int, hogs: int, graph_file: str = 'graph.yaml',
             ) -> tuple[dict, list]:
    from pam_pogo_common.client import BackgroundNode
    from pam_pogo_control.protocol import ProtocolOptions, SessionDriver, session_graph
    opts = ProtocolOptions(subject='SCI2', durations=DURATIONS, settle_s=0.5, seed=5,
                           domain_id=domain, out=tmp_path, graph_file=graph_file)
    graph = session_graph(opts, tmp_path / 'logs')
    busy = [subprocess.Popen([sys.executable, '-c', 'while True: pass']) for _ in range(hogs)]
    graph.start()
    try:
        with BackgroundNode('determinism_driver', domain, use_sim_time=True) as client:
            samples = Samples(client.node)
            driver = SessionDriver(client, graph, opts)   # subscribed before the graph steps
            graph.bring_up()
            driver.wait_ready()
            log: list = []
            driver.run(ORDER, log)
            driver.armed = False
            driver.trigger('/safety/operator_vent')
            driver.wait_sim(0.1, 'vented')
        with samples.lock:
            got = dict(samples.by_step), log
    finally:
        for p in busy:
            p.kill()
            p.wait()
        codes = graph.stop()
    # Every process (a container too) stopped on its SIGINT, cleanly.
    assert not graph.escalated and set(codes.values()) == {0}, (codes, graph.escalated)
    return got


@pytest.fixture(scope='module')
def idle_session(tmp_path_factory) -> tuple[dict, list]:
    """The reference: one process per node, an idle machine."""
    from conftest import _next_domain
    from test_safety_node import quiet_domain
    return _session(tmp_path_factory.mktemp('idle'), quiet_domain(_next_domain()), hogs=0)


def _same_samples(idle: dict, other: dict) -> None:
    common = sorted(set(idle) & set(other))
    last = max(idle)
    # The test's own reader loses samples on a loaded run (a fresh-clone run beside a
    # spinning process: 16 %), the loop never does: the claim is about those both have.
    assert len(common) > 0.5 * last, (len(common), last)
    armed = [k for k in common if not idle[k][3]]
    assert len(armed) > 0.5 * last            # the robot was armed and working
    for k in common:
        a, b = idle[k], other[k]
        assert a[3] == b[3], k
        for x, y in zip(a[:3], b[:3]):
            assert np.array_equal(x, y), (k, x, y)


def test_a_loaded_machine_gives_the_same_session(tmp_path, idle_session):
    """The same subject, seed and conditions, once on an idle machine and once with both cores
    kept busy: the same condition boundaries and the same samples, bit for bit."""
    from conftest import _next_domain
    from test_safety_node import quiet_domain
    idle, idle_log = idle_session
    busy, busy_log = _session(tmp_path / 'busy', quiet_domain(_next_domain()), hogs=2)
    assert [c['condition'] for c in idle_log] == ORDER
    assert idle_log == busy_log
    _same_samples(idle, busy)


def test_kinematics_and_controller_composed_give_the_same_session(tmp_path, idle_session):
    """graph_composed.yaml (kinematics and controller in one process, one executor) runs the
    lockstep loop, the backdrive (B) and the synchronized replay (C) bit for bit as the graph
    of one process per node."""
    from conftest import _next_domain
    from test_safety_node import quiet_domain
    idle, idle_log = idle_session
    composed, composed_log = _session(tmp_path / 'composed', quiet_domain(_next_domain()),
                                      hogs=0, graph_file='graph_composed.yaml')
    assert (tmp_path / 'composed' / 'logs' / 'loop.log').is_file()   # it was one process
    assert not (tmp_path / 'composed' / 'logs' / 'kinematics.log').exists()
    assert composed_log == idle_log
    _same_samples(idle, composed)
