"""``<bag>/metadata.yaml``: the ``rosbag2_bagfile_information`` mapping, built, written and read.

Version 9 as Jazzy writes it: QoS profiles as a list of mappings with policy names,
``type_description_hash`` (RIHS01) per topic, ``files``, ``custom_data`` (string to string),
``ros_distro: jazzy``, keys in the order ``rosbag2_storage/yaml.hpp`` emits them. The file is
replaced atomically, so a crash leaves the old or the new one, never half.
"""
from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from pam_pogo_core.bag.interfaces import TopicInfo
from pam_pogo_core.bag.qos import _dump_yaml
from pam_pogo_core.errors import BagError

METADATA_VERSION = 9
ROS_DISTRO = 'jazzy'
STORAGE_ID = 'mcap'
METADATA_FILE = 'metadata.yaml'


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
