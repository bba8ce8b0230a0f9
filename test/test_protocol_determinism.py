"""A lockstep session is the same on a loaded machine as the in-process runner's (protocol.py and
inprocess.py docstrings): the driver makes every change while the plant is held at a step it
chose beforehand, and the runner makes it between the same two steps."""
from __future__ import annotations

import subprocess
import sys
import threading
import time

import numpy as np
import pytest

# Node processes over DDS; solo: it loads both cores on purpose.
pytestmark = [pytest.mark.graph, pytest.mark.solo]

ORDER = ['A', 'B', 'C']
DURATIONS = {'A': 1.0, 'B': 9.0, 'C': 3.0, 'D': 3.0, 'E': 3.0, 'F': 3.0}
# The replay adapts its assistance under a phase schedule: every reference carries gain
# multipliers that change within and between cycles, so the comparison covers their way
# through ReferenceState and the controller node as well.
ASSIST = {'assist': 'adaptive', 'gain_schedule': 'lateral_support_in_swing'}


def sample_values(m) -> tuple:
    """What is compared of a CylinderStates: (lengths, pressures a, pressures b, vented)."""
    return (m.length_m.copy(), m.pressure_a_pa.copy(), m.pressure_b_pa.copy(), bool(m.vented))


class Samples:
    """Every CylinderStates the test sees: step -> :func:`sample_values`."""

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
            self.by_step[int(m.step)] = sample_values(m)

    def wait_for(self, step: int, timeout_s: float = 60.0) -> None:
        """Until the sample of ``step`` is here: on a loaded machine this reader runs seconds
        behind the loop, and the plant held at ``step`` publishes nothing after it."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self.lock:
                if step in self.by_step:
                    return
            time.sleep(0.05)
        raise AssertionError(f'the sample of the held step {step} never reached the test')


def _session(tmp_path, domain: int, hogs: int, graph_file: str = 'graph.yaml',
             ) -> tuple[dict, list]:
    from pam_pogo_common.client import BackgroundNode
    from pam_pogo_control.protocol import ProtocolOptions, SessionDriver, session_graph
    opts = ProtocolOptions(subject='SCI2', durations=DURATIONS, settle_s=0.5, seed=5,
                           domain_id=domain, out=tmp_path, graph_file=graph_file, **ASSIST)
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
            samples.wait_for(driver.held_step)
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


class _Recorded:
    """A recorder stand-in for the in-process runner: every CylinderStates by step, as
    :class:`Samples` keeps them from the graph."""

    def __init__(self) -> None:
        self.by_step: dict[int, tuple] = {}

    def record(self, topic, msg, log_ns) -> None:
        if topic == '/pam/cylinder_states':
            self.by_step[int(msg.step)] = sample_values(msg)


def inprocess_session(tmp_path) -> tuple[dict, list]:
    """The same session as :func:`_session`, by the in-process runner (no DDS, no wall clock:
    the reference the graph's sessions are compared with)."""
    from pam_pogo_control.inprocess import InProcessDriver, InProcessWorkcell, graph_parameters
    from pam_pogo_control.protocol import ProtocolOptions
    opts = ProtocolOptions(subject='SCI2', durations=DURATIONS, settle_s=0.5, seed=5,
                           out=tmp_path, **ASSIST)
    samples = _Recorded()
    cell = InProcessWorkcell(graph_parameters(opts), samples)
    driver = InProcessDriver(cell, opts, progress=False)
    driver.wait_sim(driver.step_s, 'starting')          # as SessionDriver.wait_ready
    log: list = []
    driver.run(ORDER, log)
    driver.armed = False
    driver.trigger('/safety/operator_vent')
    driver.wait_sim(0.1, 'vented')
    return samples.by_step, log


def same_session(reference: tuple[dict, list], graph: tuple[dict, list]) -> None:
    """A graph's session is the in-process one: the same condition boundaries, and every
    sample the test's reader got from the graph bit for bit the runner's."""
    ref, ref_log = reference
    got, got_log = graph
    assert [c['condition'] for c in ref_log] == ORDER
    assert got_log == ref_log
    assert sorted(ref) == list(range(max(ref) + 1))     # every step, none twice
    assert max(got) == max(ref)
    common = sorted(set(ref) & set(got))
    # The test's own reader loses samples on a loaded run (a fresh-clone run beside a
    # spinning process: 16 %), the loop never does: the claim is about those it got.
    assert len(common) > 0.5 * max(ref), (len(common), max(ref))
    armed = [k for k in common if not ref[k][3]]
    assert len(armed) > 0.5 * max(ref)        # the robot was armed and working
    for k in common:
        a, b = ref[k], got[k]
        assert a[3] == b[3], k
        for x, y in zip(a[:3], b[:3]):
            assert np.array_equal(x, y), (k, x, y)


def test_a_loaded_machine_gives_the_inprocess_runners_session(tmp_path):
    """The graph, one process per node, with both cores kept busy, and the in-process runner:
    the same subject, seed and conditions give the same condition boundaries and the same
    samples, bit for bit. So the lockstep graph does not depend on the machine's load, and the
    runner (issue 16) is the graph's nodes' logic."""
    from conftest import _next_domain
    from test_safety_node import quiet_domain
    busy = _session(tmp_path / 'busy', quiet_domain(_next_domain()), hogs=2)
    same_session(inprocess_session(tmp_path / 'inprocess'), busy)
