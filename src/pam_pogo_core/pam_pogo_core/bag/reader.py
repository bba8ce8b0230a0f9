"""Reading bags back: topics, counts, session metadata and messages, and ``rosbags`` typestores.

Reads a bag directory written by rosbag2 or :class:`~pam_pogo_core.bag.writer.BagWriter` (or
one ``.mcap`` file); a file without summary (a killed recorder) needs
:func:`~pam_pogo_core.bag.recovery.recover` first.
"""
from __future__ import annotations

import re
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from mcap.reader import make_reader

from pam_pogo_core.bag.interfaces import TopicInfo, normalize_type_name
from pam_pogo_core.bag.metadata import STORAGE_ID, _custom_data, read_metadata
from pam_pogo_core.bag.qos import parse_qos_profiles
from pam_pogo_core.errors import BagError

_FILE_INDEX = re.compile(r'_(\d+)\.mcap$')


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
