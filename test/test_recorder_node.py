"""Recorder node: every message at full rate, session metadata, refusals, SIGKILL + recover, a
late writer's session events, play back. (The recorder in a whole lockstep session, analysed
end to end, is checked on the protocol's session bag: test/test_protocol.py.)"""
from __future__ import annotations

import json
import os
import signal
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.highlevel import AnyReader

from pam_pogo_common import qos
from pam_pogo_common.launcher import Graph, NodeSpec
from pam_pogo_core import bag, topics
from pam_pogo_core.config import resolve
from rostest_helpers import TestClient

pytestmark = pytest.mark.graph   # node processes over DDS (not in make test-quick)

RATE_HZ = 500.0
# The graph's 500 Hz streams (ARCHITECTURE.md), each with a step counter or a clock to check.
LOOP_TOPICS = {
    topics.CYLINDER_STATES: 'CylinderStates', topics.FOOTSWITCHES: 'Footswitches',
    topics.VALVE_COMMANDS: 'ValveCommands', topics.SAFETY_HEARTBEAT: 'Heartbeat',
    topics.GROUND_TRUTH: 'GroundTruth', topics.KINEMATIC_STATE: 'KinematicState',
    topics.REFERENCE: 'ReferenceState', topics.GAIT_PHASE: 'GaitPhase',
    topics.CONTROLLER_STATUS: 'ControllerStatus', topics.CLOCK: 'Clock',
}


def recorder_graph(domain_id: int, tmp_path: Path, **params: Any) -> Graph:
    p = {'output_root': str(tmp_path / 'sessions'), 'flush_period_s': 0.5,
         'split_duration_s': 4.0}
    p.update(params)
    return Graph([NodeSpec('recorder', 'pam_pogo_control', 'recorder',
                           [resolve('recorder.yaml')], p)],
                 domain_id=domain_id, time_mode='realtime', log_dir=tmp_path / 'logs')


# Test-run marker: every header carries it in frame_id and /clock is offset by a per-run base,
# so messages of another test that happened to draw the same ROS domain are told apart.
TOKEN = f'rec{os.getpid()}_{time.time_ns() % 10**9}'
CLOCK_BASE_S = 1_000_000 * (1 + os.getpid() % 1000)
# The writer keeps 2000 samples for reliable repair. With LOOP's depth 10 a 20 ms stall of the
# receiving process on a loaded machine makes DDS drop samples before any subscriber sees them
# (see bench_recorder for LOOP itself); this test isolates what the recorder itself loses.
DEEP = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=2000,
                  reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


class Publisher:
    """Publishes one message per topic every 2 ms from a thread, counting what it sent."""

    def __init__(self, client: TestClient, names: dict[str, str], profile: Any = DEEP,
                 limit: int | None = None) -> None:
        """``limit``: publish that many steps, then stop by itself (``done`` is set)."""
        import pam_pogo_msgs.msg as m
        from rosgraph_msgs.msg import Clock
        self.pubs = {}
        self.msgs = {}
        for topic, cls_name in names.items():
            cls = Clock if cls_name == 'Clock' else getattr(m, cls_name)
            self.pubs[topic] = client.node.create_publisher(cls, topic, profile)
            self.msgs[topic] = cls()
            if hasattr(self.msgs[topic], 'header'):
                self.msgs[topic].header.frame_id = TOKEN
        self.sent = {t: 0 for t in names}
        self.limit = limit
        self.done = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def wait_matched(self, client: TestClient, timeout: float = 30.0) -> None:
        client.wait_for(lambda: all(p.get_subscription_count() > 0 for p in self.pubs.values()),
                        timeout, 'the recorder to subscribe to every topic')

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        k = 0
        nxt = time.monotonic()
        while not self._stop.is_set() and (self.limit is None or k < self.limit):
            for topic, pub in self.pubs.items():
                msg = self.msgs[topic]
                if hasattr(msg, 'step'):
                    msg.step = k
                    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 2_000_000,
                                                                            1_000_000_000)
                else:
                    msg.clock.sec, msg.clock.nanosec = divmod(
                        CLOCK_BASE_S * 1_000_000_000 + k * 2_000_000, 1_000_000_000)
                pub.publish(msg)
                self.sent[topic] += 1
            k += 1
            nxt += 1.0 / RATE_HZ
            delay = nxt - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        self.done.set()

    def stop(self, *, acked: bool = True) -> None:
        """Stop publishing and (``acked``) wait until the recorder has every sample in its
        queues (each writer's samples acknowledged by its reliable reader; repair after a stall
        can take a few of the writer's 3 s heartbeats): what a stop called next must find."""
        self._stop.set()
        self._thread.join(timeout=5.0)
        for topic, pub in self.pubs.items() if acked else ():
            assert pub.wait_for_all_acked(Duration(seconds=30.0)), \
                f'{topic}: the recorder has not acknowledged every sample'


def steps_per_topic(path: Path) -> dict[str, list[int]]:
    """Step numbers of this run's messages per topic (other runs' messages left out)."""
    out: dict[str, list[int]] = {}
    with AnyReader([path]) as reader:
        for conn, _, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            if hasattr(msg, 'step') and msg.header.frame_id == TOKEN:
                out.setdefault(conn.topic, []).append(int(msg.step))
            elif conn.topic == topics.CLOCK and msg.clock.sec >= CLOCK_BASE_S:
                out.setdefault(conn.topic, []).append(
                    (msg.clock.sec * 1_000_000_000 + msg.clock.nanosec
                     - CLOCK_BASE_S * 1_000_000_000) // 2_000_000)
    return out


def call(client: TestClient, srv: Any, name: str, req: Any) -> Any:
    return client.call(srv, name, req, timeout=30.0)


def start_recording(client: TestClient, pub: Publisher, subject: str) -> Any:
    """Start a session of ``subject`` and wait until the recorder takes every stream of ``pub``
    (which then may start); returns the StartSession response."""
    from pam_pogo_msgs.srv import StartSession
    res = call(client, StartSession, topics.RECORDER_START, StartSession.Request(subject=subject))
    assert res.success, res.message
    pub.wait_matched(client)
    return res


@pytest.mark.solo        # wall-clock rate: a second test file beside it slows the recorder
def test_records_every_message_at_full_rate_with_session_metadata(domain_id: int,
                                                                   tmp_path: Path) -> None:
    from pam_pogo_msgs.msg import ModeState, SafetyStatus, SessionEvent
    from pam_pogo_msgs.srv import StartSession
    from rcl_interfaces.msg import ParameterDescriptor
    from std_srvs.srv import Trigger
    taken = tmp_path / 'taken'
    taken.mkdir()
    (taken / 'keep.txt').write_text('mine')
    recorded = sorted(LOOP_TOPICS) + [topics.SAFETY_STATUS, topics.MODE, topics.SESSION_EVENTS]
    with recorder_graph(domain_id, tmp_path, topics=recorded) as graph, \
            TestClient('subject_station', domain_id=domain_id) as client:
        client.node.declare_parameter('treadmill_speed_mps', 0.89,
                                      ParameterDescriptor(description='test marker'))
        latched = client.node.create_publisher(SafetyStatus, topics.SAFETY_STATUS, qos.LATCHED)
        latched.publish(SafetyStatus(state=SafetyStatus.STATE_ARMED, message=TOKEN))
        mode = client.node.create_publisher(ModeState, topics.MODE, qos.LATCHED)
        mode.publish(ModeState(mode='backdrive', message=TOKEN))
        events = client.node.create_publisher(SessionEvent, topics.SESSION_EVENTS,
                                              qos.SESSION_EVENTS)
        pub = Publisher(client, LOOP_TOPICS)
        # Between sessions the recorder follows only latched topics (the mode, not the streams).
        client.wait_for(lambda: mode.get_subscription_count() > 0, 30.0, 'latched subscription')
        time.sleep(1.5)                   # a few discovery periods: the streams are known
        assert all(p.get_subscription_count() == 0 for p in pub.pubs.values())
        assert not call(client, Trigger, topics.RECORDER_STOP, Trigger.Request()).success
        res = call(client, StartSession, topics.RECORDER_START,
                   StartSession.Request(output_dir=str(taken), subject='SCI2'))
        assert not res.success and 'exists' in res.message
        assert [p.name for p in taken.iterdir()] == ['keep.txt']
        res = call(client, StartSession, topics.RECORDER_START,
                   StartSession.Request(subject='SCI2', notes='full-rate test'))
        assert res.success, res.message
        path = Path(res.bag_path)
        assert path.parent == tmp_path / 'sessions' and path.name.startswith('SCI2_')
        again = call(client, StartSession, topics.RECORDER_START,
                     StartSession.Request(subject='X'))
        assert not again.success and 'running' in again.message
        pub.wait_matched(client)
        client.wait_for(lambda: events.get_subscription_count() > 0, 30.0, 'event subscription')
        pub.start()
        time.sleep(1.0)
        events.publish(SessionEvent(kind='condition_start', label='C', detail=TOKEN))
        time.sleep(2.0)
        mode.publish(ModeState(mode='replay', sync=True, message=TOKEN))
        time.sleep(2.0)
        events.publish(SessionEvent(kind='condition_end', label='C', detail=TOKEN))
        time.sleep(3.0)
        pub.stop()
        res = call(client, Trigger, topics.RECORDER_STOP, Trigger.Request())
        assert res.success, res.message
        client.wait_for(lambda: all(p.get_subscription_count() == 0 for p in pub.pubs.values()),
                        30.0, 'the recorder to leave the streams after the session')
        assert mode.get_subscription_count() > 0
        assert not graph.poll(), graph.log_tail('recorder')
    sent = pub.sent
    assert min(sent.values()) >= 3000          # at least 6 s at 500 Hz on every topic
    got = steps_per_topic(path)
    for topic, n in sent.items():
        # Nothing lost: every published sample, in order, exactly once.
        assert got[topic] == list(range(n)), (topic, n, len(got.get(topic, [])))
    info = bag.read_metadata(path)
    assert len(info['relative_file_paths']) >= 2             # split every 4 s of recording
    assert {t['topic_metadata']['name'] for t in info['topics_with_message_count']} == \
        set(recorded)                                        # the configured set, no more
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in info['topics_with_message_count']}
    received = json.loads(info['custom_data']['received_counts'])
    for topic, n in sent.items():
        assert counts[topic] >= n and received[topic] == counts[topic]
    assert json.loads(info['custom_data']['missed_counts']) == {}   # and it says so
    by_name = {t['topic_metadata']['name']: t['topic_metadata']
               for t in info['topics_with_message_count']}
    assert by_name[topics.SAFETY_STATUS]['offered_qos_profiles'][0]['durability'] == \
        'transient_local'
    assert by_name[topics.KINEMATIC_STATE]['offered_qos_profiles'][0]['reliability'] == \
        'reliable'
    assert by_name[topics.KINEMATIC_STATE]['type_description_hash'].startswith('RIHS01_')
    with AnyReader([path]) as reader:                       # latched before the start
        status = [reader.deserialize(raw, c.msgtype).message for c, _, raw in reader.messages()
                  if c.topic == topics.SAFETY_STATUS]
    assert TOKEN in status
    custom = info['custom_data']
    assert custom['subject'] == 'SCI2' and custom['notes'] == 'full-rate test'
    assert custom['git_revision'] not in ('', 'unknown')
    mine = [e for e in json.loads(custom['events']) if e['detail'] == TOKEN]
    assert [(e['kind'], e['label']) for e in mine] == [('condition_start', 'C'),
                                                       ('condition_end', 'C')]
    conds = [c for c in json.loads(custom['conditions']) if c['start_ns'] == mine[0]['t_ns']]
    assert conds and conds[0]['label'] == 'C' and conds[0]['end_ns'] == mine[1]['t_ns']
    modes = [m['mode'] for m in json.loads(custom['mode_changes']) if m['message'] == TOKEN]
    assert modes == ['backdrive', 'replay']
    # System time: each sample is logged when it was received, inside the session's span.
    start_ns = int(float(custom['session_start_unix_s']) * 1e9)
    end_ns = int(float(custom['session_end_unix_s']) * 1e9)
    logged = [m.log_time_ns for m in bag.BagReader(path).messages([topics.KINEMATIC_STATE])]
    assert start_ns - 10**9 < min(logged) and max(logged) < end_ns, (start_ns, end_ns)
    assert max(logged) - min(logged) > 5e9            # spread over the 7 s it was published
    params = json.loads(custom['parameters'])
    assert params['/subject_station']['treadmill_speed_mps'] == 0.89
    assert params['/recorder']['flush_period_s'] == 0.5
    assert params['/recorder']['topics'] == recorded


def test_in_sim_time_each_sample_is_logged_at_the_clock_received_before_it(
        domain_id: int, tmp_path: Path) -> None:
    """The recorder takes its queues in batches (``drain_period_s``); with sim time a sample is
    still logged at the sim time of the newest /clock received before it, i.e. its own step's
    (the publisher sends each step's /clock first), not at the time of the batch."""
    from std_srvs.srv import Trigger
    streams = {topics.CLOCK: 'Clock', topics.KINEMATIC_STATE: 'KinematicState'}
    with recorder_graph(domain_id, tmp_path, topics=list(streams), use_sim_time=True,
                        drain_period_s=0.1) as graph, \
            TestClient('sim_time_station', domain_id=domain_id) as client:
        pub = Publisher(client, streams)
        res = start_recording(client, pub, 'SIM')
        pub.start()
        time.sleep(2.0)
        pub.stop()
        res2 = call(client, Trigger, topics.RECORDER_STOP, Trigger.Request())
        assert res2.success, res2.message
        assert not graph.poll(), graph.log_tail('recorder')
    steps = steps_per_topic(Path(res.bag_path))[topics.KINEMATIC_STATE]
    logged = [m.log_time_ns for m in bag.BagReader(Path(res.bag_path)).messages(
        [topics.KINEMATIC_STATE])]
    assert len(steps) == len(logged) and len(steps) > 500
    lag = [(CLOCK_BASE_S * 1_000_000_000 + k * 2_000_000 - t) // 2_000_000
           for k, t in zip(steps, logged)]
    # Logged at its own step's clock as a rule. The two topics' reception order is not
    # guaranteed (under load a sample can be received a few steps before its /clock), so the
    # bound for every sample is half a batch: the batch's time would log a 0.1 s batch's (50
    # steps') samples 0-50 steps late, the median half a batch.
    assert all(abs(d) < 25 for d in lag), sorted(set(lag))
    assert lag.count(0) > 0.5 * len(lag), sorted(set(lag))


def test_samples_a_too_shallow_queue_dropped_are_counted_in_the_bag(
        domain_id: int, tmp_path: Path) -> None:
    """A queue of 10 drained every 0.5 s at 500 Hz: DDS replaces the oldest samples (silently,
    the writer's history cannot repair a sample the reader accepted and then dropped); the
    recorder counts each stream's missing samples from the writer's sequence numbers, in its
    stop message and the bag's ``missed_counts``, exactly the ones not in the bag."""
    from std_srvs.srv import Trigger
    streams = {topics.KINEMATIC_STATE: 'KinematicState', topics.FOOTSWITCHES: 'Footswitches'}
    with recorder_graph(domain_id, tmp_path, topics=list(streams), queue_depth=10,
                        drain_period_s=0.5) as graph, \
            TestClient('shallow_station', domain_id=domain_id) as client:
        pub = Publisher(client, streams, limit=1000)
        res = start_recording(client, pub, 'SHALLOW')
        pub.start()
        assert pub.done.wait(30.0)
        pub.stop()                               # every sample in the recorder's queues
        res2 = call(client, Trigger, topics.RECORDER_STOP, Trigger.Request())
        assert res2.success, res2.message
        assert not graph.poll(), graph.log_tail('recorder')
    got = steps_per_topic(Path(res.bag_path))
    missed = json.loads(bag.read_metadata(Path(res.bag_path))['custom_data']['missed_counts'])
    for topic in streams:
        steps = got[topic]
        assert steps == sorted(steps) and len(set(steps)) == len(steps), topic
        # From the first sample the recorder got to the last, every one is in the bag or
        # counted as missed.
        assert steps[-1] == pub.sent[topic] - 1, topic
        assert missed.get(topic, 0) == steps[-1] - steps[0] + 1 - len(steps), (topic, missed)
        assert missed[topic] > 100, missed     # the queue did overflow
    assert 'never received' in res2.message, res2.message


def test_a_recorder_stopped_for_two_seconds_is_repaired_from_the_writers_history(
        domain_id: int, tmp_path: Path) -> None:
    """The graph's stream writers (qos.LOOP_WRITER) keep enough history that a recorder which
    lost samples while it could not run (SIGSTOP for 2 s: DDS drops what its transport cannot
    hand over) gets every one of them back by reliable repair, which waits for the writer's
    next heartbeat (every 3 s) and, after a stall this long on a loaded machine, may take a
    few rounds."""
    from std_srvs.srv import Trigger
    with recorder_graph(domain_id, tmp_path, topics=sorted(LOOP_TOPICS)) as graph, \
            TestClient('starved_station', domain_id=domain_id) as client:
        # 3.5 s at 500 Hz, counted, not timed: all of it fits the writers' 2000 samples however
        # long this process itself is held up.
        pub = Publisher(client, LOOP_TOPICS, profile=qos.LOOP_WRITER, limit=1750)
        res = start_recording(client, pub, 'STARVED')
        pid = graph.procs['recorder'].pid
        pub.start()
        client.wait_for(lambda: min(pub.sent.values()) >= 500, 30.0, '1 s of samples')
        os.kill(pid, signal.SIGSTOP)
        try:
            pub.done.wait(2.0)
        finally:
            os.kill(pid, signal.SIGCONT)
        assert pub.done.wait(30.0)
        pub.stop()                       # every sample repaired into the recorder's queues
        res2 = call(client, Trigger, topics.RECORDER_STOP, Trigger.Request())
        assert res2.success, res2.message
        assert not graph.poll(), graph.log_tail('recorder')
    sent = pub.sent
    assert set(sent.values()) == {1750}        # all of it still in the writers' history
    got = steps_per_topic(Path(res.bag_path))
    for topic, n in sent.items():
        assert got.get(topic) == list(range(n)), (topic, n, len(got.get(topic, [])))


def test_an_event_sent_before_the_recorder_found_its_writer_is_recorded(domain_id: int,
                                                                        tmp_path: Path) -> None:
    """/session/events is transient-local: a session event published before the recorder
    discovered its publisher (here: discovery only every 2 s) is still in the session's bag,
    and the history of before the session is not."""
    from pam_pogo_msgs.msg import SessionEvent
    from pam_pogo_msgs.srv import StartSession
    from std_srvs.srv import Trigger
    with recorder_graph(domain_id, tmp_path, discovery_period_s=2.0), \
            TestClient('late_events', domain_id=domain_id) as client:
        def event(kind: str, label: str) -> SessionEvent:
            ev = SessionEvent(kind=kind, label=label, detail=TOKEN)
            ev.header.stamp = client.node.get_clock().now().to_msg()
            return ev
        old = client.node.create_publisher(SessionEvent, topics.SESSION_EVENTS,
                                           qos.SESSION_EVENTS)
        old.publish(event('note', 'before the session'))
        client.wait_for(lambda: old.get_subscription_count() > 0, 30.0,
                        'the recorder to follow the events topic')
        res = call(client, StartSession, topics.RECORDER_START,
                   StartSession.Request(subject='LATE'))
        assert res.success, res.message
        # A writer the recorder has not discovered (its next look is up to 2 s away): the
        # event goes out before anyone listens to this writer, and is still recorded.
        events = client.node.create_publisher(SessionEvent, topics.SESSION_EVENTS,
                                              qos.SESSION_EVENTS)
        events.publish(event('condition_start', 'A'))
        client.wait_for(lambda: events.get_subscription_count() > 0, 30.0,
                        'the recorder to find the new events publisher')
        events.publish(event('condition_end', 'A'))
        # Acknowledged, then stop at once (as the protocol does): the recorder records what it
        # has received even if its executor has not delivered it yet.
        assert events.wait_for_all_acked(Duration(seconds=30.0))
        res = call(client, Trigger, topics.RECORDER_STOP, Trigger.Request())
        assert res.success, res.message
    reader = bag.BagReader(Path(tmp_path / 'sessions').glob('LATE_*').__next__())
    labels = [(e['kind'], e['label']) for e in json.loads(reader.custom_data['events'])]
    assert labels == [('condition_start', 'A'), ('condition_end', 'A')], labels


def test_sigkill_mid_session_loses_at_most_the_last_seconds(domain_id: int,
                                                            tmp_path: Path) -> None:
    three = {t: LOOP_TOPICS[t] for t in (topics.CYLINDER_STATES, topics.KINEMATIC_STATE,
                                         topics.FOOTSWITCHES)}
    graph = recorder_graph(domain_id, tmp_path, split_duration_s=2.0, flush_period_s=0.5,
                           topics=sorted(three))
    graph.start()
    try:
        graph.bring_up()
        with TestClient('killer', domain_id=domain_id) as client:
            pub = Publisher(client, three)
            client.wait_for(lambda: graph.log_tail('recorder').count('found /') >= 3, 30.0,
                            'the recorder to discover the streams')
            res = start_recording(client, pub, 'KILLED')
            pub.start()
            time.sleep(5.0)
            graph.kill('recorder', signal.SIGKILL)
            sent_at_kill = dict(pub.sent)
            pub.stop(acked=False)
    finally:
        graph.stop()
    path = Path(res.bag_path)
    # Unreadable until recovered: the open file has no summary. Unless the kill fell between
    # a split's closing of one file and the metadata naming the next: the bag on disk is then
    # complete up to the split (metadata.yaml is replaced atomically), as a reader may see it.
    try:
        bag.BagReader(path)
        readable = True
    except bag.BagError:
        readable = False
    report = bag.recover(path)
    assert report.changed or readable
    got = steps_per_topic(path)
    for topic, n in sent_at_kill.items():
        steps = got[topic]
        assert steps == list(range(len(steps))), topic   # a clean prefix
        print(f"{topic}: sent {n} before the kill, recovered {len(steps)}")
        assert len(steps) >= n - 3 * RATE_HZ, (topic, n, len(steps))   # lost < 3 s
    assert bag.read_metadata(path)['custom_data']['subject'] == 'KILLED'


@pytest.mark.solo        # wall-clock rate: a second test file beside it slows the recorder
def test_play_publishes_the_bag_serialized_with_timing_and_clock(domain_id: int,
                                                                 tmp_path: Path) -> None:
    """Record -> play (twice as fast, generated /clock) -> record again: identical bytes."""
    from pam_pogo_control.bag_cli import play
    from pam_pogo_msgs.msg import Footswitches, KinematicState, ModeState
    from pam_pogo_msgs.srv import StartSession
    from rclpy.serialization import serialize_message
    from std_srvs.srv import Trigger
    lib = bag.InterfaceLibrary.from_environment()
    src = tmp_path / 'source'
    # Topics of this run only (another test on the same domain cannot mix in).
    fsw, kin, mode = (f'/{TOKEN}/footswitches', f'/{TOKEN}/kinematic_state', f'/{TOKEN}/mode')
    sent: dict[str, list[bytes]] = {fsw: [], kin: [], mode: []}
    t0 = 987_654_000_000_000
    with bag.BagWriter(src) as w:
        w.add_topic(lib.topic(fsw, 'pam_pogo_msgs/msg/Footswitches', [bag.QosProfile()]))
        w.add_topic(lib.topic(kin, 'pam_pogo_msgs/msg/KinematicState', [bag.QosProfile()]))
        w.add_topic(lib.topic(mode, 'pam_pogo_msgs/msg/ModeState',
                              [bag.QosProfile(durability='transient_local', depth=1)]))
        data = serialize_message(ModeState(mode='replay'))
        w.write(mode, data, t0)
        sent[mode].append(data)
        for k in range(1000):                                  # 2 s at 500 Hz
            for topic, msg in ((fsw, Footswitches(step=k, right=k % 2 == 0)),
                               (kin, KinematicState(step=k))):
                data = serialize_message(msg)
                w.write(topic, data, t0 + k * 2_000_000)
                sent[topic].append(data)
    with recorder_graph(domain_id, tmp_path) as graph, \
            TestClient('player_check', domain_id=domain_id) as client:
        res = call(client, StartSession, topics.RECORDER_START,
                   StartSession.Request(subject='PLAY'))
        assert res.success, res.message
        started = time.monotonic()
        counts = play(src, rate=2.0, clock_hz=200.0, delay_s=3.0, domain_id=domain_id,
                      log=lambda *_: None)
        elapsed = time.monotonic() - started           # play returns once all is acknowledged
        res2 = call(client, Trigger, topics.RECORDER_STOP, Trigger.Request())
        assert res2.success, res2.message
        assert not graph.poll()
    assert counts == {t: len(v) for t, v in sent.items()}
    # 2 s of bag at rate 2: the player paced it over 1 s after its 3 s discovery delay, and the
    # recorder received it at that pace: 1 ms apart as a rule (its log times, the middleware's
    # reception times). The median, not the span: a player or recorder held up for a moment on
    # a loaded machine sends or receives a burst and then a gap, and keeps the pace otherwise.
    assert elapsed > 3.0 + 0.95, elapsed
    received = np.array([m.log_time_ns for m in bag.BagReader(Path(res.bag_path)).messages([fsw])])
    assert len(received) == 1000
    spacing_ms = np.median(np.diff(received)) * 1e-6
    assert 0.5 < spacing_ms < 1.5, spacing_ms
    got: dict[str, list[bytes]] = {}
    clock: list[int] = []
    with AnyReader([Path(res.bag_path)]) as reader:
        for conn, _, raw in reader.messages():
            if conn.topic == topics.CLOCK:
                c = reader.deserialize(raw, conn.msgtype).clock
                ns = c.sec * 1_000_000_000 + c.nanosec
                if t0 - 1_000_000_000 <= ns <= t0 + 10_000_000_000:      # this run's clock
                    clock.append(ns)
            elif conn.topic in sent:
                got.setdefault(conn.topic, []).append(bytes(raw))
    for topic, msgs in sent.items():
        # The very bytes, in order; Fast DDS pads a sample to a multiple of 4 bytes on the wire
        # (``ros2 bag record`` stores the same padded bytes).
        assert got[topic] == [m + b'\x00' * (-len(m) % 4) for m in msgs], topic
    assert len(clock) > 100 and clock == sorted(clock)
    assert t0 <= clock[0] and clock[-1] <= t0 + 2_000_000_000 + 50_000_000
