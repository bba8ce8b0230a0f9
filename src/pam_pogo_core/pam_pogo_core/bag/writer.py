"""The bag writer: ``<bag>/<bag>_<i>.mcap`` files written with the ``mcap`` library.

Each file has profile ``ros2``; one schema per type (:mod:`.interfaces`); ``cdr`` messages;
channel metadata ``offered_qos_profiles`` (the YAML rosbag2 dumps, :mod:`.qos`) and
``topic_type_hash``; at close a ``rosbag2`` metadata record (``serialized_metadata``) and a
summary with Statistics, schemas, channels and indexes.

What ``rosbags.rosbag2.Writer`` (0.11.9) leaves out, and why this module writes the MCAP itself
with the ``mcap`` library: ``ros_distro`` is ``rosbags`` instead of the distro, channels carry
no ``topic_type_hash``, there is no file splitting, and ``metadata.yaml`` plus the MCAP summary
exist only after a clean close, so a killed recorder leaves nothing ``ros2 bag`` can open.

Crash safety: the writer closes an MCAP chunk and flushes it to the OS every
``flush_period_s`` (a SIGKILL loses only what is still in the process), splits into a new file
every ``split_duration_s`` of recorded time (as ``--max-bag-duration`` does), rewriting
``metadata.yaml`` at every split and whenever the session metadata changes.
"""
from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Mapping
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

from mcap.writer import CompressionType, IndexType, Writer as McapWriter

from pam_pogo_core.bag.interfaces import TopicInfo
from pam_pogo_core.bag.metadata import _bag_metadata, _custom_data, _FileStats, _write_metadata_file
from pam_pogo_core.bag.qos import _dump_yaml, dump_qos_profiles
from pam_pogo_core.errors import BagError

try:
    _LIBRARY = f'pam_pogo_core.bag; mcap-python/{version("mcap")}'
except PackageNotFoundError:  # pragma: no cover - mcap is a hard dependency
    _LIBRARY = 'pam_pogo_core.bag'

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

    def close(self, custom_data: Mapping[str, str] | None = None) -> None:
        """Finish the open file (summary, rosbag2 record) and write the final metadata.yaml,
        with ``custom_data``'s entries set first (one metadata.yaml write and fsync instead
        of two: under another process's disk writes each fsync can wait hundreds of ms).

        Raises:
            BagError: a non-string key or value in ``custom_data`` (nothing is closed then).
        """
        values = self._checked_custom(custom_data or {})
        with self._lock:
            if self._mcap is None:
                return
            self._custom.update(values)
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
        values = self._checked_custom(values)
        with self._lock:
            self._custom.update(values)
            if self._mcap is not None:
                self._write_metadata()

    @staticmethod
    def _checked_custom(values: Mapping[str, str]) -> dict[str, str]:
        for k, v in values.items():
            if not isinstance(k, str) or not isinstance(v, str):
                raise BagError(f'custom_data entries must be strings, got {k!r}: {v!r}')
        return dict(values)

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
