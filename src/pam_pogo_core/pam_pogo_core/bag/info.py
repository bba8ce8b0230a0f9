"""Bag info: a ``ros2 bag info``-like description of a bag, plus its session metadata."""
from __future__ import annotations

import time

from pam_pogo_core.bag.metadata import STORAGE_ID
from pam_pogo_core.bag.reader import BagReader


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
