"""A rclpy node spinning in a background thread, for command-line tools and tests."""
from __future__ import annotations

import threading
import time
from typing import Any, Callable

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter

from pam_pogo_common.executor import NeverRun, taker
from pam_pogo_common.stop_signals import pause

InvalidHandle = _rclpy.InvalidHandle


class Latest:
    """The newest message of a topic, taken when asked for (:meth:`poll`), never delivered to a
    callback.

    For a tool that only needs to know how far a 500 Hz stream has got (the protocol driver
    waiting for a held step, the ready barrier waiting for /clock to pass step 0): a callback
    per message costs rclpy's executor about as much CPU as one of the graph's nodes, which in
    lockstep is CPU taken from the loop itself. The subscription is in a callback group the
    executor never runs; DDS keeps the newest ``qos.depth`` samples, :meth:`poll` takes them.
    """

    def __init__(self, node: Node, msg_type: Any, topic: str, qos: Any) -> None:
        self.sub = node.create_subscription(msg_type, topic, lambda msg: None, qos,
                                            callback_group=NeverRun())
        self._take = taker(self.sub)
        self.msg: Any = None

    def poll(self) -> Any:
        """Take what is queued; the newest message received so far (None before the first)."""
        try:
            while (msg := self._take()) is not None:
                self.msg = msg
        except InvalidHandle:       # destroyed (the node is closing): keep the last one
            pass
        return self.msg

    def get_publisher_count(self) -> int:
        return self.sub.get_publisher_count()


class BackgroundNode:
    """A node in its own rclpy context, spun by a daemon thread; a context manager.

    Callbacks run on the spin thread. :meth:`wait_for` blocks the caller (never a callback)
    until a condition holds; :meth:`call` calls a service and waits for its response.

    Service clients are kept, one per service: a server sends its response only once it has
    discovered the client's response reader (rmw_fastrtps waits 100 ms for that, then drops
    the response), so a client created for each call would race the server's discovery on
    every call, and lose the response on a loaded machine.
    """

    def __init__(self, name: str, domain_id: int | None = None, *,
                 use_sim_time: bool = False, cli_args: list[str] | None = None) -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node(name, context=self.context, cli_args=cli_args, parameter_overrides=[
            Parameter('use_sim_time', Parameter.Type.BOOL, use_sim_time)])
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = False
        self._clients: dict[tuple[Any, str], Any] = {}
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except InvalidHandle:
                # An entity destroyed by the caller's thread (a test's stray publisher) while
                # this one put it into the wait set: the next wait set leaves it out. Ending the
                # thread here left every later service call of the client unanswered.
                continue
            except Exception:  # noqa: BLE001 - shutdown races end the thread
                if self._stop or not self.context.ok():
                    return
                raise

    def wait_for(self, predicate: Callable[[], Any], timeout: float,
                 what: str = 'condition') -> Any:
        """Poll ``predicate`` until it returns a truthy value; raise TimeoutError after ``timeout``."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            value = predicate()
            if value:
                return value
            pause(0.01)
        raise TimeoutError(f'timed out after {timeout} s waiting for {what}')

    def latest(self, msg_type: Any, topic: str, qos: Any) -> Latest:
        """A subscription to ``topic`` whose newest message is taken on demand (:class:`Latest`)."""
        return Latest(self.node, msg_type, topic, qos)

    def client(self, srv_type: Any, name: str) -> Any:
        """The kept client of service ``name`` (created on first use)."""
        with self._lock:
            key = (srv_type, name)
            if key not in self._clients:
                self._clients[key] = self.node.create_client(srv_type, name)
            return self._clients[key]

    def call(self, srv_type: Any, name: str, request: Any, timeout: float = 10.0) -> Any:
        """Call service ``name`` and return its response (TimeoutError if it does not answer)."""
        client = self.client(srv_type, name)
        self.wait_for(client.service_is_ready, timeout, f'service {name}')
        future = client.call_async(request)
        self.wait_for(future.done, timeout, f'response of {name}')
        return future.result()

    def close(self) -> None:
        self._stop = True
        self._thread.join(timeout=2.0)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def __enter__(self) -> 'BackgroundNode':
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
