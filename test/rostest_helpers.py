"""Helpers for node and graph tests."""
from __future__ import annotations

from pam_pogo_common.client import BackgroundNode


class TestClient(BackgroundNode):
    """A test client node in its own context, spun by a background thread (see BackgroundNode)."""

    __test__ = False  # not a pytest test class

    def __init__(self, name: str = 'test_client', domain_id: int | None = None,
                 use_sim_time: bool = False) -> None:
        super().__init__(name, domain_id, use_sim_time=use_sim_time)


def bring_up_feeding(graph, feed, *, period_s: float = 0.02, timeout_s: float = 60.0,
                     wait_ready: bool = False) -> float:
    """Configure and activate ``graph`` while ``feed()`` runs every ``period_s`` on a thread.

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
        graph.configure(timeout_s=timeout_s)
        graph.activate(timeout_s=timeout_s)
        if wait_ready:
            graph.wait_ready(timeout_s)
    finally:
        done.set()
        thread.join(5.0)
    if errors:
        raise errors[0]
    return time.monotonic() - t0
