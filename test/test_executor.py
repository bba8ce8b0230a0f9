"""The lean spin of the nodes (pam_pogo_common.executor): everything rclpy's executor runs, runs.

In this process: a node with a 500 Hz subscription (the fast path), a timer, a plain and a
coroutine service (the coroutine awaits a timer-completed future, as a lifecycle activation
waiting for its inputs does), a client whose response arrives in a done callback, a guard
condition, a subscription destroyed and one created at run time, and a managed node brought
through configure and activate by a waiting change_state.
"""
from __future__ import annotations

import threading
import time

import pytest
import rclpy
from lifecycle_msgs.srv import ChangeState
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from std_msgs.msg import Int64
from std_srvs.srv import Trigger

from pam_pogo_common import qos
from pam_pogo_common.executor import LeanExecutor
from pam_pogo_common.lifecycle import ManagedNode

pytestmark = pytest.mark.graph   # DDS in this process

# Deep enough on both sides that a burst of 200 loses nothing: delivery is under test here.
DEEP = QoSProfile(depth=500, reliability=ReliabilityPolicy.RELIABLE)


def _spin_in_thread(executor, stop: threading.Event) -> threading.Thread:
    def run() -> None:
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.01)
    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


def _lean_and_feeder(node, feeder, ctx):
    """The node under test on a LeanExecutor (spun by the test), its feeder spinning on a
    SingleThreadedExecutor in a thread: (lean, feeder executor, stop event, thread)."""
    ex = LeanExecutor(node)
    feeder_ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
    feeder_ex.add_node(feeder)
    stop = threading.Event()
    return ex, feeder_ex, stop, _spin_in_thread(feeder_ex, stop)


def _stop(stop: threading.Event, thread: threading.Thread, executors, nodes) -> None:
    """End _spin_in_thread's spin, then the executors and the nodes."""
    stop.set()
    thread.join(2.0)
    for ex in executors:
        ex.shutdown()
    for node in nodes:
        node.destroy_node()


@pytest.fixture
def ctx(domain_id):
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=domain_id)
    yield context
    rclpy.try_shutdown(context=context)


def spin_until(ex: LeanExecutor, predicate, timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, 'timed out'
        ex.spin_once(timeout_sec=0.05)


def test_every_kind_of_entity_is_served(ctx):
    node = Node('lean_subject', context=ctx)
    feeder = Node('lean_feeder', context=ctx)
    got: list[int] = []
    fired = {'timer': 0, 'guard': 0}
    node.create_subscription(Int64, '/lean/x', lambda m: got.append(m.data), DEEP)
    steady = Clock(clock_type=ClockType.STEADY_TIME)
    node.create_timer(0.01, lambda: fired.__setitem__('timer', fired['timer'] + 1), clock=steady)

    def plain(req, res):
        res.success, res.message = True, 'plain'
        return res

    # The coroutine and the timer it awaits in a reentrant group: in the default (mutually
    # exclusive) one the waiting coroutine would hold the timer off (with any executor).
    group = ReentrantCallbackGroup()

    async def waiting(req, res):
        done = Future()
        t = node.create_timer(0.05, lambda: done.done() or done.set_result(None), clock=steady,
                              callback_group=group)
        await done
        node.destroy_timer(t)
        res.success, res.message = True, 'waited'
        return res
    node.create_service(Trigger, '/lean/plain', plain)
    node.create_service(Trigger, '/lean/waiting', waiting, callback_group=group)
    guard = node.create_guard_condition(lambda: fired.__setitem__('guard', fired['guard'] + 1))
    pub = feeder.create_publisher(Int64, '/lean/x', DEEP)
    caller = feeder.create_client(Trigger, '/lean/plain')
    waiter = feeder.create_client(Trigger, '/lean/waiting')
    ex, feeder_ex, stop, thread = _lean_and_feeder(node, feeder, ctx)
    try:
        spin_until(ex, lambda: pub.get_subscription_count() > 0 and caller.service_is_ready()
                   and waiter.service_is_ready())
        for i in range(200):
            pub.publish(Int64(data=i))
        spin_until(ex, lambda: len(got) == 200)
        assert got == list(range(200)) and ex.stats['fast'] >= 200
        answers: list[str] = []
        caller.call_async(Trigger.Request()).add_done_callback(
            lambda f: answers.append(f.result().message))
        waiter.call_async(Trigger.Request()).add_done_callback(
            lambda f: answers.append(f.result().message))
        spin_until(ex, lambda: len(answers) == 2)
        assert sorted(answers) == ['plain', 'waited']
        guard.trigger()
        spin_until(ex, lambda: fired['guard'] == 1)
        spin_until(ex, lambda: fired['timer'] >= 5)
        # Entities made and destroyed at run time: the kept wait set follows.
        node.destroy_subscription(next(iter(node.subscriptions)))
        later: list[int] = []
        node.create_subscription(Int64, '/lean/y', lambda m: later.append(m.data), qos.LOOP)
        pub_y = feeder.create_publisher(Int64, '/lean/y', qos.LOOP)
        spin_until(ex, lambda: pub_y.get_subscription_count() > 0)
        pub_y.publish(Int64(data=7))
        pub.publish(Int64(data=999))
        spin_until(ex, lambda: later == [7])
        ex.spin_once(timeout_sec=0.1)
        assert 999 not in got
    finally:
        _stop(stop, thread, (ex, feeder_ex), (node, feeder))


def test_a_managed_node_activates_through_a_waiting_change_state(ctx):
    """The activation waits (a coroutine) for an input that arrives only later."""
    node = ManagedNode('lean_managed', context=ctx)

    def configure() -> None:
        node.add_input(Int64, '/lean/in', lambda m: None, qos.LOOP)
    node.configure_node = configure
    feeder = Node('lean_manager', context=ctx)
    change = feeder.create_client(ChangeState, '/lean_managed/change_state')
    pub = feeder.create_publisher(Int64, '/lean/in', qos.LOOP)
    ex, feeder_ex, stop, thread = _lean_and_feeder(node, feeder, ctx)
    try:
        spin_until(ex, change.service_is_ready)
        results: list[bool] = []
        for label in ('configure', 'activate'):
            req = ChangeState.Request()
            req.transition.label = label
            change.call_async(req).add_done_callback(lambda f: results.append(f.result().success))
            if label == 'activate':
                t0 = time.monotonic()
                while time.monotonic() - t0 < 0.3:      # the activation is waiting meanwhile
                    ex.spin_once(timeout_sec=0.02)
                assert len(results) == 1
                spin_until(ex, lambda: pub.get_subscription_count() > 0)
                pub.publish(Int64(data=1))
            spin_until(ex, lambda: len(results) == (1 if label == 'configure' else 2))
        assert results == [True, True] and node.lifecycle_state == 'active'
    finally:
        _stop(stop, thread, (ex, feeder_ex), (node, feeder))


def test_the_sim_clock_is_taken_first_and_polled_subscriptions_are_left_alone(ctx):
    """The time source's /clock does not get a dispatch of its own: it is taken at the start of
    a round, so a sample of the same step already sees its time; a subscription in a foreign
    never-run group (client.Latest) keeps its queue for its owner."""
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock as ClockMsg

    from pam_pogo_common.executor import NeverRun, taker
    node = Node('lean_sim', context=ctx,
                parameter_overrides=[Parameter('use_sim_time', Parameter.Type.BOOL, True)])
    feeder = Node('lean_sim_feeder', context=ctx)
    seen: list[tuple[int, int]] = []          # (sample, node's sim time when it was handled)
    node.create_subscription(
        Int64, '/lean/step', lambda m: seen.append((m.data, node.get_clock().now().nanoseconds)),
        DEEP)
    polled = node.create_subscription(Int64, '/lean/polled', lambda m: seen.append((-1, 0)),
                                      DEEP, callback_group=NeverRun())
    clock_pub = feeder.create_publisher(ClockMsg, '/clock', DEEP)
    step_pub = feeder.create_publisher(Int64, '/lean/step', DEEP)
    polled_pub = feeder.create_publisher(Int64, '/lean/polled', DEEP)
    ex = LeanExecutor(node)
    clock_sub = node._time_source._clock_sub
    try:
        spin_until(ex, lambda: clock_sub.get_publisher_count() and
                   step_pub.get_subscription_count() and polled_pub.get_subscription_count())
        for k in range(1, 21):
            msg = ClockMsg()
            msg.clock.nanosec = k * 2_000_000
            clock_pub.publish(msg)
            polled_pub.publish(Int64(data=k))
            # The step's sample only once its /clock is queued here, as the plant's stream
            # follows its /clock.
            time.sleep(0.005)
            step_pub.publish(Int64(data=k))
            spin_until(ex, lambda: len(seen) >= k)
        assert seen == [(k, k * 2_000_000) for k in range(1, 21)]
        assert ex.stats['fast'] == 20            # the samples; /clock was never dispatched
        take = taker(polled)
        left = []
        while (m := take()) is not None:
            left.append(m.data)
        assert left == list(range(1, 21))
    finally:
        ex.shutdown()
        node.destroy_node()
        feeder.destroy_node()
