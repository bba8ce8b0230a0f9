"""A lean single-threaded spin for the workcell's nodes: subscriptions on a fast path.

rclpy's ``SingleThreadedExecutor`` rebuilds its wait set from every entity of the node on each
wake-up and runs each callback inside a Task: measured here about 0.2 ms of Python per message
beyond taking it (``bench/bench_control.py``, ``executor.*``), paid by every node for every
message of the 500 Hz loop, a dozen times per plant step. :class:`LeanExecutor` waits on the
same entities with a wait set it keeps (rebuilt only when the node's entities change) and
dispatches a ready subscription or timer itself: it takes the message (or calls the timer)
and runs the callback, as rclpy's executor does, minus the Task (the entity is moved to a
callback group that rclpy's executor never runs, so the two do not compete for it). A
realtime plant's 500 Hz step timer is one of them: on rclpy's path each tick cost three
rebuilt wait sets and the plant fell behind its own schedule. Everything else that becomes
ready (services, clients, guard conditions, QoS event handlers) and every coroutine (a
lifecycle activation
waiting for its inputs, ``/recorder/start``) is left to an rclpy ``SingleThreadedExecutor``
holding the same node, spun without waiting; it also runs every ``_SLOW_PERIOD_S`` so that a
pending task always progresses.

Subscription and timer callbacks that are coroutine functions are handed to the rclpy
executor.
"""
from __future__ import annotations

import inspect
import time
from contextlib import ExitStack
from typing import Any, Callable

from rclpy.callback_groups import CallbackGroup
from rclpy.executors import SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.subscription import Subscription
from rclpy.waitable import NumberOfEntities

_SLOW_PERIOD_S = 0.05
_WITH_INFO = Subscription.CallbackType.WithMessageInfo
_KINDS = ('subscriptions', 'timers', 'clients', 'services', 'guards', 'waitables')


class NeverRun(CallbackGroup):
    """A callback group rclpy's executor never runs: it leaves its entities out of its wait
    set, so whatever is queued for them stays there until someone takes it."""

    def can_execute(self, entity: Any) -> bool:
        return False

    def beginning_execution(self, entity: Any) -> bool:
        return False

    def ending_execution(self, entity: Any) -> None:
        pass


class _FastPath(NeverRun):
    """The group of the subscriptions the lean spin dispatches itself: rclpy's executor, which
    handles everything else of the node, must leave them alone (or it would take their
    messages on its slow path)."""


class LeanExecutor:
    """Spins one node, or several sharing a process (composition: their entities in one wait
    set); see the module docstring. ``create_task`` and ``shutdown`` as rclpy's."""

    def __init__(self, *nodes: Any) -> None:
        if not nodes:
            raise ValueError('LeanExecutor needs at least one node')
        self.nodes = nodes
        self.context = nodes[0].context
        self.slow = SingleThreadedExecutor(context=self.context)
        for node in nodes:
            self.slow.add_node(node)
        self._fast_group = _FastPath()
        self._signature: tuple | None = None
        self._stack: ExitStack | None = None
        self._wait_set: Any = None
        self._fast: list[tuple[Any, Subscription, Callable | None]] = []
        self._fast_timers: list[Any] = []
        self._polled: list[tuple[Any, Subscription]] = []
        self._others: dict[str, list[Any]] = {}
        self._node_guards: list[Any] = []
        self._next_slow = 0.0
        self.stats = {'fast': 0, 'slow': 0}

    # -- the rclpy executor's API that node_main and the nodes use ---------------------------
    def create_task(self, callback: Any, *args: Any, **kwargs: Any) -> Any:
        return self.slow.create_task(callback, *args, **kwargs)

    def shutdown(self, timeout_sec: float | None = None) -> bool:
        self._release()
        return self.slow.shutdown(timeout_sec=timeout_sec)

    # -- the spin -------------------------------------------------------------------------------
    def spin_once(self, timeout_sec: float | None = None) -> None:
        """Wait (at most ``timeout_sec``; None: until something is ready) and handle what is."""
        self._refresh()
        ws = self._wait_set
        ws.clear_entities()
        for handle, _, _ in self._fast:
            ws.add_subscription(handle)
        for t in self._fast_timers:
            ws.add_timer(t.handle)
        for t in self._others['timers']:
            ws.add_timer(t.handle)
        for c in self._others['clients']:
            ws.add_client(c.handle)
        for s in self._others['services']:
            ws.add_service(s.handle)
        for g in self._others['guards']:
            ws.add_guard_condition(g.handle)
        for w in self._others['waitables']:
            w.add_to_wait_set(ws)
        now = time.monotonic()
        wait_s = max(0.0, self._next_slow - now)
        if timeout_sec is not None:
            wait_s = min(wait_s, timeout_sec)
        ws.wait(int(wait_s * 1e9))
        for handle, sub in self._polled:      # the sim clock first, as if it had woken us
            taken = handle.take_message(sub.msg_type, sub.raw)
            if taken is not None:
                sub.callback(taken[0])
        ready = ws.get_ready_entities('subscription')
        slow = 0
        for handle, sub, callback in self._fast:
            if handle.pointer not in ready:
                continue
            if callback is None:         # a coroutine callback: rclpy's executor runs it
                slow += 1
                continue
            taken = handle.take_message(sub.msg_type, sub.raw)
            if taken is not None:
                self.stats['fast'] += 1
                cb = sub.callback       # may have been swapped (a lifecycle transition)
                if getattr(sub, '_callback_type', None) is _WITH_INFO:
                    cb(taken[0], taken[1])
                else:
                    cb(taken[0])
        timers = ws.get_ready_entities('timer')
        if timers:
            for t in self._fast_timers:
                if t.handle.pointer in timers:
                    try:
                        t.handle.call_timer()
                    except _rclpy.RCLError:
                        continue        # cancelled by a callback of this same round
                    self.stats['fast'] += 1
                    t.callback()
        # A guard condition's trigger is consumed by this wait: run the node's own guard
        # callbacks here (rclpy's executor would not see them ready any more).
        guards = ws.get_ready_entities('guard_condition')
        for g in self._node_guards:
            if g.handle.pointer in guards and g.callback is not None:
                g.callback()
        if timers:
            slow += sum(1 for t in self._others['timers'] if t.handle.pointer in timers)
        slow += len(ws.get_ready_entities('client')) + len(ws.get_ready_entities('service')) + \
            len(guards)
        slow += sum(1 for w in self._others['waitables'] if w.is_ready(ws))
        if slow or time.monotonic() >= self._next_slow:
            self._spin_slow(slow + 2)

    def _spin_slow(self, rounds: int) -> None:
        """Let rclpy's executor handle what is ready and step its tasks, without waiting."""
        self._next_slow = time.monotonic() + _SLOW_PERIOD_S
        for _ in range(rounds):
            self.slow.spin_once(timeout_sec=0.0)
            self.stats['slow'] += 1

    # -- the kept wait set ------------------------------------------------------------------------
    def _refresh(self) -> None:
        lists = {k: [e for node in self.nodes for e in getattr(node, k)] for k in _KINDS}
        node_guards = list(lists['guards'])
        # rclpy's executor's own guards (its wake-up on a new task, on shutdown): private
        # attributes, looked up without relying on them.
        lists['guards'] += [g for g in (getattr(self.slow, '_guard', None),
                                        getattr(self.slow, '_sigint_gc', None)) if g is not None]
        signature = tuple(tuple(id(e) for e in v) for v in lists.values())
        if signature == self._signature:
            return
        self._release()
        stack = ExitStack()
        fast, polled = [], []
        clock_subs = {id(c) for c in (getattr(getattr(node, '_time_source', None), '_clock_sub',
                                              None) for node in self.nodes) if c is not None}
        for sub in lists['subscriptions']:
            if isinstance(sub.callback_group, NeverRun) and \
                    sub.callback_group is not self._fast_group:
                continue                  # its owner takes what it wants (client.Latest)
            stack.enter_context(sub.handle)
            if id(sub) in clock_subs:
                # The sim-time source's /clock: taken at the start of every round instead of
                # waking the node. It arrives beside the plant's samples of the same step, so
                # waiting on it cost each node one more wake-up per step (~0.5 ms of CPU).
                if sub.callback_group is not self._fast_group:
                    self._fast_group.add_entity(sub)
                    sub.callback_group = self._fast_group
                polled.append((sub.handle, sub))
                continue
            if inspect.iscoroutinefunction(sub.callback):
                fast.append((sub.handle, sub, None))      # rclpy's executor runs this one
                continue
            if sub.callback_group is not self._fast_group:
                self._fast_group.add_entity(sub)
                sub.callback_group = self._fast_group
            fast.append((sub.handle, sub, sub.callback))
        fast_timers, slow_timers = [], []
        for t in lists['timers']:
            stack.enter_context(t.handle)
            if inspect.iscoroutinefunction(t.callback):
                slow_timers.append(t)
                continue
            if t.callback_group is not self._fast_group:
                self._fast_group.add_entity(t)
                t.callback_group = self._fast_group
            fast_timers.append(t)
        lists['timers'] = slow_timers
        for kind in ('clients', 'services', 'guards'):
            for e in lists[kind]:
                stack.enter_context(e.handle)
        count = NumberOfEntities(len(fast), len(lists['guards']), len(lists['timers']) +
                                 len(fast_timers),
                                 len(lists['clients']), len(lists['services']))
        for w in lists['waitables']:
            stack.enter_context(w)
            count += w.get_num_entities()
        stack.enter_context(self.context.handle)
        self._wait_set = _rclpy.WaitSet(
            count.num_subscriptions, count.num_guard_conditions, count.num_timers,
            count.num_clients, count.num_services, count.num_events, self.context.handle)
        self._stack = stack
        self._fast = fast
        self._polled = polled
        self._fast_timers = fast_timers
        self._others = lists
        self._node_guards = node_guards
        self._signature = signature

    def _release(self) -> None:
        if self._stack is not None:
            self._stack.close()
        self._stack = None
        self._wait_set = None
        self._signature = None


def taker(sub: Any, *, with_info: bool = False) -> Callable[[], Any] | None:
    """A function taking the next queued message of ``sub`` (None when empty), or None.

    The message is as the subscription delivers it (serialized bytes for a raw one); with
    ``with_info`` the function returns ``(message, message info)``, whose
    ``received_timestamp`` says when the middleware received it.

    For a callback that must first see what another subscription has already been delivered
    (the footswitches of the same step, a safety status published before the sample it is
    about to answer): it uses the call rclpy's executor itself makes
    (``handle.take_message``); without it (another rclpy) messages simply arrive through the
    subscription callback.
    """
    take = getattr(sub.handle, 'take_message', None)
    if take is None:
        return None

    def take_next() -> Any:
        with sub.handle:
            got = take(sub.msg_type, sub.raw)
        return got if got is None or with_info else got[0]
    return take_next
