"""The QoS each node asks for on the 500 Hz streams, read from the nodes' own live endpoints
(discovery does not carry a reader's keep-last depth: `ros2 topic info -v` shows UNKNOWN; what
a remote client does see is checked on the running graph in test_safety_faults.py)."""
from __future__ import annotations

import pytest
from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy

from pam_pogo_core import topics
from pam_pogo_core.config import resolve

pytestmark = pytest.mark.graph      # DDS participants in this process

# (node, topic) -> the keep-last depth its subscription keeps (docs/ARCHITECTURE.md, "Streams
# a late joiner must not miss"): the loop's own readers the newest sample, the others 10.
READERS = {
    ('kinematics', topics.CYLINDER_STATES): 1,
    ('controller', topics.KINEMATIC_STATE): 1,
    ('controller', topics.REFERENCE): 10,
    ('replay', topics.KINEMATIC_STATE): 10,
    ('replay', topics.FOOTSWITCHES): 10,
    ('safety', topics.KINEMATIC_STATE): 10,
    ('safety', topics.CONTROLLER_STATUS): 10,
    ('plant', topics.VALVE_COMMANDS): 10,
    ('plant', topics.SAFETY_HEARTBEAT): 10,
}
WRITERS = {('plant', topics.CYLINDER_STATES), ('kinematics', topics.KINEMATIC_STATE),
           ('controller', topics.VALVE_COMMANDS), ('replay', topics.REFERENCE),
           ('safety', topics.SAFETY_HEARTBEAT)}


def test_each_node_keeps_the_documented_history_on_the_500hz_streams(domain_id):
    import rclpy

    from pam_pogo_common.launcher import COMPONENTS
    from pam_pogo_common.lifecycle import SUCCESS
    from pam_pogo_control.container import component
    names = sorted({n for n, _ in READERS} | {n for n, _ in WRITERS})
    files = []
    for n in names:
        files += ['--params-file', str(resolve(f'{n}.yaml'))]
    rclpy.init(args=['test', '--ros-args', *files], domain_id=domain_id)
    nodes = {}
    try:
        for n in names:
            assert n in COMPONENTS
            node = nodes[n] = component(n)()
            assert node.trigger('configure') == SUCCESS, n
        for (n, topic), depth in READERS.items():
            subs = [s for s in nodes[n].subscriptions if s.topic_name == topic]
            assert len(subs) == 1, (n, topic)
            q = subs[0].qos_profile
            assert (q.history, q.depth, q.reliability, q.durability) == (
                HistoryPolicy.KEEP_LAST, depth, ReliabilityPolicy.RELIABLE,
                DurabilityPolicy.VOLATILE), (n, topic, q.depth)
        for n, topic in WRITERS:
            pubs = [p for p in nodes[n].publishers if p.topic_name == topic]
            assert len(pubs) == 1, (n, topic)
            assert (pubs[0].qos_profile.depth, pubs[0].qos_profile.reliability) == (
                2000, ReliabilityPolicy.RELIABLE), (n, topic)
    finally:
        for node in nodes.values():
            node.destroy_node()
        rclpy.shutdown()


def test_the_recorder_asks_every_stream_for_its_queue_depth():
    """The recorder keeps every sample: its stream subscriptions ask for ``queue_depth``
    (2000, config/recorder.yaml), reliable if the writer offers it, and count what they
    miss from the writers' sequence numbers (test_recorder_drain.py)."""
    from pam_pogo_common import qos
    from pam_pogo_control.recorder_node import qos_from_rclpy, request_qos
    from pam_pogo_core.config import load_yaml
    depth = load_yaml('recorder.yaml')['recorder']['ros__parameters']['queue_depth']
    assert depth == 2000
    q = request_qos([qos_from_rclpy(qos.LOOP_WRITER)], depth)
    assert (q.history, q.depth, q.reliability, q.durability) == (
        HistoryPolicy.KEEP_LAST, 2000, ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE)
