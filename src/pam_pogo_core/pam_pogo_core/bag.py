"""Session bags: rosbag2 directories with MCAP storage, written, read and recovered without ROS.

A bag is what Jazzy's ``ros2 bag record -s mcap`` leaves on disk, so ``ros2 bag info/play``,
the ``rosbags`` library and Foxglove open it unchanged:

* ``<bag>/metadata.yaml``: ``rosbag2_bagfile_information`` version 9 (QoS profiles as a list
  of mappings with policy names, ``type_description_hash`` (RIHS01) per topic, ``files``,
  ``custom_data`` (string to string), ``ros_distro: jazzy``), keys in the order
  ``rosbag2_storage/yaml.hpp`` emits them.
* ``<bag>/<bag>_<i>.mcap``: profile ``ros2``; one schema per type, encoding ``ros2msg``, the
  ``.msg`` text followed by every nested definition after an 80-character ``=`` line and
  ``MSG: pkg/Type`` (the order of rosbag2's ``LocalMessageDefinitionSource``: dependencies
  sorted, depth first, each once); ``cdr`` messages; channel metadata ``offered_qos_profiles``
  (the YAML rosbag2 dumps) and ``topic_type_hash``; at close a ``rosbag2`` metadata record
  (``serialized_metadata``) and a summary with Statistics, schemas, channels and indexes.

What ``rosbags.rosbag2.Writer`` (0.11.9) leaves out, and why this module writes the MCAP itself
with the ``mcap`` library: ``ros_distro`` is ``rosbags`` instead of the distro, channels carry
no ``topic_type_hash``, there is no file splitting, and ``metadata.yaml`` plus the MCAP summary
exist only after a clean close, so a killed recorder leaves nothing ``ros2 bag`` can open.

Crash safety: the writer closes an MCAP chunk and flushes it to the OS every
``flush_period_s`` (a SIGKILL loses only what is still in the process), splits into a new file
every ``split_duration_s`` of recorded time (as ``--max-bag-duration`` does), rewriting
``metadata.yaml`` at every split and whenever the session metadata changes. :func:`recover`
rebuilds a readable bag from whatever is on disk, including a truncated last file.
"""
from __future__ import annotations

import io
import json
import os
import re
import struct
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import yaml
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType, IndexType, Writer as McapWriter

from pam_pogo_core.errors import BagError

METADATA_VERSION = 9
ROS_DISTRO = 'jazzy'
STORAGE_ID = 'mcap'
METADATA_FILE = 'metadata.yaml'
DEFINITION_SEPARATOR = '=' * 80
_MCAP_MAGIC = b'\x89MCAP0\r\n'
_RIHS01 = re.compile(r'^RIHS01_[0-9a-f]{64}$')
# Field types in a .msg text as rosbag2's definition source finds them (line start, before name).
_MSG_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_TYPE_NAME = re.compile(r'^([a-zA-Z][a-zA-Z0-9_]*)/(?:(msg|srv)/)?([a-zA-Z][a-zA-Z0-9_]*)$')
_PRIMITIVES = frozenset({'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16',
                         'uint16', 'int32', 'uint32', 'int64', 'uint64', 'string'})
_FILE_INDEX = re.compile(r'_(\d+)\.mcap$')

try:
    _LIBRARY = f'pam_pogo_core.bag; mcap-python/{version("mcap")}'
except PackageNotFoundError:  # pragma: no cover - mcap is a hard dependency
    _LIBRARY = 'pam_pogo_core.bag'


# --------------------------------------------------------------------------------------------
# QoS profiles
# --------------------------------------------------------------------------------------------
# Policy names as rmw_qos_*_policy_to_str() gives them (v9), and the enum values of v8 bags.
_HISTORY = ('system_default', 'keep_last', 'keep_all', 'unknown')
_RELIABILITY = ('system_default', 'reliable', 'best_effort', 'unknown', 'best_available')
_DURABILITY = ('system_default', 'transient_local', 'volatile', 'unknown', 'best_available')
_LIVELINESS = ('system_default', 'automatic', 'manual_by_node', 'manual_by_topic', 'unknown',
               'best_available')
INFINITE_DURATION = (9223372036, 854775807)   # RMW_DURATION_INFINITE as DDS discovery reports it


def _policy(value: Any, names: tuple[str, ...], what: str) -> str:
    if isinstance(value, bool):
        raise BagError(f'QoS {what}: bad value {value!r}')
    if isinstance(value, int):
        if 0 <= value < len(names):
            return names[value]
        return 'unknown'
    text = str(value).lower()
    if text not in names:
        raise BagError(f'QoS {what}: unknown policy {value!r} (expected one of {names})')
    return text


def _duration(value: Any, what: str) -> tuple[int, int]:
    if isinstance(value, Mapping):
        try:
            return int(value['sec']), int(value['nsec'])
        except (KeyError, TypeError, ValueError) as exc:
            raise BagError(f'QoS {what}: expected {{sec, nsec}}, got {value!r}') from exc
    if isinstance(value, (tuple, list)) and len(value) == 2:
        return int(value[0]), int(value[1])
    raise BagError(f'QoS {what}: expected {{sec, nsec}}, got {value!r}')


@dataclass(frozen=True)
class QosProfile:
    """One offered QoS profile of a publisher, as rosbag2 stores it (metadata version 9).

    Durations are (sec, nsec) pairs; the defaults are what DDS discovery reports for a
    profile that leaves them unset (infinite).
    """

    history: str = 'keep_last'
    depth: int = 10
    reliability: str = 'reliable'
    durability: str = 'volatile'
    deadline: tuple[int, int] = INFINITE_DURATION
    lifespan: tuple[int, int] = INFINITE_DURATION
    liveliness: str = 'automatic'
    liveliness_lease_duration: tuple[int, int] = INFINITE_DURATION
    avoid_ros_namespace_conventions: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, 'history', _policy(self.history, _HISTORY, 'history'))
        object.__setattr__(self, 'reliability',
                           _policy(self.reliability, _RELIABILITY, 'reliability'))
        object.__setattr__(self, 'durability', _policy(self.durability, _DURABILITY, 'durability'))
        object.__setattr__(self, 'liveliness', _policy(self.liveliness, _LIVELINESS, 'liveliness'))
        for name in ('deadline', 'lifespan', 'liveliness_lease_duration'):
            object.__setattr__(self, name, _duration(getattr(self, name), name))
        if int(self.depth) < 0:
            raise BagError(f'QoS depth must be >= 0, got {self.depth}')
        object.__setattr__(self, 'depth', int(self.depth))

    def to_dict(self) -> dict[str, Any]:
        """Mapping in rosbag2's key order (``convert<rclcpp::QoS>::encode``, version 9)."""
        return {
            'history': self.history,
            'depth': self.depth,
            'reliability': self.reliability,
            'durability': self.durability,
            'deadline': {'sec': self.deadline[0], 'nsec': self.deadline[1]},
            'lifespan': {'sec': self.lifespan[0], 'nsec': self.lifespan[1]},
            'liveliness': self.liveliness,
            'liveliness_lease_duration': {'sec': self.liveliness_lease_duration[0],
                                          'nsec': self.liveliness_lease_duration[1]},
            'avoid_ros_namespace_conventions': bool(self.avoid_ros_namespace_conventions),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> 'QosProfile':
        """Parse a version 9 (policy names) or version 4..8 (enum integers) mapping.

        Raises:
            BagError: a missing key or an unknown policy.
        """
        try:
            return cls(history=data['history'], depth=data.get('depth', 0),
                       reliability=data['reliability'], durability=data['durability'],
                       deadline=data.get('deadline', INFINITE_DURATION),
                       lifespan=data.get('lifespan', INFINITE_DURATION),
                       liveliness=data.get('liveliness', 'automatic'),
                       liveliness_lease_duration=data.get('liveliness_lease_duration',
                                                          INFINITE_DURATION),
                       avoid_ros_namespace_conventions=bool(
                           data.get('avoid_ros_namespace_conventions', False)))
        except KeyError as exc:
            raise BagError(f'QoS profile lacks {exc.args[0]!r}: {dict(data)!r}') from exc


def parse_qos_profiles(value: Any) -> tuple[QosProfile, ...]:
    """Parse ``offered_qos_profiles`` in any rosbag2 form (list, YAML string, empty string)."""
    if value is None or value == '':
        return ()
    if isinstance(value, str):
        try:
            value = yaml.safe_load(value)
        except yaml.YAMLError as exc:
            raise BagError(f'offered_qos_profiles is not YAML: {exc}') from exc
        if value is None:
            return ()
    if not isinstance(value, list):
        raise BagError(f'offered_qos_profiles must be a list, got {type(value).__name__}')
    return tuple(QosProfile.from_dict(item) for item in value)


class _Dumper(yaml.SafeDumper):
    """Block-style YAML laid out like yaml-cpp's emitter (indented sequences, ``~`` for null)."""

    def increase_indent(self, flow: bool = False, indentless: bool = False) -> None:
        super().increase_indent(flow, False)


def _represent_none(dumper: yaml.SafeDumper, _: None) -> yaml.ScalarNode:
    return dumper.represent_scalar('tag:yaml.org,2002:null', '~')


_Dumper.add_representer(type(None), _represent_none)


def _dump_yaml(data: Any) -> str:
    return yaml.dump(data, Dumper=_Dumper, sort_keys=False, default_flow_style=False,
                     allow_unicode=True, width=1 << 16)


def dump_qos_profiles(profiles: Sequence[QosProfile]) -> str:
    """The ``offered_qos_profiles`` channel metadata string (``serialize_rclcpp_qos_vector``)."""
    if not profiles:
        return '[]'
    return _dump_yaml([p.to_dict() for p in profiles]).rstrip('\n')


# --------------------------------------------------------------------------------------------
# Interface descriptions: message definition text and RIHS01 type hash
# --------------------------------------------------------------------------------------------
def split_type_name(type_name: str) -> tuple[str, str, str]:
    """Split ``pkg/msg/Type`` or ``pkg/Type`` into (package, interface kind, name).

    Raises:
        BagError: not a ROS 2 interface name.
    """
    m = _TYPE_NAME.match(type_name)
    if not m:
        raise BagError(f'not a ROS 2 message type name: {type_name!r}')
    return m.group(1), m.group(2) or 'msg', m.group(3)


def normalize_type_name(type_name: str) -> str:
    """``pkg/Type`` -> ``pkg/msg/Type`` (the form rosbag2 stores)."""
    pkg, kind, name = split_type_name(type_name)
    return f'{pkg}/{kind}/{name}'


def msg_dependencies(text: str, package: str) -> list[str]:
    """Non-primitive field types of a .msg text, sorted, qualified with ``package`` if bare."""
    deps = set()
    for m in _MSG_FIELD_TYPE.finditer(text):
        typ = m.group(1)
        if typ in _PRIMITIVES:
            continue
        deps.add(typ if '/' in typ else f'{package}/{typ}')
    return sorted(deps)


class InterfaceLibrary:
    """Finds ``.msg`` texts and type-description hashes of installed interfaces.

    The colcon build installs, per interface, ``share/<pkg>/msg/<Type>.msg`` and the type
    description ``<Type>.json`` whose ``type_hashes`` carry the RIHS01 hash rosidl computed;
    this library reads those instead of recomputing them. It is ROS-free: it is given either the
    install prefixes (``AMENT_PREFIX_PATH``) or a function that maps a package to its share
    directory (``ament_index_python.get_package_share_directory`` on the ROS side).
    """

    def __init__(self, share_dir_of: Callable[[str], Path | str | None]) -> None:
        self._share_dir_of = share_dir_of
        self._texts: dict[str, str] = {}
        self._hashes: dict[str, str] = {}

    @classmethod
    def from_prefixes(cls, prefixes: Iterable[Path | str]) -> 'InterfaceLibrary':
        """Look packages up under ``<prefix>/share/<pkg>`` for each prefix, first match wins."""
        roots = [Path(p) for p in prefixes if str(p)]

        def share_dir_of(package: str) -> Path | None:
            for root in roots:
                candidate = root / 'share' / package
                if candidate.is_dir():
                    return candidate
            return None
        return cls(share_dir_of)

    @classmethod
    def from_environment(cls) -> 'InterfaceLibrary':
        """Use the prefixes of ``AMENT_PREFIX_PATH`` (what a sourced workspace sets)."""
        return cls.from_prefixes(os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep))

    def _interface_file(self, type_name: str, suffix: str) -> Path:
        pkg, kind, name = split_type_name(type_name)
        share = self._share_dir_of(pkg)
        if share is None:
            raise BagError(f'package {pkg!r} of {type_name} not found (is the workspace sourced?)')
        path = Path(share) / kind / f'{name}{suffix}'
        if not path.is_file():
            raise BagError(f'{type_name}: {path} not found')
        return path

    def msg_text(self, type_name: str) -> str:
        """The installed ``.msg`` text of one type (comments included, as rosbag2 stores it)."""
        key = normalize_type_name(type_name)
        if key not in self._texts:
            self._texts[key] = self._interface_file(key, '.msg').read_text(encoding='utf-8')
        return self._texts[key]

    def message_definition(self, type_name: str) -> str:
        """Full ``ros2msg`` schema text: the type, then each nested definition once.

        Same layout as rosbag2's definition source: after the root text, every dependency (sorted
        by name, depth first, first occurrence only) follows a newline, an 80-character ``=``
        line and ``MSG: <pkg>/<Type>`` as the dependency is spelled in the ``.msg`` file.
        """
        seen: set[str] = set()

        def append(name: str, depth: int) -> str:
            if depth <= 0:
                raise BagError(f'{type_name}: nested definitions deeper than 50 levels')
            pkg = split_type_name(name)[0]
            text = self.msg_text(name)
            out = text
            for dep in msg_dependencies(text, pkg):
                if dep in seen:
                    continue
                seen.add(dep)
                out += f'\n{DEFINITION_SEPARATOR}\nMSG: {dep}\n' + append(dep, depth - 1)
            return out
        return append(type_name, 50)

    def type_hash(self, type_name: str) -> str:
        """RIHS01 hash of a type from its installed type description JSON.

        Raises:
            BagError: no JSON (an interface built without rosidl's type description generator).
        """
        key = normalize_type_name(type_name)
        if key not in self._hashes:
            path = self._interface_file(key, '.json')
            try:
                data = json.loads(path.read_text(encoding='utf-8'))
                hashes = {h['type_name']: h['hash_string'] for h in data['type_hashes']}
            except (ValueError, KeyError, TypeError) as exc:
                raise BagError(f'{path}: not a rosidl type description ({exc})') from exc
            for name, value in hashes.items():
                self._hashes.setdefault(name, value)
            if key not in self._hashes:
                raise BagError(f'{path}: no hash for {key}')
        return self._hashes[key]

    def topic(self, name: str, type_name: str,
              offered_qos: Sequence[QosProfile] = ()) -> 'TopicInfo':
        """Everything a bag needs about one topic of an installed type."""
        return TopicInfo(name=name, type=normalize_type_name(type_name),
                         msgdef=self.message_definition(type_name),
                         type_hash=self.type_hash(type_name), offered_qos=tuple(offered_qos))


@dataclass(frozen=True)
class TopicInfo:
    """One recorded topic: type, schema text, type hash and the publishers' offered QoS."""

    name: str
    type: str
    msgdef: str
    type_hash: str
    offered_qos: tuple[QosProfile, ...] = ()
    serialization_format: str = 'cdr'
    msgdef_encoding: str = 'ros2msg'

    def __post_init__(self) -> None:
        if not self.name.startswith('/'):
            raise BagError(f'topic name must be absolute, got {self.name!r}')
        object.__setattr__(self, 'type', normalize_type_name(self.type))
        if self.type_hash and not _RIHS01.match(self.type_hash):
            raise BagError(f'{self.name}: type hash {self.type_hash!r} is not RIHS01_<64 hex>')
        object.__setattr__(self, 'offered_qos', tuple(self.offered_qos))

    def metadata_entry(self, count: int) -> dict[str, Any]:
        return {'topic_metadata': {
            'name': self.name,
            'type': self.type,
            'serialization_format': self.serialization_format,
            'offered_qos_profiles': [q.to_dict() for q in self.offered_qos],
            'type_description_hash': self.type_hash,
        }, 'message_count': int(count)}


# --------------------------------------------------------------------------------------------
# metadata.yaml
# --------------------------------------------------------------------------------------------
@dataclass
class _FileStats:
    path: str
    start_ns: int | None = None
    end_ns: int | None = None
    count: int = 0

    def add(self, log_time_ns: int) -> None:
        if self.start_ns is None or log_time_ns < self.start_ns:
            self.start_ns = log_time_ns
        if self.end_ns is None or log_time_ns > self.end_ns:
            self.end_ns = log_time_ns
        self.count += 1

    def entry(self) -> dict[str, Any]:
        start = self.start_ns or 0
        return {'path': self.path,
                'starting_time': {'nanoseconds_since_epoch': int(start)},
                'duration': {'nanoseconds': int((self.end_ns or start) - start)},
                'message_count': int(self.count)}


def _bag_metadata(topics: Sequence[TopicInfo], counts: Mapping[str, int],
                  files: Sequence[_FileStats], custom_data: Mapping[str, str]) -> dict[str, Any]:
    """The BagMetadata mapping in the key order of ``convert<BagMetadata>::encode``."""
    starts = [f.start_ns for f in files if f.start_ns is not None]
    ends = [f.end_ns for f in files if f.end_ns is not None]
    start = min(starts) if starts else 0
    end = max(ends) if ends else start
    return {
        'version': METADATA_VERSION,
        'storage_identifier': STORAGE_ID,
        'duration': {'nanoseconds': int(end - start)},
        'starting_time': {'nanoseconds_since_epoch': int(start)},
        'message_count': int(sum(counts.get(t.name, 0) for t in topics)),
        'topics_with_message_count': [t.metadata_entry(counts.get(t.name, 0)) for t in topics],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [f.path for f in files],
        'files': [f.entry() for f in files],
        'custom_data': dict(custom_data) if custom_data else None,
        'ros_distro': ROS_DISTRO,
    }


def _write_metadata_file(bag_dir: Path, metadata: Mapping[str, Any]) -> None:
    """Replace metadata.yaml atomically, so a crash leaves the old or the new one, never half."""
    text = _dump_yaml({'rosbag2_bagfile_information': dict(metadata)})
    tmp = bag_dir / (METADATA_FILE + '.tmp')
    with open(tmp, 'w', encoding='utf-8') as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, bag_dir / METADATA_FILE)


def read_metadata(bag: Path | str) -> dict[str, Any]:
    """Return the ``rosbag2_bagfile_information`` mapping of a bag directory.

    Raises:
        BagError: no metadata.yaml, bad YAML, or not a rosbag2 metadata file.
    """
    path = Path(bag) / METADATA_FILE
    try:
        data = yaml.safe_load(path.read_text(encoding='utf-8'))
    except FileNotFoundError as exc:
        raise BagError(f'{bag}: no {METADATA_FILE}; if the recorder was killed, run '
                       f'`pam-pogo recover {bag}`') from exc
    except yaml.YAMLError as exc:
        raise BagError(f'{path}: bad YAML ({exc}); run `pam-pogo recover {bag}`') from exc
    if not isinstance(data, dict) or not isinstance(data.get('rosbag2_bagfile_information'), dict):
        raise BagError(f'{path}: not a rosbag2 metadata file')
    return data['rosbag2_bagfile_information']


def _custom_data(value: Any) -> dict[str, str]:
    if not value:
        return {}
    if not isinstance(value, dict):
        raise BagError(f'custom_data must be a mapping, got {type(value).__name__}')
    return {str(k): '' if v is None else str(v) for k, v in value.items()}


# --------------------------------------------------------------------------------------------
# Writer
# --------------------------------------------------------------------------------------------
_COMPRESSION = {'none': CompressionType.NONE, 'zstd': CompressionType.ZSTD,
                'lz4': CompressionType.LZ4}


class BagWriter:
    """Writes one session bag: split MCAP files, periodic flushes, metadata.yaml kept current.

    Use as a context manager (or call :meth:`open` / :meth:`close`). Thread-safe: the recorder
    may write from an executor thread while a service callback updates the metadata.

    Args:
        path: bag directory to create; it must not exist (nothing is ever overwritten).
        custom_data: string -> string session metadata stored in metadata.yaml and every file.
        split_duration_s: start a new ``_<i>.mcap`` file after this much recorded time
            (message log time); None or 0 disables splitting.
        flush_period_s: close the open chunk and hand it to the OS at least this often (wall
            time), which bounds what a SIGKILL can lose.
        chunk_size: close a chunk early when it grows beyond this many bytes.
        compression: chunk compression, ``none`` (rosbag2's default), ``zstd`` or ``lz4``.
        clock: monotonic wall clock [s] used for the flush period (injectable for tests).

    Raises:
        BagError: the directory exists, or a bad argument.
    """

    def __init__(self, path: Path | str, *, custom_data: Mapping[str, str] | None = None,
                 split_duration_s: float | None = 60.0, flush_period_s: float = 1.0,
                 chunk_size: int = 1 << 20, compression: str = 'none',
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f'{self.path} exists already; a session bag is never overwritten')
        if compression not in _COMPRESSION:
            raise BagError(f'compression must be one of {sorted(_COMPRESSION)}, '
                           f'got {compression!r}')
        if split_duration_s is not None and split_duration_s < 0:
            raise BagError(f'split_duration_s must be >= 0, got {split_duration_s}')
        if not flush_period_s > 0:
            raise BagError(f'flush_period_s must be positive, got {flush_period_s}')
        if chunk_size < 1024:
            raise BagError(f'chunk_size must be >= 1024 bytes, got {chunk_size}')
        self._custom = _custom_data(custom_data)
        self._split_ns = int(split_duration_s * 1e9) if split_duration_s else 0
        self._flush_period = float(flush_period_s)
        self._chunk_size = int(chunk_size)
        self._compression = _COMPRESSION[compression]
        self._clock = clock
        self._lock = threading.RLock()
        self._topics: list[TopicInfo] = []
        self._channel_of: dict[str, int] = {}         # topic -> channel id in the open file
        self._schema_of: dict[str, int] = {}          # type -> schema id in the open file
        self._counts: dict[str, int] = {}
        self._sequence: dict[str, int] = {}
        self._files: list[_FileStats] = []
        self._stream: Any = None
        self._mcap: McapWriter | None = None
        self._last_flush = 0.0
        self._closed = False

    # -- lifecycle --
    def open(self) -> 'BagWriter':
        """Create the bag directory and its first file; write an initial metadata.yaml."""
        with self._lock:
            if self._mcap is not None or self._closed:
                raise BagError(f'{self.path}: writer already opened')
            try:
                self.path.mkdir(parents=True, exist_ok=False)
            except FileExistsError as exc:
                raise BagError(f'{self.path} exists already; a session bag is never '
                               'overwritten') from exc
            except OSError as exc:
                raise BagError(f'cannot create {self.path}: {exc}') from exc
            self._open_file()
            self._write_metadata()
        return self

    def __enter__(self) -> 'BagWriter':
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def is_open(self) -> bool:
        return self._mcap is not None

    def _file_name(self, index: int) -> str:
        return f'{self.path.name}_{index}.mcap'

    def _open_file(self) -> None:
        name = self._file_name(len(self._files))
        try:
            self._stream = open(self.path / name, 'xb')
        except OSError as exc:
            raise BagError(f'cannot create {self.path / name}: {exc}') from exc
        self._mcap = McapWriter(self._stream, chunk_size=self._chunk_size,
                                compression=self._compression, index_types=IndexType.ALL,
                                repeat_channels=True, repeat_schemas=True, use_chunking=True,
                                use_statistics=True, use_summary_offsets=True, enable_crcs=True)
        self._mcap.start(profile='ros2', library=_LIBRARY)
        self._files.append(_FileStats(name))
        self._schema_of.clear()
        self._channel_of.clear()
        for topic in self._topics:
            self._register(topic)
        self._stream.flush()
        self._last_flush = self._clock()

    def _register(self, topic: TopicInfo) -> None:
        assert self._mcap is not None
        schema = self._schema_of.get(topic.type)
        if schema is None:
            schema = self._mcap.register_schema(topic.type, topic.msgdef_encoding,
                                                topic.msgdef.encode('utf-8'))
            self._schema_of[topic.type] = schema
        self._channel_of[topic.name] = self._mcap.register_channel(
            topic.name, topic.serialization_format, schema,
            {'offered_qos_profiles': dump_qos_profiles(topic.offered_qos),
             'topic_type_hash': topic.type_hash})

    def _finish_file(self) -> None:
        assert self._mcap is not None
        self._mcap.add_metadata('rosbag2', {'serialized_metadata': _dump_yaml(self.metadata())})
        self._mcap.finish()
        self._stream.flush()
        os.fsync(self._stream.fileno())
        self._stream.close()
        self._mcap = None
        self._stream = None

    def close(self) -> None:
        """Finish the open file (summary, rosbag2 record) and write the final metadata.yaml."""
        with self._lock:
            if self._mcap is None:
                return
            self._finish_file()
            self._closed = True
            self._write_metadata()

    # -- topics and messages --
    def add_topic(self, topic: TopicInfo) -> str:
        """Declare a topic (may be called at any time while open); returns its name.

        Raises:
            BagError: the topic exists with another type, or the writer is not open.
        """
        with self._lock:
            self._require_open()
            for known in self._topics:
                if known.name == topic.name:
                    if known.type != topic.type:
                        raise BagError(f'{topic.name}: already recorded as {known.type}, '
                                       f'not {topic.type}')
                    return topic.name
            self._topics.append(topic)
            self._counts[topic.name] = 0
            self._sequence[topic.name] = 0
            self._register(topic)
            self._write_metadata()
            return topic.name

    def has_topic(self, name: str) -> bool:
        return name in self._counts

    def write(self, topic: str, data: bytes | memoryview, log_time_ns: int,
              publish_time_ns: int | None = None) -> None:
        """Append one serialized (CDR) message.

        Raises:
            BagError: unknown topic or writer not open.
        """
        with self._lock:
            channel = self._channel_of.get(topic)
            if channel is None:
                self._require_open()
                raise BagError(f'{topic}: not a topic of this bag; add_topic() first')
            log_time_ns = int(log_time_ns)
            stats = self._files[-1]
            if (self._split_ns and stats.count and stats.start_ns is not None
                    and log_time_ns - stats.start_ns >= self._split_ns):
                self.split()
                stats = self._files[-1]
                channel = self._channel_of[topic]
            assert self._mcap is not None
            seq = self._sequence[topic]
            self._mcap.add_message(channel, log_time_ns, bytes(data),
                                   log_time_ns if publish_time_ns is None else int(publish_time_ns),
                                   seq & 0xFFFFFFFF)
            self._sequence[topic] = seq + 1
            self._counts[topic] += 1
            stats.add(log_time_ns)
            if self._clock() - self._last_flush >= self._flush_period:
                self._flush_locked()

    def flush(self) -> None:
        """Close the open chunk and hand everything to the OS (survives a SIGKILL)."""
        with self._lock:
            if self._mcap is not None:
                self._flush_locked()

    def maybe_flush(self) -> None:
        """Flush if the flush period has elapsed (call from a timer when messages stop)."""
        with self._lock:
            if self._mcap is not None and self._clock() - self._last_flush >= self._flush_period:
                self._flush_locked()

    def _flush_locked(self) -> None:
        assert self._mcap is not None
        self._mcap.flush()
        self._last_flush = self._clock()

    def split(self) -> None:
        """Finish the open file and continue in the next ``_<i>.mcap``; rewrite metadata.yaml."""
        with self._lock:
            self._require_open()
            self._finish_file()
            self._open_file()
            self._write_metadata()

    # -- session metadata --
    def set_custom_data(self, key: str, value: str) -> None:
        """Set one ``custom_data`` entry (strings only, as rosbag2 stores them)."""
        self.update_custom_data({key: value})

    def update_custom_data(self, values: Mapping[str, str]) -> None:
        """Set several ``custom_data`` entries and rewrite metadata.yaml.

        Raises:
            BagError: a non-string key or value.
        """
        for k, v in values.items():
            if not isinstance(k, str) or not isinstance(v, str):
                raise BagError(f'custom_data entries must be strings, got {k!r}: {v!r}')
        with self._lock:
            self._custom.update(values)
            if self._mcap is not None:
                self._write_metadata()

    @property
    def custom_data(self) -> dict[str, str]:
        with self._lock:
            return dict(self._custom)

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic."""
        with self._lock:
            return dict(self._counts)

    @property
    def files(self) -> list[str]:
        with self._lock:
            return [f.path for f in self._files]

    def metadata(self) -> dict[str, Any]:
        """The BagMetadata mapping as of now (what metadata.yaml holds after the next rewrite)."""
        with self._lock:
            return _bag_metadata(self._topics, self._counts, self._files, self._custom)

    def _write_metadata(self) -> None:
        _write_metadata_file(self.path, self.metadata())

    def _require_open(self) -> None:
        if self._mcap is None:
            raise BagError(f'{self.path}: writer is not open')


# --------------------------------------------------------------------------------------------
# Reader
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class BagMessage:
    """One recorded message, still serialized."""

    topic: str
    type: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes
    sequence: int = 0


@dataclass
class BagTopic:
    """A topic of a bag as read back: its TopicInfo and message count."""

    info: TopicInfo
    count: int


def _file_sort_key(path: Path) -> tuple[int, str]:
    m = _FILE_INDEX.search(path.name)
    return (int(m.group(1)) if m else -1, path.name)


class BagReader:
    """Reads a bag directory (or one ``.mcap`` file) written by rosbag2 or :class:`BagWriter`.

    Raises:
        BagError: not a bag, or a file without summary (a killed recorder: run ``recover``).
    """

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        if self.path.is_file() and self.path.suffix == '.mcap':
            self.files = [self.path]
            self.metadata: dict[str, Any] = {}
        elif self.path.is_dir():
            self.metadata = read_metadata(self.path)
            if self.metadata.get('storage_identifier') != STORAGE_ID:
                raise BagError(f'{self.path}: storage {self.metadata.get("storage_identifier")!r}'
                               ' is not mcap')
            rel = self.metadata.get('relative_file_paths') or []
            self.files = [self.path / r for r in rel]
            missing = [str(f) for f in self.files if not f.is_file()]
            if missing:
                raise BagError(f'{self.path}: files listed in metadata.yaml are missing: {missing}')
        else:
            raise BagError(f'{self.path}: no such bag directory or .mcap file')
        self._summaries = [self._summary(f) for f in self.files]
        self.topics = self._collect_topics()
        self.custom_data = self._collect_custom_data()

    def _summary(self, file: Path) -> Any:
        try:
            with open(file, 'rb') as f:
                reader = make_reader(f)
                header = reader.get_header()
                summary = reader.get_summary()
        except Exception as exc:  # noqa: BLE001 - any parse failure means a damaged file
            raise BagError(f'{file}: not a readable MCAP file ({exc}); run '
                           f'`pam-pogo recover {self.path}`') from exc
        if header.profile != 'ros2':
            raise BagError(f'{file}: MCAP profile {header.profile!r} is not ros2')
        if summary is None or summary.statistics is None:
            raise BagError(f'{file}: no MCAP summary (recorder killed before closing?); run '
                           f'`pam-pogo recover {self.path}`')
        return summary

    def _collect_topics(self) -> dict[str, BagTopic]:
        topics: dict[str, BagTopic] = {}
        for summary in self._summaries:
            counts = summary.statistics.channel_message_counts
            for cid, ch in summary.channels.items():
                schema = summary.schemas.get(ch.schema_id)
                if ch.topic not in topics:
                    meta = ch.metadata or {}
                    info = TopicInfo(
                        name=ch.topic, type=schema.name if schema else 'unknown/msg/Unknown',
                        msgdef=schema.data.decode('utf-8') if schema else '',
                        type_hash=meta.get('topic_type_hash', ''),
                        offered_qos=parse_qos_profiles(meta.get('offered_qos_profiles', '')),
                        serialization_format=ch.message_encoding,
                        msgdef_encoding=schema.encoding if schema else '')
                    topics[ch.topic] = BagTopic(info, 0)
                topics[ch.topic].count += int(counts.get(cid, 0))
        return topics

    def _collect_custom_data(self) -> dict[str, str]:
        if self.metadata:
            return _custom_data(self.metadata.get('custom_data'))
        with open(self.files[0], 'rb') as f:
            for record in make_reader(f).iter_metadata():
                if record.name == 'rosbag2' and 'serialized_metadata' in record.metadata:
                    meta = yaml.safe_load(record.metadata['serialized_metadata']) or {}
                    return _custom_data(meta.get('custom_data'))
        return {}

    @property
    def message_count(self) -> int:
        return sum(s.statistics.message_count for s in self._summaries)

    @property
    def start_ns(self) -> int:
        starts = [s.statistics.message_start_time for s in self._summaries
                  if s.statistics.message_count]
        return min(starts) if starts else 0

    @property
    def end_ns(self) -> int:
        ends = [s.statistics.message_end_time for s in self._summaries
                if s.statistics.message_count]
        return max(ends) if ends else 0

    def messages(self, topics: Iterable[str] | None = None, *,
                 log_time_order: bool = False) -> Iterator[BagMessage]:
        """Messages file by file (files are consecutive in time).

        Within a file, in the order they were written, which for a recorder is the order they
        arrived (log time, up to samples taken in one batch); ``log_time_order`` sorts strictly
        by log time, at about twice the cost (the mcap reader merges chunks through a heap).
        """
        wanted = None if topics is None else sorted(set(topics))
        for file in self.files:
            with open(file, 'rb') as f:
                reader = make_reader(f)
                for schema, channel, msg in reader.iter_messages(topics=wanted,
                                                                 log_time_order=log_time_order):
                    yield BagMessage(channel.topic, schema.name if schema else '', msg.log_time,
                                     msg.publish_time, msg.data, msg.sequence)

    def typestore(self) -> Any:
        """A ``rosbags`` typestore holding every type of this bag, from the bag's own schemas."""
        return typestore_from_definitions(
            {t.info.type: t.info.msgdef for t in self.topics.values() if t.info.msgdef})


def typestore_from_definitions(definitions: Mapping[str, str]) -> Any:
    """Build a ``rosbags`` typestore from ``ros2msg`` schema texts (type -> full text)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    store = get_typestore(Stores.EMPTY)
    types: dict[str, Any] = {}
    for name, text in definitions.items():
        try:
            types.update(get_types_from_msg(text, name))
        except Exception as exc:  # noqa: BLE001 - rosbags raises its own parser errors
            raise BagError(f'{name}: cannot parse its message definition ({exc})') from exc
    store.register(types)
    return store


def rihs01_from_definition(type_name: str, msgdef: str) -> str:
    """Compute the RIHS01 hash of a type from its full ``ros2msg`` text (when no JSON exists)."""
    store = typestore_from_definitions({normalize_type_name(type_name): msgdef})
    return str(store.hash_rihs01(normalize_type_name(type_name)))


# --------------------------------------------------------------------------------------------
# Recovery
# --------------------------------------------------------------------------------------------
@dataclass
class FileRecovery:
    """What :func:`recover` did with one MCAP file."""

    name: str
    status: str            # 'intact' (kept as is) or 'rebuilt' (original kept as .damaged)
    messages: int = 0
    bytes_total: int = 0
    bytes_used: int = 0
    problem: str = ''
    damaged_copy: str = ''


@dataclass
class RecoveryReport:
    """Outcome of :func:`recover`."""

    path: Path
    files: list[FileRecovery] = field(default_factory=list)
    messages: int = 0
    topics: dict[str, int] = field(default_factory=dict)
    start_ns: int = 0
    end_ns: int = 0

    @property
    def changed(self) -> bool:
        return any(f.status != 'intact' for f in self.files)

    def summary(self) -> str:
        lines = [f'{self.path}: {self.messages} messages on {len(self.topics)} topics, '
                 f'{(self.end_ns - self.start_ns) * 1e-9:.3f} s']
        for f in self.files:
            extra = f' ({f.problem}; original kept as {f.damaged_copy})' if f.damaged_copy else ''
            lines.append(f'  {f.name}: {f.status}, {f.messages} messages, '
                         f'{f.bytes_used}/{f.bytes_total} bytes usable{extra}')
        return '\n'.join(lines)


def _scan_mcap(path: Path) -> tuple[list[Any], int, str, bool]:
    """Read every complete record of a possibly truncated MCAP file, in file order.

    Returns (records, bytes used, problem, has footer). Chunks are broken up into their
    schemas/channels/messages; a chunk cut short or failing its CRC ends the scan, because
    every later byte is then of unknown alignment.
    """
    size = path.stat().st_size
    records: list[Any] = []
    with open(path, 'rb') as f:
        if f.read(8) != _MCAP_MAGIC:
            return records, 0, 'no MCAP magic', False
        pos = 8
        while True:
            head = f.read(9)
            if len(head) < 9:
                return records, pos, 'truncated' if head else 'no footer', False
            opcode, length = struct.unpack('<BQ', head)
            if length > size - pos - 9:
                return records, pos, f'record at byte {pos} cut short', False
            body = f.read(length)
            stream = ReadDataStream(io.BytesIO(body))
            try:
                if opcode == Opcode.CHUNK:
                    records.extend(breakup_chunk(Chunk.read(stream), validate_crc=True))
                elif opcode == Opcode.SCHEMA:
                    records.append(Schema.read(stream))
                elif opcode == Opcode.CHANNEL:
                    records.append(Channel.read(stream))
                elif opcode == Opcode.MESSAGE:
                    records.append(Message.read(stream, length))
                elif opcode == Opcode.METADATA:
                    records.append(Metadata.read(stream))
                elif opcode == Opcode.FOOTER:
                    return records, pos + 9 + length + 8, '', True
            except Exception as exc:  # noqa: BLE001 - corrupt record: stop at the last good one
                return records, pos, f'bad record at byte {pos} ({exc})', False
            pos += 9 + length


def _file_is_intact(path: Path) -> bool:
    try:
        with open(path, 'rb') as f:
            summary = make_reader(f).get_summary()
        return summary is not None and summary.statistics is not None
    except Exception:  # noqa: BLE001 - any failure means it needs a rebuild
        return False


def _aside_name(path: Path) -> Path:
    candidate = path.with_name(path.name + '.damaged')
    n = 1
    while candidate.exists():
        candidate = path.with_name(f'{path.name}.damaged{n}')
        n += 1
    return candidate


def recover(bag: Path | str) -> RecoveryReport:
    """Rebuild a readable bag from what is on disk after a crash or SIGKILL.

    Every ``.mcap`` of the directory (listed in metadata.yaml or not) is scanned; an intact
    file is kept as is, a damaged one (no summary, truncated) is rewritten with every complete
    chunk it holds, a proper summary and the ``rosbag2`` record, and the original is kept
    beside it as ``<file>.damaged``. metadata.yaml is then rewritten from the files, keeping the
    session's ``custom_data`` (from the old metadata.yaml, else from a file's rosbag2 record).

    Raises:
        BagError: not a directory, or no MCAP file at all.
    """
    bag = Path(bag)
    if not bag.is_dir():
        raise BagError(f'{bag}: not a bag directory')
    old_meta: dict[str, Any] = {}
    try:
        old_meta = read_metadata(bag)
    except BagError:
        pass
    listed = [bag / p for p in (old_meta.get('relative_file_paths') or [])]
    files = sorted({p for p in listed if p.is_file()} | set(bag.glob('*.mcap')),
                   key=_file_sort_key)
    if not files:
        raise BagError(f'{bag}: no .mcap files to recover')
    custom = _custom_data(old_meta.get('custom_data')) if old_meta else {}
    custom_from_files: dict[str, str] = {}
    report = RecoveryReport(bag)
    topics: dict[str, TopicInfo] = {}
    counts: dict[str, int] = {}
    stats: list[_FileStats] = []

    for path in files:
        size = path.stat().st_size
        records, used, problem, footer = _scan_mcap(path)
        schemas = {r.id: r for r in records if isinstance(r, Schema)}
        channels = {r.id: r for r in records if isinstance(r, Channel)}
        for r in records:
            if isinstance(r, Metadata) and r.name == 'rosbag2':
                try:
                    meta = yaml.safe_load(r.metadata.get('serialized_metadata', '')) or {}
                    custom_from_files.update(_custom_data(meta.get('custom_data')))
                except (yaml.YAMLError, BagError):
                    pass
        file_stats = _FileStats(path.name)
        per_topic: dict[str, int] = {}
        usable: list[Message] = []
        for r in records:
            if isinstance(r, Message) and r.channel_id in channels:
                usable.append(r)
                file_stats.add(r.log_time)
                topic = channels[r.channel_id].topic
                per_topic[topic] = per_topic.get(topic, 0) + 1
        for ch in channels.values():
            if ch.topic in topics:
                continue
            schema = schemas.get(ch.schema_id)
            meta = ch.metadata or {}
            try:
                qos = parse_qos_profiles(meta.get('offered_qos_profiles', ''))
            except BagError:
                qos = ()
            topics[ch.topic] = TopicInfo(
                name=ch.topic, type=schema.name if schema else 'unknown/msg/Unknown',
                msgdef=schema.data.decode('utf-8') if schema else '',
                type_hash=meta.get('topic_type_hash', '') if _RIHS01.match(
                    meta.get('topic_type_hash', '')) else '',
                offered_qos=qos, serialization_format=ch.message_encoding,
                msgdef_encoding=schema.encoding if schema else '')
        entry = FileRecovery(path.name, 'intact', len(usable), size, used, problem)
        if not (footer and _file_is_intact(path)):
            # Rebuilt even when empty, so the bag stays readable (with zero messages).
            tmp = path.with_name(path.name + '.recovering')
            with open(tmp, 'wb') as out:
                writer = McapWriter(out, compression=CompressionType.NONE, enable_crcs=True)
                writer.start(profile='ros2', library=_LIBRARY + ' (recovered)')
                schema_map = {sid: writer.register_schema(s.name, s.encoding, s.data)
                              for sid, s in schemas.items()}
                channel_map = {cid: writer.register_channel(c.topic, c.message_encoding,
                                                            schema_map.get(c.schema_id, 0),
                                                            dict(c.metadata))
                               for cid, c in channels.items()}
                for m in usable:
                    writer.add_message(channel_map[m.channel_id], m.log_time, m.data,
                                       m.publish_time, m.sequence)
                partial = _bag_metadata(list(topics.values()), _sum_counts(counts, per_topic),
                                        stats + [file_stats], custom or custom_from_files)
                writer.add_metadata('rosbag2', {'serialized_metadata': _dump_yaml(partial)})
                writer.finish()
                out.flush()
                os.fsync(out.fileno())
            aside = _aside_name(path)
            os.replace(path, aside)
            os.replace(tmp, path)
            entry.status, entry.damaged_copy = 'rebuilt', aside.name
        report.files.append(entry)
        counts = _sum_counts(counts, per_topic)
        stats.append(file_stats)

    merged = dict(custom_from_files)
    merged.update(custom)
    if report.changed:
        merged['recovered'] = json.dumps({
            'time_unix_s': round(time.time(), 3),
            'files': {f.name: f.status for f in report.files if f.status != 'intact'}})
    ordered = sorted(topics.values(), key=lambda t: t.name)
    _write_metadata_file(bag, _bag_metadata(ordered, counts, stats, merged))
    report.messages = sum(counts.values())
    report.topics = dict(counts)
    starts = [s.start_ns for s in stats if s.start_ns is not None]
    ends = [s.end_ns for s in stats if s.end_ns is not None]
    report.start_ns = min(starts) if starts else 0
    report.end_ns = max(ends) if ends else 0
    return report


def _sum_counts(a: Mapping[str, int], b: Mapping[str, int]) -> dict[str, int]:
    out = dict(a)
    for k, v in b.items():
        out[k] = out.get(k, 0) + v
    return out


# --------------------------------------------------------------------------------------------
# Info
# --------------------------------------------------------------------------------------------
def _fmt_size(n: float) -> str:
    for unit in ('B', 'KiB', 'MiB', 'GiB'):
        if n < 1024 or unit == 'GiB':
            return f'{n:.1f} {unit}' if unit != 'B' else f'{int(n)} B'
        n /= 1024.0
    return f'{n:.1f} GiB'


def _fmt_time(ns: int) -> str:
    secs = ns * 1e-9
    stamp = time.strftime('%b %d %Y %H:%M:%S', time.localtime(secs))
    return f'{stamp}.{int(ns % 1_000_000_000) // 1_000_000:03d} ({secs:.9f})'


def format_info(reader: BagReader) -> str:
    """A ``ros2 bag info``-like description of a bag, plus its session metadata."""
    size = sum(f.stat().st_size for f in reader.files)
    start, end = reader.start_ns, reader.end_ns
    distro = reader.metadata.get('ros_distro', '') if reader.metadata else ''
    lines = [f'Files:             {reader.files[0].name}']
    lines += [f'                   {f.name}' for f in reader.files[1:]]
    lines += [f'Bag size:          {_fmt_size(size)}',
              f'Storage id:        {STORAGE_ID}',
              f'ROS Distro:        {distro or "unknown"}',
              f'Duration:          {(end - start) * 1e-9:.9f}s',
              f'Start:             {_fmt_time(start)}',
              f'End:               {_fmt_time(end)}',
              f'Messages:          {reader.message_count}']
    topics = sorted(reader.topics.values(), key=lambda t: t.info.name)
    width = max((len(t.info.name) for t in topics), default=0)
    for i, t in enumerate(topics):
        prefix = 'Topic information: ' if i == 0 else '                   '
        lines.append(f'{prefix}Topic: {t.info.name:<{width}} | Type: {t.info.type} | '
                     f'Count: {t.count} | Serialization Format: {t.info.serialization_format}')
    if not topics:
        lines.append('Topic information: ')
    if reader.custom_data:
        lines.append('Custom data:')
        for k in sorted(reader.custom_data):
            v = reader.custom_data[k]
            if len(v) > 160:
                v = v[:157] + '...'
            lines.append(f'                   {k}: {v}')
    return '\n'.join(lines)


__all__ = [
    'BagMessage', 'BagReader', 'BagTopic', 'BagWriter', 'FileRecovery', 'InterfaceLibrary',
    'QosProfile', 'RecoveryReport', 'TopicInfo', 'DEFINITION_SEPARATOR', 'METADATA_VERSION',
    'ROS_DISTRO', 'dump_qos_profiles', 'format_info', 'msg_dependencies', 'normalize_type_name',
    'parse_qos_profiles', 'read_metadata', 'recover', 'rihs01_from_definition',
    'typestore_from_definitions',
]
