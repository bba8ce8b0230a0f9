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
