"""The lifecycle manager of the workcell graph, after nav2's ``lifecycle_manager``.

It drives the graph's managed nodes (:mod:`pam_pogo_common.lifecycle`) through ``configure`` and
then ``activate`` over their ``lifecycle_msgs`` services, one node at a time in the graph's
order (each node's required inputs come from nodes before it; the controller, which closes the
loop, comes last, so the lockstep loop starts with every other node already active and in
step). A failed transition stops the bring-up with :class:`BringUpError` naming the node, the
transition and the reason: the node's own error line, read from ``/rosout``, or the log tail of
a node process that died.

The ready barrier (:meth:`LifecycleManager.wait_ready`) holds until every node reports
``active`` and every topic link between the graph's nodes is in the manager's graph view; in
lockstep also until ``/clock`` has passed step 0 (the plant stepped: the controller's command
and, when a safety node runs, its heartbeat reached it). Its ``/clock`` reader is created before
the nodes are configured and matched before the plant is activated (:meth:`watch_clock`,
:meth:`wait_clock_matched`), so no clock the plant publishes can be missed.
"""
from __future__ import annotations

import time
from typing import Any, Callable

from pam_pogo_common.client import BackgroundNode
from pam_pogo_common.stop_signals import pause

_ERROR = 40            # rcl_interfaces/Log level ERROR
_POLL_S = 0.01
_ANSWER_S = 3.0        # a get_state unanswered this long was lost (or its answer was)
_CHANGE_TRIES = 2
_GOAL_STATE = {'configure': 'inactive', 'activate': 'active', 'deactivate': 'inactive',
               'cleanup': 'unconfigured', 'shutdown': 'finalized'}


class BringUpError(RuntimeError):
    """A node failed a transition or the ready barrier; the message says which and why."""

    def __init__(self, node: str, transition: str, reason: str) -> None:
        self.node = node
        self.transition = transition
        self.reason = reason
        super().__init__(f'{node}: {transition} failed: {reason}')


class LifecycleManager:
    """Brings a set of managed nodes up in order; one per graph, in its own context."""

    def __init__(self, domain_id: int, nodes: list[str], *,
                 alive: Callable[[str], bool] | None = None,
                 log_tail: Callable[[str], str] | None = None) -> None:
        from lifecycle_msgs.srv import ChangeState, GetState
        from rcl_interfaces.msg import Log
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

        self.nodes = list(nodes)
        self._alive = alive or (lambda name: True)
        self._log_tail = log_tail or (lambda name: '')
        self._client = BackgroundNode('pam_pogo_lifecycle_manager', domain_id)
        node = self._client.node
        self._errors: dict[str, str] = {}
        rosout_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                                reliability=ReliabilityPolicy.RELIABLE,
                                durability=DurabilityPolicy.TRANSIENT_LOCAL)
        node.create_subscription(Log, '/rosout', self._on_log, rosout_qos)
        self._change = {n: node.create_client(ChangeState, f'/{n}/change_state') for n in nodes}
        self._get = {n: node.create_client(GetState, f'/{n}/get_state') for n in nodes}
        self._types = (ChangeState, GetState)
        self._clock_advanced = False
        self._clock_sub = None

    @property
    def node(self) -> Any:
        return self._client.node

    def close(self) -> None:
        self._client.close()

    # -- transitions --------------------------------------------------------------------------
    def configure(self, timeout_s: float = 60.0) -> None:
        """Configure each node in order."""
        for name in self.nodes:
            self.configure_one(name, timeout_s)

    def configure_one(self, name: str, timeout_s: float = 60.0) -> None:
        """Wait for the node's lifecycle services (the process starting), then configure it."""
        self._wait_service(name, timeout_s)
        self.change_state(name, 'configure', timeout_s)

    def activate(self, timeout_s: float = 60.0) -> None:
        """Activate each node in order (each waits in itself for its inputs, bounded)."""
        for name in self.nodes:
            self.change_state(name, 'activate', timeout_s)

    def change_state(self, name: str, label: str, timeout_s: float = 60.0) -> None:
        """Request transition ``label`` of node ``name``; raise BringUpError unless it succeeds.

        A node that has just started may not have discovered this manager's response reader
        yet: its response is then dropped (rmw_fastrtps gives up after 100 ms). So the state is
        read first (get_state, re-sent until answered: by then both sides know each other).
        A transition may take long (configure builds models, activate waits for inputs): the
        answer is awaited for the whole budget; one that never comes is settled by reading the
        state: at the goal, it succeeded (only the answer was lost); still at the start, the
        request is sent once more.
        """
        ChangeState, _ = self._types
        goal = _GOAL_STATE.get(label)
        start = self.get_state(name, timeout_s)
        deadline = time.monotonic() + timeout_s
        for attempt in range(_CHANGE_TRIES):
            req = ChangeState.Request()
            req.transition.label = label
            self._errors.pop(name, None)
            left = max(deadline - time.monotonic(), 1.0)
            res = self._call(name, label, self._change[name], req, left, required=False)
            if res is not None:
                if res.success:
                    return
                raise BringUpError(name, label, self._reason(name))
            state = self.get_state(name, timeout_s)
            if state == goal:
                return                      # done; only the answer was lost
            if state != start:
                break
        raise BringUpError(name, label, f'no answer to the request ({attempt + 1} sent); the '
                           f'node is {self.get_state(name, timeout_s)}')

    def get_state(self, name: str, timeout_s: float = 10.0) -> str:
        """The node's lifecycle state label (the request re-sent until it is answered)."""
        _, GetState = self._types
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            res = self._call(name, 'get_state', self._get[name], GetState.Request(),
                             max(min(left, _ANSWER_S), 0.1), required=False)
            if res is not None:
                return res.current_state.label
            if time.monotonic() > deadline:
                raise BringUpError(name, 'get_state', f'no answer within {timeout_s} s')

    # -- the ready barrier --------------------------------------------------------------------
    def wait_ready(self, links: list[tuple[str, str, str]], *, lockstep: bool,
                   timeout_s: float = 30.0) -> None:
        """Every node active, every ``(topic, publisher node, subscriber node)`` link seen, and
        in lockstep the plant's clock past step 0."""
        for name in self.nodes:
            state = self.get_state(name, timeout_s)
            if state != 'active':
                raise BringUpError(name, 'ready barrier', f'state is {state}, not active')
        deadline = time.monotonic() + timeout_s
        node = self._client.node
        pending = list(links)
        while pending:
            pending = [ln for ln in pending if not self._link_seen(node, *ln)]
            if not pending:
                break
            if time.monotonic() > deadline:
                topic, pub, sub = pending[0]
                raise BringUpError(sub, 'ready barrier', f'{topic} from {pub} not matched '
                                   f'within {timeout_s} s')
            self._check_alive()
            pause(_POLL_S)
        if not lockstep:
            return
        self.watch_clock()
        while not self._clock_moved():
            if time.monotonic() > deadline:
                raise BringUpError('plant', 'ready barrier', 'the lockstep loop did not close '
                                   f'(no /clock past step 0 within {timeout_s} s)')
            self._check_alive()
            pause(_POLL_S)

    def wait_gone(self, name: str, timeout_s: float = 10.0) -> bool:
        """Until no node ``name`` is in the graph (a killed process stays in it for the DDS
        participant lease, config/fastdds.xml). Returns whether it left in time."""
        return not self._still_there({name}, timeout_s)

    def running_already(self, names: list[str], window_s: float,
                        lease_s: float) -> list[str]:
        """Which of ``names`` run on this domain already (another graph's nodes): the graph
        watched for ``window_s`` (each participant on the host announces itself within it); a
        node seen is given ``lease_s`` more to leave, as a killed one does at its lease end."""
        deadline = time.monotonic() + window_s
        found = self._in_graph(set(names))
        while not found and time.monotonic() < deadline:
            pause(0.05)
            found = self._in_graph(set(names))
        left = self._still_there(found, lease_s)
        return [n for n in names if n in left]

    def _in_graph(self, names: set[str]) -> set[str]:
        """Which of ``names`` are in the manager's graph view (at the root namespace, where
        the graph's nodes run)."""
        return {n for n, ns in self._client.node.get_node_names_and_namespaces()
                if n in names and ns == '/'}

    def _still_there(self, names: set[str], timeout_s: float) -> set[str]:
        """Wait up to ``timeout_s`` for ``names`` to leave the graph; those that did not."""
        deadline = time.monotonic() + timeout_s
        present = self._in_graph(names)
        while present and time.monotonic() <= deadline:
            pause(0.05)
            present = self._in_graph(names)
        return present

    # -- internals ----------------------------------------------------------------------------
    @staticmethod
    def _link_seen(node: Any, topic: str, pub: str, sub: str) -> bool:
        pubs = {i.node_name for i in node.get_publishers_info_by_topic(topic)}
        subs = {i.node_name for i in node.get_subscriptions_info_by_topic(topic)}
        return pub in pubs and sub in subs

    def watch_clock(self) -> None:
        """Subscribe to ``/clock`` for the ready barrier (idempotent). Done before the plant
        is configured: its clock writer is volatile, and a plant held at step 1 (the protocol)
        publishes step 1's clock once, so a reader matched after that never sees it move."""
        if self._clock_sub is not None or self._clock_advanced:
            return
        from rosgraph_msgs.msg import Clock

        from pam_pogo_common import qos
        from pam_pogo_core import topics
        # Polled, not a callback per 500 Hz sample, and dropped once the clock has moved.
        self._clock_sub = self._client.latest(Clock, topics.CLOCK, qos.LOOP)

    def wait_clock_matched(self, timeout_s: float) -> None:
        """Until the barrier's ``/clock`` reader has matched the plant's writer (before the
        plant is activated, so that no clock it publishes can be missed)."""
        self.watch_clock()
        if self._clock_sub is None:
            return                          # the clock has moved already
        deadline = time.monotonic() + timeout_s
        while self._clock_sub.get_publisher_count() == 0:
            if time.monotonic() > deadline:
                raise BringUpError('plant', 'activate', "the plant's /clock writer was not "
                                   f'matched by the lifecycle manager within {timeout_s} s')
            self._check_alive()
            pause(_POLL_S)

    def _clock_moved(self) -> bool:
        if not self._clock_advanced and self._clock_sub is not None:
            msg = self._clock_sub.poll()
            if msg is not None and (msg.clock.sec or msg.clock.nanosec):
                self._clock_advanced = True
                self._client.node.destroy_subscription(self._clock_sub.sub)
                self._clock_sub = None
        return self._clock_advanced

    def _on_log(self, msg: Any) -> None:
        if msg.level >= _ERROR:
            self._errors[msg.name.split('.')[-1]] = msg.msg

    def _check_alive(self) -> None:
        for name in self.nodes:
            if not self._alive(name):
                raise BringUpError(name, 'bring-up', 'the process died:\n' + self._log_tail(name))

    def _wait_service(self, name: str, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        client = self._change[name]
        while not client.service_is_ready():
            if not self._alive(name):
                raise BringUpError(name, 'start', 'the process died:\n' + self._log_tail(name))
            if time.monotonic() > deadline:
                raise BringUpError(name, 'start', f'no lifecycle service /{name}/change_state '
                                   f'within {timeout_s} s (is it a managed node?)')
            pause(_POLL_S)

    def _call(self, name: str, what: str, client: Any, request: Any, timeout_s: float, *,
              required: bool = True) -> Any:
        """Send ``request``; its response, or None (``required`` false) / BringUpError when
        none came within ``timeout_s``."""
        if not client.service_is_ready():
            self._wait_service(name, timeout_s)
        future = client.call_async(request)
        deadline = time.monotonic() + timeout_s
        while not future.done():
            if not self._alive(name):
                raise BringUpError(name, what, 'the process died:\n' + self._log_tail(name))
            if time.monotonic() > deadline:
                client.remove_pending_request(future)
                if not required:
                    return None
                raise BringUpError(name, what, f'no answer within {timeout_s} s')
            pause(_POLL_S)
        return future.result()

    def _reason(self, name: str, wait_s: float = 1.0) -> str:
        """The node's error line: from /rosout, which can trail the service response (waited
        for ``wait_s``), else the newest error line of its log (written before it answered)."""
        deadline = time.monotonic() + wait_s
        while name not in self._errors and time.monotonic() < deadline:
            pause(_POLL_S)
        if name in self._errors:
            return self._errors[name]
        tail = self._log_tail(name)
        logged = [ln for ln in tail.splitlines() if ln.startswith('[ERROR]')]
        if logged:
            return logged[-1].split(']: ', 1)[-1]
        return 'the transition was refused and the node logged no error; its log ends:\n' + tail
