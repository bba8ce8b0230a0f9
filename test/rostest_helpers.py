"""Helpers for node and graph tests."""
from __future__ import annotations

import contextlib
from typing import Iterator

import pytest
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from pam_pogo_common.client import BackgroundNode

# A reader of a latched state topic (qos.LATCHED: depth 1 at the writer) that must see every
# transition, not only the newest state: with depth 1 at the reader too, an ARMED followed at
# once by VENTED can reach the callback as VENTED alone, and a test waiting for ARMED then waits
# for nothing. Compatible with the writer (reliable, transient-local); a late joiner still gets
# the one state the writer keeps.
TRANSITIONS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)


def set_params(client, node: str, timeout: float = 30.0, **values) -> list:
    """Set parameters of ``node`` through its ``set_parameters`` service, typed by rclpy from the
    Python values (float -> double, int -> integer, list of floats -> double array); the
    SetParametersResult of each, in order."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    req = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()
                                            for name, value in values.items()])
    return client.call(SetParameters, f'/{node}/set_parameters', req, timeout=timeout).results


class TestClient(BackgroundNode):
    """A test client node in its own context, spun by a background thread (see BackgroundNode)."""

    __test__ = False  # not a pytest test class

    def __init__(self, name: str = 'test_client', domain_id: int | None = None,
                 use_sim_time: bool = False, cli_args: list[str] | None = None) -> None:
        super().__init__(name, domain_id, use_sim_time=use_sim_time, cli_args=cli_args)


def bring_up_feeding(graph, feed, *, period_s: float = 0.02, timeout_s: float = 60.0,
                     configure: bool = True, wait_ready: bool = False,
                     names: list[str] | None = None) -> float:
    """Configure (unless ``configure`` is false: done already) and activate ``graph`` (or its
    nodes ``names``) while ``feed()`` runs every ``period_s`` on a thread.

    The test client stands in for the nodes upstream of the graph's nodes: their activation
    waits for its samples. Returns the seconds the bring-up took.
    """
    import threading
    import time

    done = threading.Event()
    errors: list[BaseException] = []

    def pump() -> None:
        while not done.is_set():
            try:
                feed()
            except BaseException as exc:  # noqa: BLE001 - reported by the caller
                errors.append(exc)
                return
            done.wait(period_s)
    t0 = time.monotonic()
    thread = threading.Thread(target=pump, daemon=True, name='bring-up-feed')
    thread.start()
    try:
        if configure:
            graph.configure(names, timeout_s=timeout_s)
        graph.activate(names, timeout_s=timeout_s)
        if wait_ready:
            graph.wait_ready(timeout_s)
    finally:
        done.set()
        thread.join(5.0)
    if errors:
        raise errors[0]
    return time.monotonic() - t0


def wait_matched(client: TestClient, endpoints, timeout: float = 60.0) -> None:
    """Wait until each publisher has a matched subscriber and each subscription a matched
    publisher (so nothing sent from now on is lost to discovery)."""
    def unmatched():
        out = []
        for e in endpoints:
            count = e.get_subscription_count() if hasattr(e, 'get_subscription_count') \
                else e.get_publisher_count()
            if count == 0:
                out.append(e.topic_name)
        return out
    client.wait_for(lambda: not unmatched(), timeout,
                    f'endpoints matched ({", ".join(unmatched())} not yet)')


def refuses_bad_startup_parameter(domain_id, tmp_path, node: str, params: dict, name: str):
    """Configure fails naming the parameter; started alone with autostart, the node exits 2."""
    import time

    import pytest

    from pam_pogo_common.launcher import BringUpError, load_graph
    graph = load_graph('graph.yaml', domain_id=domain_id, only=[node], log_dir=tmp_path / 'a',
                       params={node: params})
    graph.start()
    try:
        with pytest.raises(BringUpError, match=f'{node}: configure failed: .*{name}'):
            graph.configure()
    finally:
        assert graph.stop()[node] == 0
    graph = load_graph('graph.yaml', domain_id=domain_id, only=[node], log_dir=tmp_path / 'b',
                       params={node: {**params, 'autostart': True}})
    graph.start()
    deadline = time.monotonic() + 60.0
    while graph.alive(node) and time.monotonic() < deadline:
        time.sleep(0.1)
    codes = graph.stop()
    assert codes[node] == 2
    assert name in graph.log_tail(node)


@contextlib.contextmanager
def own_graph(tmp_path_factory, name: str, only, *, stop_timeout: float = 5.0,
              **load_kw) -> Iterator[tuple[object, int]]:
    """The nodes ``only`` of graph.yaml on a quiet domain of their own (discovery on this host),
    started; yields (graph, domain) and stops the graph after. For module-scoped fixtures:
    node start-up is the expensive part of a graph test."""
    from conftest import _next_domain
    from test_safety_node import quiet_domain

    from pam_pogo_common.launcher import load_graph
    domain = quiet_domain(_next_domain())
    log_dir = tmp_path_factory.mktemp(name)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv('ROS_DOMAIN_ID', str(domain))
        mp.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        graph = load_graph('graph.yaml', domain_id=domain, only=only, log_dir=log_dir,
                           **load_kw)
        graph.start()
        try:
            yield graph, domain
        finally:
            graph.stop(timeout=stop_timeout)
