"""Session bags (pam_pogo_core.bag): Jazzy rosbag2 MCAP layout, round trips, splitting, recovery.

Messages are serialized with the real rosidl type support (rclpy.serialization, no DDS) and read
back with two independent readers: ``rosbags`` (AnyReader, types registered from the bag's own
schemas) and ``mcap`` + ``mcap_ros2``'s decoder.
"""
from __future__ import annotations

import importlib
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader

from pam_pogo_core import bag
from pam_pogo_core.errors import BagError

MSG_DIR = Path(__file__).resolve().parents[1] / 'pam_pogo_msgs' / 'msg'
# Every pam_pogo_msgs message, and the std/diagnostic/graph types a recording of the graph holds.
OTHER_TYPES = ['rosgraph_msgs/msg/Clock', 'diagnostic_msgs/msg/DiagnosticArray',
               'rcl_interfaces/msg/ParameterEvent', 'rcl_interfaces/msg/Log',
               'std_msgs/msg/String']
ALL_TYPES = sorted(f'pam_pogo_msgs/msg/{p.stem}' for p in MSG_DIR.glob('*.msg')) + OTHER_TYPES

_INT_RANGES = {'int8': (-128, 127), 'uint8': (0, 255), 'byte': (0, 255), 'octet': (0, 255),
               'char': (0, 255), 'int16': (-2**15, 2**15 - 1), 'uint16': (0, 2**16 - 1),
               'int32': (-2**31, 2**31 - 1), 'uint32': (0, 2**32 - 1),
               'int64': (-2**63, 2**63 - 1), 'uint64': (0, 2**64 - 1)}


def msg_class(type_name: str) -> Any:
    pkg, kind, name = type_name.split('/')
    return getattr(importlib.import_module(f'{pkg}.{kind}'), name)


def _value(typ: str, rng: np.random.Generator) -> Any:
    if typ in ('double', 'float'):
        return float(rng.normal() * 10.0) if typ == 'double' else float(np.float32(rng.normal()))
    if typ == 'boolean':
        return bool(rng.integers(0, 2))
    if typ in _INT_RANGES:
        lo, hi = _INT_RANGES[typ]
        v = int(rng.integers(0, 2**62)) % (hi - lo + 1) + lo
        return bytes([v]) if typ in ('byte', 'octet') else v
    if typ.startswith('string') or typ.startswith('wstring'):
        return f'text-{int(rng.integers(0, 10**6))} ünï'
    return fill(msg_class(typ.replace('/', '/msg/', 1)) (), rng)


def fill(msg: Any, rng: np.random.Generator) -> Any:
    """Give every field of a rosidl message a distinct pseudo-random value."""
    for name, typ in msg.get_fields_and_field_types().items():
        if typ.startswith('sequence<'):
            inner = typ[len('sequence<'):-1].split(',')[0]
            setattr(msg, name, [_value(inner, rng) for _ in range(int(rng.integers(1, 4)))])
        elif typ.endswith(']'):
            inner, n = typ[:-1].split('[')
            setattr(msg, name, [_value(inner, rng) for _ in range(int(n))])
        else:
            setattr(msg, name, _value(typ, rng))
    return msg


def assert_same(expected: Any, actual: Any, where: str) -> None:
    """Field-by-field comparison of a rosidl message with a message decoded by another library."""
    if hasattr(expected, 'get_fields_and_field_types'):
        for name in expected.get_fields_and_field_types():
            assert_same(getattr(expected, name), getattr(actual, name), f'{where}.{name}')
        return
    if isinstance(expected, (list, tuple)) and expected and hasattr(expected[0],
                                                                   'get_fields_and_field_types'):
        assert len(expected) == len(actual), where
        for i, (e, a) in enumerate(zip(expected, actual)):
            assert_same(e, a, f'{where}[{i}]')
        return
    octets = isinstance(expected, bytes) or (
        isinstance(expected, (list, tuple)) and bool(expected) and isinstance(expected[0], bytes))
    if octets:
        # ROS 2 byte is an octet; rosbags decodes it as int8, so compare the bit patterns.
        expected = list(expected) if isinstance(expected, bytes) else [b[0] for b in expected]
        actual = [int(x) & 0xFF for x in (actual if not isinstance(actual, int) else [actual])]
    if isinstance(expected, (list, tuple, np.ndarray)) or isinstance(actual, (list, np.ndarray)):
        e, a = np.asarray(expected), np.asarray(actual)
        if e.dtype.kind in 'SUO' or a.dtype.kind in 'SUO':
            assert list(expected) == list(actual), where
        else:
            assert e.shape == a.shape and np.array_equal(e, a), f'{where}: {e} != {a}'
        return
    assert expected == actual, f'{where}: {expected!r} != {actual!r}'


@pytest.fixture(scope='module')
def library() -> bag.InterfaceLibrary:
    return bag.InterfaceLibrary.from_environment()


@pytest.fixture(scope='module')
def every_type_bag(tmp_path_factory: pytest.TempPathFactory,
                   library: bag.InterfaceLibrary) -> tuple[Path, dict[str, list[Any]]]:
    """A bag with three messages of every type, each type on its own topic."""
    rng = np.random.default_rng(7)
    path = tmp_path_factory.mktemp('bags') / 'every_type'
    sent: dict[str, list[Any]] = {}
    qos = (bag.QosProfile(history='keep_last', depth=10, reliability='reliable',
                          durability='transient_local'),
           bag.QosProfile(history='unknown', depth=0, reliability='best_effort'))
    with bag.BagWriter(path, custom_data={'subject': 'UNI1', 'parameters': json.dumps({'a': 1})},
                       split_duration_s=None) as w:
        for i, typ in enumerate(ALL_TYPES):
            topic = '/t/' + typ.split('/')[-1].lower()
            w.add_topic(library.topic(topic, typ, qos))
            sent[topic] = []
            for k in range(3):
                msg = fill(msg_class(typ)(), rng)
                sent[topic].append(msg)
                w.write(topic, serialize_message(msg), 1_000_000_000 + (10 * k + i) * 1_000_000)
    return path, sent


def test_every_message_type_round_trips_through_rosbags(every_type_bag: tuple) -> None:
    path, sent = every_type_bag
    got: dict[str, list[Any]] = {t: [] for t in sent}
    with AnyReader([path]) as reader:
        assert {c.topic for c in reader.connections} == set(sent)
        for conn, _, raw in reader.messages():
            got[conn.topic].append(reader.deserialize(raw, conn.msgtype))
    for topic, msgs in sent.items():
        assert len(got[topic]) == len(msgs), topic
        for k, (e, a) in enumerate(zip(msgs, got[topic])):
            assert_same(e, a, f'{topic}[{k}]')


def test_every_message_type_round_trips_through_mcap_ros2(every_type_bag: tuple) -> None:
    path, sent = every_type_bag
    got: dict[str, list[Any]] = {t: [] for t in sent}
    with open(path / 'every_type_0.mcap', 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, _, decoded in reader.iter_decoded_messages(log_time_order=False):
            got[channel.topic].append(decoded)
    for topic, msgs in sent.items():
        assert len(got[topic]) == len(msgs), topic
        for k, (e, a) in enumerate(zip(msgs, got[topic])):
            assert_same(e, a, f'{topic}[{k}]')


def test_metadata_yaml_is_jazzy_version_9(every_type_bag: tuple,
                                          library: bag.InterfaceLibrary) -> None:
    path, sent = every_type_bag
    text = (path / 'metadata.yaml').read_text()
    info = yaml.safe_load(text)['rosbag2_bagfile_information']
    # Key order of rosbag2_storage/yaml.hpp (convert<BagMetadata>::encode).
    assert list(info) == ['version', 'storage_identifier', 'duration', 'starting_time',
                          'message_count', 'topics_with_message_count', 'compression_format',
                          'compression_mode', 'relative_file_paths', 'files', 'custom_data',
                          'ros_distro']
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    assert info['ros_distro'] == 'jazzy'
    assert info['relative_file_paths'] == ['every_type_0.mcap']
    n = 3 * len(ALL_TYPES)
    assert info['message_count'] == n
    assert info['starting_time'] == {'nanoseconds_since_epoch': 1_000_000_000}
    last = 1_000_000_000 + (20 + len(ALL_TYPES) - 1) * 1_000_000
    assert info['duration'] == {'nanoseconds': last - 1_000_000_000}
    assert info['files'] == [{'path': 'every_type_0.mcap',
                              'starting_time': {'nanoseconds_since_epoch': 1_000_000_000},
                              'duration': {'nanoseconds': last - 1_000_000_000},
                              'message_count': n}]
    assert info['custom_data'] == {'subject': 'UNI1', 'parameters': '{"a": 1}'}
    assert all(isinstance(v, str) for v in info['custom_data'].values())
    by_name = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    assert set(by_name) == set(sent)
    for entry in by_name.values():
        meta = entry['topic_metadata']
        assert list(meta) == ['name', 'type', 'serialization_format', 'offered_qos_profiles',
                              'type_description_hash']
        assert entry['message_count'] == 3 and meta['serialization_format'] == 'cdr'
        # The hash is rosidl's (from the installed JSON) and agrees with rosbags' own RIHS01.
        assert meta['type_description_hash'] == library.type_hash(meta['type'])
        assert meta['type_description_hash'] == bag.rihs01_from_definition(
            meta['type'], library.message_definition(meta['type']))
        qos = meta['offered_qos_profiles']
        assert isinstance(qos, list) and len(qos) == 2
        assert list(qos[0]) == ['history', 'depth', 'reliability', 'durability', 'deadline',
                                'lifespan', 'liveliness', 'liveliness_lease_duration',
                                'avoid_ros_namespace_conventions']
        assert qos[0]['history'] == 'keep_last' and qos[0]['depth'] == 10
        assert qos[0]['durability'] == 'transient_local' and qos[1]['history'] == 'unknown'
        assert qos[1]['reliability'] == 'best_effort'
        assert qos[0]['deadline'] == {'sec': 9223372036, 'nsec': 854775807}
    assert 'custom_data:\n    subject: UNI1' in text or 'subject: UNI1' in text


def test_mcap_file_has_ros2_profile_schemas_qos_statistics_and_rosbag2_record(
        every_type_bag: tuple, library: bag.InterfaceLibrary) -> None:
    path, sent = every_type_bag
    with open(path / 'every_type_0.mcap', 'rb') as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        records = list(reader.iter_metadata())
    assert header.profile == 'ros2'
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == 3 * len(ALL_TYPES)
    assert summary.statistics.channel_count == len(sent)
    assert all(c == 3 for c in summary.statistics.channel_message_counts.values())
    schemas = {s.name: s for s in summary.schemas.values()}
    assert set(schemas) == set(ALL_TYPES)
    for name, schema in schemas.items():
        assert schema.encoding == 'ros2msg'
        assert schema.data.decode() == library.message_definition(name)
    ks = schemas['pam_pogo_msgs/msg/KinematicState'].data.decode()
    sep = '\n' + '=' * 80 + '\n'
    assert ks.startswith(library.msg_text('pam_pogo_msgs/msg/KinematicState'))
    assert ks.count(sep + 'MSG: std_msgs/Header\n') == 1
    assert ks.count(sep + 'MSG: builtin_interfaces/Time\n') == 1
    # rosbag2's order: dependencies sorted, depth first, each once.
    diag = schemas['diagnostic_msgs/msg/DiagnosticArray'].data.decode()
    order = [line[5:] for line in diag.splitlines() if line.startswith('MSG: ')]
    assert order == ['diagnostic_msgs/DiagnosticStatus', 'diagnostic_msgs/KeyValue',
                     'std_msgs/Header', 'builtin_interfaces/Time']
    for channel in summary.channels.values():
        assert channel.message_encoding == 'cdr'
        qos = yaml.safe_load(channel.metadata['offered_qos_profiles'])
        assert [q['reliability'] for q in qos] == ['reliable', 'best_effort']
        assert channel.metadata['topic_type_hash'].startswith('RIHS01_')
    [record] = [r for r in records if r.name == 'rosbag2']
    meta = yaml.safe_load(record.metadata['serialized_metadata'])
    assert meta['version'] == 9 and meta['ros_distro'] == 'jazzy'
    assert meta['custom_data']['subject'] == 'UNI1'


def test_split_by_duration_rewrites_metadata_at_each_split(tmp_path: Path,
                                                           library: bag.InterfaceLibrary) -> None:
    from pam_pogo_msgs.msg import Footswitches
    path = tmp_path / 'split'
    w = bag.BagWriter(path, split_duration_s=1.0, custom_data={'subject': 'S'}).open()
    w.add_topic(library.topic('/pam/footswitches', 'pam_pogo_msgs/msg/Footswitches'))
    seen_files = []
    for k in range(1750):                    # 3.5 s at 500 Hz
        m = Footswitches(step=k, right=bool(k % 3))
        w.write('/pam/footswitches', serialize_message(m), 5_000_000_000 + k * 2_000_000)
        listed = bag.read_metadata(path)['relative_file_paths']
        if listed != (seen_files[-1] if seen_files else None):
            seen_files.append(listed)
    w.close()
    names = [f'split_{i}.mcap' for i in range(4)]
    assert sorted(p.name for p in path.glob('*.mcap')) == names
    assert seen_files == [names[:1], names[:2], names[:3], names[:4]]
    info = bag.read_metadata(path)
    assert [f['message_count'] for f in info['files']] == [500, 500, 500, 250]
    assert info['message_count'] == 1750
    for name in names:                       # every split file is complete on its own
        with open(path / name, 'rb') as f:
            reader = make_reader(f)
            assert reader.get_summary().statistics is not None
            assert any(r.name == 'rosbag2' for r in reader.iter_metadata())
    with AnyReader([path]) as reader:
        steps = [reader.deserialize(raw, c.msgtype).step for c, _, raw in reader.messages()]
    assert steps == list(range(1750))
    assert [m.sequence for m in bag.BagReader(path).messages()] == list(range(1750))


def test_never_overwrites_an_existing_bag(tmp_path: Path) -> None:
    existing = tmp_path / 'session'
    existing.mkdir()
    (existing / 'metadata.yaml').write_text('precious\n')
    before = (existing / 'metadata.yaml').stat().st_mtime_ns
    with pytest.raises(BagError, match='exists already'):
        bag.BagWriter(existing)
    empty = tmp_path / 'empty'
    empty.mkdir()
    w = bag.BagWriter(tmp_path / 'late')
    (tmp_path / 'late').mkdir()               # appears between construction and open
    with pytest.raises(BagError, match='exists already'):
        w.open()
    with pytest.raises(BagError, match='exists already'):
        bag.BagWriter(empty)
    assert (existing / 'metadata.yaml').read_text() == 'precious\n'
    assert (existing / 'metadata.yaml').stat().st_mtime_ns == before
    assert list(empty.iterdir()) == [] and list((tmp_path / 'late').iterdir()) == []


def test_bad_inputs_get_clear_errors(tmp_path: Path, library: bag.InterfaceLibrary) -> None:
    with pytest.raises(BagError, match='custom_data entries must be strings'):
        w = bag.BagWriter(tmp_path / 'b').open()
        w.set_custom_data('n', 3)  # type: ignore[arg-type]
    w.add_topic(library.topic('/a', 'std_msgs/msg/String'))
    with pytest.raises(BagError, match='already recorded as std_msgs/msg/String'):
        w.add_topic(library.topic('/a', 'rosgraph_msgs/msg/Clock'))
    with pytest.raises(BagError, match='not a topic of this bag'):
        w.write('/b', b'\x00\x01\x00\x00', 1)
    # The final entries come with close; a bad one closes nothing and loses nothing.
    with pytest.raises(BagError, match='custom_data entries must be strings'):
        w.close(custom_data={'end': 'now', 'n': 3})  # type: ignore[dict-item]
    w.write('/a', b'\x00\x01\x00\x00\x00\x00\x00\x00', 1)
    w.close(custom_data={'end': 'now'})
    assert bag.read_metadata(tmp_path / 'b')['custom_data']['end'] == 'now'
    assert bag.read_metadata(tmp_path / 'b')['topics_with_message_count'][0]['message_count'] == 1
    with pytest.raises(BagError, match='unknown policy'):
        bag.QosProfile(reliability='sometimes')
    with pytest.raises(BagError, match='not found'):
        library.topic('/x', 'no_such_pkg/msg/Thing')
    with pytest.raises(BagError, match='must be absolute'):
        bag.TopicInfo('rel', 'std_msgs/msg/String', '', '')


def test_qos_profiles_parse_v8_and_v9_forms() -> None:
    v8 = ('- history: 3\n  depth: 0\n  reliability: 1\n  durability: 2\n  deadline:\n'
          '    sec: 9223372036\n    nsec: 854775807\n  lifespan:\n    sec: 10\n    nsec: 0\n'
          '  liveliness: 1\n  liveliness_lease_duration:\n    sec: 9223372036\n'
          '    nsec: 854775807\n  avoid_ros_namespace_conventions: false')
    [p] = bag.parse_qos_profiles(v8)
    assert (p.history, p.depth, p.reliability, p.durability, p.liveliness) == \
        ('unknown', 0, 'reliable', 'volatile', 'automatic')
    assert p.lifespan == (10, 0)
    assert bag.parse_qos_profiles(bag.dump_qos_profiles([p])) == (p,)
    assert bag.parse_qos_profiles('') == () and bag.dump_qos_profiles([]) == '[]'


def _write_session(path: Path, library: bag.InterfaceLibrary, n: int, *,
                   flush_every: int) -> tuple[bag.BagWriter, list[tuple[int, int]]]:
    """Write n Footswitches messages, flushing every ``flush_every``; leave the writer open.

    Returns the writer and (file size, messages written) after every flush.
    """
    from pam_pogo_msgs.msg import Footswitches
    w = bag.BagWriter(path, split_duration_s=None, flush_period_s=1e9,
                      custom_data={'subject': 'SCI1'}).open()
    w.add_topic(library.topic('/pam/footswitches', 'pam_pogo_msgs/msg/Footswitches'))
    flushed = []
    for k in range(n):
        w.write('/pam/footswitches', serialize_message(Footswitches(step=k)), k * 2_000_000)
        if (k + 1) % flush_every == 0:
            w.flush()
            flushed.append(((path / f'{path.name}_0.mcap').stat().st_size, k + 1))
    return w, flushed


def _steps(path: Path) -> list[int]:
    with AnyReader([path]) as reader:
        return [reader.deserialize(raw, c.msgtype).step for c, _, raw in reader.messages()]


def test_recover_truncated_file_at_any_byte(tmp_path: Path, library: bag.InterfaceLibrary) -> None:
    src = tmp_path / 'live'
    w, flushed = _write_session(src, library, 600, flush_every=100)
    data = (src / 'live_0.mcap').read_bytes()   # what a SIGKILL leaves: flushed chunks only
    w.close()
    assert bag.BagReader(src).message_count == 600
    with pytest.raises(BagError, match='recover'):
        crashed = tmp_path / 'crashed'
        shutil.copytree(src, crashed)
        (crashed / 'live_0.mcap').write_bytes(data)
        bag.BagReader(crashed)
    rng = np.random.default_rng(3)
    cuts = sorted({len(data)} | {int(c) for c in rng.integers(9, len(data), 12)})
    for cut in cuts:
        case = tmp_path / f'cut_{cut}'
        shutil.copytree(src, case)
        (case / 'live_0.mcap').write_bytes(data[:cut])
        report = bag.recover(case)
        steps = _steps(case)
        assert steps == list(range(len(steps))), cut           # a prefix, nothing reordered
        # Every chunk flushed to disk before the cut point survives.
        assert len(steps) >= max((n for size, n in flushed if size <= cut), default=0), cut
        assert report.files[0].status == 'rebuilt'
        assert (case / 'live_0.mcap.damaged').read_bytes() == data[:cut]  # nothing lost
        info = bag.read_metadata(case)
        assert info['message_count'] == len(steps)
        assert info['custom_data']['subject'] == 'SCI1'
        assert 'recovered' in info['custom_data']
    # The untruncated crash image holds all six flushed chunks.
    assert len(_steps(tmp_path / f'cut_{len(data)}')) == 600


def test_recover_leaves_an_intact_bag_untouched(tmp_path: Path,
                                                library: bag.InterfaceLibrary) -> None:
    path = tmp_path / 'ok'
    w, _ = _write_session(path, library, 50, flush_every=10)
    w.close()
    before = (path / 'ok_0.mcap').read_bytes()
    report = bag.recover(path)
    assert [f.status for f in report.files] == ['intact'] and not report.changed
    assert (path / 'ok_0.mcap').read_bytes() == before
    assert report.messages == 50 and _steps(path) == list(range(50))


_KILLED_WRITER = textwrap.dedent('''
    import sys
    from rclpy.serialization import serialize_message
    from pam_pogo_msgs.msg import Footswitches
    from pam_pogo_core import bag
    lib = bag.InterfaceLibrary.from_environment()
    w = bag.BagWriter(sys.argv[1], split_duration_s=2.0, flush_period_s=0.2,
                      custom_data={'subject': 'KILLED'}).open()
    w.add_topic(lib.topic('/pam/footswitches', 'pam_pogo_msgs/msg/Footswitches'))
    k = 0
    while True:
        w.write('/pam/footswitches', serialize_message(Footswitches(step=k)), k * 2_000_000)
        k += 1
        if k % 100 == 0:
            w.flush()
            print(k, flush=True)
''')


def test_sigkill_mid_session_then_recover(tmp_path: Path) -> None:
    path = tmp_path / 'killed'
    proc = subprocess.Popen([sys.executable, '-c', _KILLED_WRITER, str(path)],
                            stdout=subprocess.PIPE, text=True)
    last = 0
    deadline = time.monotonic() + 60.0
    try:
        while last < 3000 and time.monotonic() < deadline:   # > 2 s of log time: a split
            line = proc.stdout.readline()
            assert line, 'writer died'
            last = int(line)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    assert last >= 3000
    assert len(list(path.glob('*.mcap'))) >= 2
    report = bag.recover(path)
    steps = _steps(path)
    assert steps == list(range(len(steps)))
    assert len(steps) >= last                      # everything flushed before the kill
    assert bag.read_metadata(path)['custom_data']['subject'] == 'KILLED'
    assert report.messages == len(steps)
    assert [f.status for f in report.files][:-1] == ['intact'] * (len(report.files) - 1)
