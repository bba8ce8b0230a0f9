"""The background client node of the CLI tools and the tests (pam_pogo_common.client)."""
from __future__ import annotations

import sys
import time

import pytest
from std_msgs.msg import Empty

pytestmark = pytest.mark.graph   # talks DDS (not in make test-quick)


def test_entities_destroyed_from_the_callers_thread_do_not_end_the_spin(domain_id):
    """A publisher created and destroyed by the caller while the spin thread waits (a test's
    stray writer): the spin goes on, and the node still answers."""
    from pam_pogo_common.client import BackgroundNode
    with BackgroundNode('client_churn', domain_id=domain_id) as bg:
        got = []
        bg.node.create_subscription(Empty, '/churn/echo', lambda m: got.append(m), 10)
        echo = bg.node.create_publisher(Empty, '/churn/echo', 10)
        ticks = []
        bg.node.create_timer(0.0005, lambda: ticks.append(1))   # the spin rebuilds its wait
        end = time.monotonic() + 2.0                             # set all the time
        interval = sys.getswitchinterval()
        sys.setswitchinterval(1e-6)     # the two threads interleave at every few bytecodes
        try:
            while time.monotonic() < end and bg._thread.is_alive():
                pub = bg.node.create_publisher(Empty, '/churn/stray', 10)
                bg.node.destroy_publisher(pub)
        finally:
            sys.setswitchinterval(interval)
        assert bg._thread.is_alive()
        bg.wait_for(lambda: echo.get_subscription_count() > 0, 10.0, 'the echo matched')
        echo.publish(Empty())
        bg.wait_for(lambda: got, 10.0, 'the echo delivered by the spin thread')


def test_latest_is_taken_only_when_polled_and_gives_the_newest(domain_id):
    """A polled subscription (the protocol driver's view of /clock): the spin thread never takes
    its messages, a poll takes what is queued and returns the newest, and keeps it after."""
    from rclpy.qos import QoSProfile
    from std_msgs.msg import Int32

    from pam_pogo_common.client import BackgroundNode
    with BackgroundNode('client_latest', domain_id=domain_id) as bg:
        latest = bg.latest(Int32, '/latest/count', QoSProfile(depth=10))
        pub = bg.node.create_publisher(Int32, '/latest/count', QoSProfile(depth=10))
        bg.wait_for(lambda: latest.get_publisher_count() > 0, 10.0, 'the writer matched')
        assert latest.poll() is None
        for i in range(5):
            pub.publish(Int32(data=i))
        time.sleep(0.5)                       # the spin thread runs meanwhile: takes nothing
        assert bg.wait_for(lambda: (m := latest.poll()) is not None and m.data == 4 and m,
                           10.0, 'the newest sample').data == 4
        assert latest.poll().data == 4        # nothing new queued: the last one stays
        pub.publish(Int32(data=5))
        bg.wait_for(lambda: latest.poll().data == 5, 10.0, 'the next sample')
