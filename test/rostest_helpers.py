"""Helpers for node and graph tests: a test client node spinning in a background thread."""
from __future__ import annotations

import threading
import time
from typing import Any, Callable

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node


class TestClient:
    """A rclpy node in its own context, spun by a background thread.

    Use as a context manager. Callbacks run on the spin thread; use :meth:`wait_for` to block
    the test until a condition holds.
    """

    def __init__(self, name: str = 'test_client', domain_id: int | None = None,
                 use_sim_time: bool = False) -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node(name, context=self.context,
                         parameter_overrides=[rclpy.parameter.Parameter(
                             'use_sim_time', rclpy.parameter.Parameter.Type.BOOL, use_sim_time)])
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = False
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - shutdown races
                if self._stop:
                    return
                raise

    def wait_for(self, predicate: Callable[[], Any], timeout: float, what: str = 'condition') -> Any:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            value = predicate()
            if value:
                return value
            time.sleep(0.01)
        raise TimeoutError(f'timed out after {timeout} s waiting for {what}')

    def call(self, srv_type: Any, name: str, request: Any, timeout: float = 10.0) -> Any:
        client = self.node.create_client(srv_type, name)
        self.wait_for(client.service_is_ready, timeout, f'service {name}')
        future = client.call_async(request)
        self.wait_for(future.done, timeout, f'response of {name}')
        self.node.destroy_client(client)
        return future.result()

    def close(self) -> None:
        self._stop = True
        self._thread.join(timeout=2.0)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def __enter__(self) -> 'TestClient':
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
