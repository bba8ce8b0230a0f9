"""Crash recovery: :func:`recover` rebuilds a readable bag from whatever is on disk.

Whatever is on disk includes a truncated last file, as a killed recorder leaves it.
"""
from __future__ import annotations

import io
import json
import os
import struct
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType, Writer as McapWriter

from pam_pogo_core.bag.interfaces import _RIHS01, TopicInfo
from pam_pogo_core.bag.metadata import (_bag_metadata, _custom_data, _FileStats,
                                        _write_metadata_file, read_metadata)
from pam_pogo_core.bag.qos import _dump_yaml, parse_qos_profiles
from pam_pogo_core.bag.reader import _file_sort_key
from pam_pogo_core.bag.writer import _LIBRARY
from pam_pogo_core.errors import BagError

_MCAP_MAGIC = b'\x89MCAP0\r\n'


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
