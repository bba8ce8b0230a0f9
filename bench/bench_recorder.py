"""Recorder throughput: the bag writer alone, the recorder node's ceiling, and a full-rate session.

Figures (one line each, ``name: value unit``):

* bag_write_cost: CPU of BagWriter.write per message (core library, no ROS).
* recorder_ceiling: messages per CPU-second the recorder node takes from 10 topics published as
  fast as possible (deep publisher history, so only the recorder limits), and its CPU per
  message, beyond its CPU with nothing to record (its drain timer's ticks, measured first:
  ``full_rate_*_recorder_idle_cpu``).
* full_rate_deep_* / full_rate_loop_*: a session of ``--duration`` seconds (default 600: the
  issue's 10-minute figure) at 500 Hz on the graph's 10 loop topics; published vs recorded,
  recorder CPU, bag size. ``deep``: publishers keep 2000 samples for reliable repair, so a loss
  is the recorder's own; ``loop``: the graph's LOOP profile (depth 10). Realtime: the default
  run takes ~22 min; ``python bench/bench_recorder.py --duration 60`` for a quick look.
* analysis_decode_rate: messages per second read and decoded from that bag (the analysis's
  reading cost).

Run on an otherwise idle machine: with LOOP's depth of 10, a receiver starved of CPU for more
than 20 ms loses samples in DDS before any subscriber (recorder or controller) sees them.
"""
from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / 'test'))

# The graph's 10 loop streams, under a namespace of this run: another graph or test that drew
# the same ROS domain cannot add messages to the counts.
_NS = f'/bench{os.getpid()}'
TOPICS = {_NS + name: typ for name, typ in {
    '/pam/cylinder_states': 'CylinderStates', '/pam/footswitches': 'Footswitches',
    '/pam/valve_commands': 'ValveCommands', '/safety/heartbeat': 'Heartbeat',
    '/sim/ground_truth': 'GroundTruth', '/pam/kinematic_state': 'KinematicState',
    '/pam/reference': 'ReferenceState', '/pam/gait_phase': 'GaitPhase',
    '/pam/controller_status': 'ControllerStatus', '/clock': 'Clock'}.items()}


def line(name: str, value: float, unit: str) -> None:
    print(f'{name}: {value:.4g} {unit}', flush=True)


def cpu_seconds(pid: int) -> float:
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def bench_writer(tmp: Path) -> None:
    from rclpy.serialization import serialize_message

    from pam_pogo_core import bag
    from pam_pogo_msgs.msg import KinematicState
    lib = bag.InterfaceLibrary.from_environment()
    data = serialize_message(KinematicState())
    with bag.BagWriter(tmp / 'writer') as w:
        w.add_topic(lib.topic('/k', 'pam_pogo_msgs/msg/KinematicState'))
        n = 200_000
        t0 = time.process_time()
        for k in range(n):
            w.write('/k', data, k * 2_000_000)
        dt = time.process_time() - t0
    line('bag_write_cost', dt / n * 1e6, 'us/message')


def make_publishers(node, profile):
    import pam_pogo_msgs.msg as m
    from rosgraph_msgs.msg import Clock
    pubs, msgs = {}, {}
    for topic, name in TOPICS.items():
        cls = Clock if name == 'Clock' else getattr(m, name)
        pubs[topic] = node.create_publisher(cls, topic, profile)
        msgs[topic] = cls()
    return pubs, msgs


def stamp(msg, k: int) -> None:
    sec, nsec = divmod(k * 2_000_000, 1_000_000_000)
    if hasattr(msg, 'step'):
        msg.step = k
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nsec
    else:
        msg.clock.sec, msg.clock.nanosec = sec, nsec


def run_session(tmp: Path, domain: int, name: str, profile, *, duration_s: float | None,
                count: int | None) -> tuple[dict, Path, float, float]:
    """Record a session while publishing; returns (sent, bag path, recorder CPU s, wall s,
    the recorder's CPU with nothing to record [s/s])."""
    from pam_pogo_common.launcher import Graph, NodeSpec
    from pam_pogo_core.config import resolve
    from pam_pogo_msgs.srv import StartSession
    from rostest_helpers import TestClient
    from std_srvs.srv import Trigger
    graph = Graph([NodeSpec('recorder', 'pam_pogo_control', 'recorder', [resolve('recorder.yaml')],
                            {'output_root': str(tmp / name), 'topics': sorted(TOPICS)})],
                  domain_id=domain, time_mode='realtime', log_dir=tmp / f'{name}_logs')
    sent = {t: 0 for t in TOPICS}
    with graph, TestClient(f'bench_{name}', domain_id=domain) as client:
        pubs, msgs = make_publishers(client.node, profile)
        # The recorder subscribes to streams when a session starts: let it find them first.
        client.wait_for(lambda: all(f'found {t} ' in graph.log_tail('recorder', 200)
                                    for t in TOPICS), 60.0, 'the recorder to find the topics')
        res = client.call(StartSession, '/recorder/start', StartSession.Request(subject=name),
                          timeout=30.0)
        assert res.success, res.message
        client.wait_for(lambda: all(p.get_subscription_count() for p in pubs.values()), 60.0,
                        'recorder subscriptions')
        pid = graph.procs['recorder'].pid
        # The recorder's own cost with nothing to record (its drain timer's ticks), measured
        # first and subtracted: what is left is the cost of the messages.
        idle0 = cpu_seconds(pid)
        time.sleep(2.0)
        idle_rate = (cpu_seconds(pid) - idle0) / 2.0
        cpu0, wall0 = cpu_seconds(pid), time.monotonic()
        k = 0
        nxt = time.monotonic()
        while (count is not None and k < count) or (
                duration_s is not None and time.monotonic() - wall0 < duration_s):
            for topic, pub in pubs.items():
                stamp(msgs[topic], k)
                pub.publish(msgs[topic])
                sent[topic] += 1
            k += 1
            if duration_s is not None:            # paced at 500 Hz; a burst otherwise
                nxt += 0.002
                delay = nxt - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
        # Wait until the recorder has taken everything (its CPU stops rising), giving reliable
        # repairs in flight a few seconds first.
        time.sleep(3.0)
        last = -1.0
        while True:
            time.sleep(1.0)
            c = cpu_seconds(pid)
            if c - last < idle_rate + 0.02:
                break
            last = c
        cpu, wall = cpu_seconds(pid) - cpu0, time.monotonic() - wall0
        res = client.call(Trigger, '/recorder/stop', Trigger.Request(), timeout=60.0)
        assert res.success, res.message
    return sent, Path(next((tmp / name).iterdir())), cpu, wall, idle_rate


def where_lost(path: Path, topic: str, sent: int) -> str:
    """Which steps of a topic are missing: at the start, the end, or inside the session."""
    from pam_pogo_core import bag
    reader = bag.BagReader(path)
    store = reader.typestore()
    steps = set()
    for m in reader.messages([topic]):
        msg = store.deserialize_cdr(m.data, m.type)
        steps.add(int(msg.step) if hasattr(msg, 'step') else
                  (msg.clock.sec * 1_000_000_000 + msg.clock.nanosec) // 2_000_000)
    missing = sorted(set(range(sent)) - steps)
    if not missing:
        return 'none missing'
    runs, start = [], missing[0]
    for a, b in zip(missing, missing[1:] + [None]):
        if b != a + 1:
            runs.append(f'{start}-{a}')
            start = b
    return f'{len(missing)} missing of {sent}: steps {", ".join(runs[:10])}'


def recorded_counts(path: Path) -> dict[str, int]:
    from pam_pogo_core import bag
    return {t: v.count for t, v in bag.BagReader(path).topics.items()}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--duration', type=float, default=600.0,
                    help='full-rate session length [s] (default 600, the 10-minute figure)')
    ap.add_argument('--domain-id', type=int, default=90 + os.getpid() % 10)
    ap.add_argument('--qos', choices=('deep', 'loop', 'both'), default='both',
                    help='publisher QoS of the full-rate run: a 2000-deep writer history '
                         '(what the recorder itself loses), the graph\'s LOOP (depth 10), both')
    args = ap.parse_args()
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    from pam_pogo_common import qos
    tmp = Path(tempfile.mkdtemp(prefix='bench_recorder_'))
    try:
        bench_writer(tmp)
        deep = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
        deep_last = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=2000,
                               reliability=ReliabilityPolicy.RELIABLE,
                               durability=DurabilityPolicy.VOLATILE)
        n = 5000
        sent, path, cpu, wall, idle = run_session(tmp, args.domain_id, 'burst', deep,
                                                  duration_s=None, count=n)
        cpu -= idle * wall                  # the messages' cost, not the drain timer's ticks
        got = recorded_counts(path)
        total = sum(got.get(t, 0) for t in TOPICS)
        line('recorder_ceiling', total / max(cpu, 1e-6), 'messages/s per core')
        line('recorder_ceiling_cpu', cpu / max(total, 1) * 1e6, 'us/message')

        profiles = {'deep': deep_last, 'loop': qos.LOOP}
        chosen = ['deep', 'loop'] if args.qos == 'both' else [args.qos]
        path = None
        for label in chosen:
            sent, path, cpu, wall, idle = run_session(tmp, args.domain_id, f'full_rate_{label}',
                                                profiles[label], duration_s=args.duration,
                                                count=None)
            got = recorded_counts(path)
            lost = {t: sent[t] - got.get(t, 0) for t in TOPICS}
            for topic in (t for t, n in lost.items() if n):
                print(f'# {label} {topic}: {where_lost(path, topic, sent[topic])}', flush=True)
            name = f'full_rate_{label}'
            line(f'{name}_duration', args.duration, 's')
            line(f'{name}_published', sum(sent.values()), 'messages')
            line(f'{name}_recorded', sum(got.get(t, 0) for t in TOPICS), 'messages')
            line(f'{name}_lost', sum(lost.values()), 'messages')
            line(f'{name}_worst_topic_lost', max(lost.values()), 'messages')
            line(f'{name}_recorder_cpu', 100.0 * cpu / wall, '% of a core')
            line(f'{name}_recorder_idle_cpu', 100.0 * idle, '% of a core')
            size = sum(f.stat().st_size for f in path.iterdir())
            line(f'{name}_bag_size', size / 2**20, 'MiB')
            if label != chosen[-1]:
                shutil.rmtree(path.parent)
        # What the analysis pays per message: read the MCAP and decode with rosbags.
        from pam_pogo_core import bag
        reader = bag.BagReader(path)
        store = reader.typestore()
        t0 = time.perf_counter()
        decoded = 0
        for m in reader.messages():
            store.deserialize_cdr(m.data, m.type)
            decoded += 1
        line('analysis_decode_rate', decoded / (time.perf_counter() - t0), 'messages/s')
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
